"""MuJoCo's OpenGL renderer as the high-fidelity reference (parity tests, pictures, videos).

Needs an OpenGL context: set `MUJOCO_GL=egl` (headless) before importing mujoco in the entry point.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tvenet_jax.constants import CLASS_ID, semantic_class_of
from tvenet_jax.sim.jetbot import CAMERA, ROBOT_GROUP


class GLRenderer:
    """Renders the robot camera of a scene model (with the Jetbot inserted) at given robot poses."""

    def __init__(self, model: mujoco.MjModel, size: int):
        self.model = model
        self.data = mujoco.MjData(model)
        self.size = size
        self._renderer = mujoco.Renderer(model, size, size)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[ROBOT_GROUP] = 0
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(model.ngeom)]
        lut = [
            CLASS_ID["floor"] if model.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE else semantic_class_of(n)
            for i, n in enumerate(names)
        ]
        self._class_of_geom = np.array(lut + [CLASS_ID["none"]], np.int32)  # index -1 → none

    def set_pose(self, pose) -> None:
        self.data.qpos[:3] = np.asarray(pose, np.float64)[:3]
        mujoco.mj_forward(self.model, self.data)

    def _render(self, mode: str) -> np.ndarray:
        r = self._renderer
        if mode == "depth":
            r.enable_depth_rendering()
        elif mode == "seg":
            r.enable_segmentation_rendering()
        r.update_scene(self.data, CAMERA, scene_option=self._option)
        out = r.render().copy()
        r.disable_depth_rendering()
        r.disable_segmentation_rendering()
        return out

    def render(self, pose) -> dict[str, np.ndarray]:
        """rgb uint8[S, S, 3], depth float32[S, S] (planar metres), seg int32[S, S] (semantic classes)."""
        self.set_pose(pose)
        rgb = self._render("rgb")
        depth = self._render("depth").astype(np.float32)
        ids = self._render("seg")[..., 0]
        seg = self._class_of_geom[np.where(ids >= 0, ids, -1)]
        return {"rgb": rgb, "depth": depth, "seg": seg}

    def close(self) -> None:
        self._renderer.close()
