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

    def __init__(self, model: mujoco.MjModel, size: int, geom_class: np.ndarray | None = None):
        """geom_class: int32[ngeom] semantic class of every geom (`LoadedScene.geom_class`, inferred from the
        geometry; negative entries: none); None reads classes from the geom names only."""
        self.model = model
        self.data = mujoco.MjData(model)
        self.size = size
        self._renderer = mujoco.Renderer(model, size, size)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[ROBOT_GROUP] = 0
        if geom_class is not None:
            lut = [int(c) if c >= 0 else CLASS_ID["none"] for c in np.asarray(geom_class)]
        else:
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
        # MuJoCo moves an infinite plane's grid (and so its per-vertex lighting) with the camera of the *previous*
        # scene update (mjv_addGeoms runs before mjv_updateCamera); update twice for the settled frame of this pose.
        r.update_scene(self.data, CAMERA, scene_option=self._option)
        r.update_scene(self.data, CAMERA, scene_option=self._option)
        out = r.render().copy()
        r.disable_depth_rendering()
        r.disable_segmentation_rendering()
        return out

    def render(self, pose, far: float | None = None) -> dict[str, np.ndarray]:
        """rgb uint8[S, S, 3], depth float32[S, S] (planar metres), seg int32[S, S] (semantic classes).

        far: the ray casters' convention for pixels that hit nothing or lie beyond `far` (docs/CONVENTIONS.md):
        depth `far` (MuJoCo returns its far clipping plane there, zfar x extent, often hundreds of metres), seg 0
        (none); RGB is black in both (MuJoCo's clear colour, no skybox). None keeps MuJoCo's depth."""
        self.set_pose(pose)
        rgb = self._render("rgb")
        depth = self._render("depth").astype(np.float32)
        ids = self._render("seg")[..., 0]
        seg = self._class_of_geom[np.where(ids >= 0, ids, -1)]
        if far is not None:
            depth = np.where((ids < 0) | (depth >= far), np.float32(far), depth)
        return {"rgb": rgb, "depth": depth, "seg": seg}

    def close(self) -> None:
        self._renderer.close()
