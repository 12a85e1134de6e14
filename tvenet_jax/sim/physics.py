"""The MJX physics model shared by every scene of a batch.

MJX fixes the collision structure at trace time, so all scenes of a batch use one template model: the Jetbot plus a
fixed number of box, cylinder and sphere obstacle slots attached to the world. A scene fills the slots with its
collidable geoms (`slot_params`); unused slots are parked far below the floor, where no contact is ever active.
Only the slot poses and sizes differ between envs, so a batch is the template plus a few batched arrays.
"""

from __future__ import annotations

import dataclasses

import flax.struct
import jax.numpy as jnp
import mujoco
import numpy as np

from tvenet_jax.sim import geoms as G
from tvenet_jax.sim.jetbot import JetbotConfig, add_jetbot, tune_servos
from tvenet_jax.sim.mjx_import import mjx
from tvenet_jax.sim.scene_loader import SceneError

SLOT_TYPES = (
    (G.BOX, "box", mujoco.mjtGeom.mjGEOM_BOX),
    (G.CYLINDER, "cylinder", mujoco.mjtGeom.mjGEOM_CYLINDER),
    (G.SPHERE, "sphere", mujoco.mjtGeom.mjGEOM_SPHERE),
    (G.ELLIPSOID, "ellipsoid", mujoco.mjtGeom.mjGEOM_ELLIPSOID),
)


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Static physics settings (they shape the compiled program)."""

    box_slots: int = 113  # = the geom layout of capacity 160 (geoms.type_ranges), so any loadable scene fits
    cylinder_slots: int = 35
    sphere_slots: int = 11
    ellipsoid_slots: int = 0  # scenes with collidable ellipsoids need some (MuJoCo ellipsoids, as authored)
    timestep: float = 0.05
    substeps: int = 8  # physics steps per action
    solver_iterations: int = 2
    ls_iterations: int = 4

    @classmethod
    def for_capacity(cls, capacity: int, **kw) -> PhysicsConfig:
        """Slots for every geom a table of `capacity` can hold (a scene that loads always fits)."""
        r = G.type_ranges(capacity)
        n = {t: b - a for t, (a, b) in r.items()}
        return cls(box_slots=n[G.BOX], cylinder_slots=n[G.CYLINDER], sphere_slots=n[G.SPHERE], **kw)

    @property
    def slot_counts(self) -> dict[int, int]:
        return {G.BOX: self.box_slots, G.CYLINDER: self.cylinder_slots, G.SPHERE: self.sphere_slots,
                G.ELLIPSOID: self.ellipsoid_slots}


@flax.struct.dataclass
class SlotParams:
    """Per-scene obstacle slots of the template (K = total slots): float32[K, 3] pos, float32[K, 4] quat,
    float32[K, 3] size, float32[K] rbound, float32[K, 6] aabb."""

    pos: jnp.ndarray
    quat: jnp.ndarray
    size: jnp.ndarray
    rbound: jnp.ndarray
    aabb: jnp.ndarray


def build_template(cfg: PhysicsConfig, robot: JetbotConfig) -> tuple[mujoco.MjModel, np.ndarray]:
    """The template MjModel and the geom ids of its obstacle slots (box slots, then cylinders, then spheres)."""
    spec = mujoco.MjSpec()
    spec.modelname = "tvenet_physics_template"
    spec.option.timestep = cfg.timestep
    spec.option.iterations = cfg.solver_iterations
    spec.option.ls_iterations = cfg.ls_iterations
    spec.add_material(name="slot", rgba=[1, 1, 1, 1])
    for _, name, mj_type in SLOT_TYPES:
        for k in range(cfg.slot_counts[_]):
            spec.worldbody.add_geom(
                name=f"slot_{name}_{k}",
                type=mj_type,
                size=[1e-3, 1e-3, 1e-3],
                pos=[0, 0, G.PAD_Z],
                material="slot",
                contype=1,
                conaffinity=1,
            )
    add_jetbot(spec, robot)
    model = spec.compile()
    tune_servos(model, robot)
    slot_ids = np.array([i for i in range(model.ngeom) if model.geom_bodyid[i] == 0], np.int32)
    return model, slot_ids


def _rbound_aabb(gtype: int, size: np.ndarray) -> tuple[float, np.ndarray]:
    if gtype == G.BOX:
        half = size
    elif gtype == G.CYLINDER:
        half = np.array([size[0], size[0], size[1]])
    elif gtype == G.ELLIPSOID:
        half = np.asarray(size)
        return float(np.max(half)), np.concatenate([np.zeros(3), half])
    else:
        half = np.array([size[0]] * 3)
    return float(np.linalg.norm(half) if gtype != G.SPHERE else size[0]), np.concatenate([np.zeros(3), half])


def slot_params(table: G.SceneGeoms, cfg: PhysicsConfig, where: str, mesh_colliders: tuple = ()) -> SlotParams:
    """Assign a scene's collidable geoms to the template's slots (numpy). Raises SceneError when they don't fit.

    mesh_colliders: ((type, pos, rot, size), ...) the collision shapes of its mesh geoms
    (`LoadedScene.mesh_colliders`: the upright box or cylinder bounding each mesh's convex hull up to the robot's
    height, an approximation of the hull MuJoCo collides), placed in the box / cylinder slots after the table's."""
    pos, quat, size, rbound, aabb = [], [], [], [], []
    for gtype, name, _ in SLOT_TYPES:
        idx = np.flatnonzero(np.asarray(table.valid) & np.asarray(table.collide) & (np.asarray(table.type) == gtype))
        rows = [(np.asarray(table.pos[i], np.float64), np.asarray(table.rot[i], np.float64),
                 np.asarray(table.size[i], np.float64)) for i in idx]
        extra = [tuple(np.asarray(a, np.float64) for a in c[1:]) for c in mesh_colliders if c[0] == gtype]
        rows += extra
        cap = cfg.slot_counts[gtype]
        if len(rows) > cap:
            meshes = f" ({len(extra)} of them for mesh geoms)" if extra else ""
            raise SceneError(
                f"{where}: {len(rows)} collidable {name} geoms{meshes} but the physics template has {cap} {name} "
                f"slots; raise `env.physics.{name}_slots` in the config to {len(rows)} or simplify the scene"
            )
        for k in range(cap):
            if k < len(rows):
                p, r, s = rows[k]
                q = np.zeros(4)
                mujoco.mju_mat2Quat(q, r.reshape(-1))
            else:
                q, s, p = np.array([1.0, 0, 0, 0]), np.full(3, 1e-3), np.array([0.0, 0.0, G.PAD_Z])
            rb, ab = _rbound_aabb(gtype, s)
            pos.append(p), quat.append(q), size.append(s), rbound.append(rb), aabb.append(ab)
    f32 = lambda a: np.asarray(a, np.float32)  # noqa: E731
    return SlotParams(pos=f32(pos), quat=f32(quat), size=f32(size), rbound=f32(rbound), aabb=f32(aabb))


def with_slots(template: mjx.Model, slot_ids: np.ndarray, slots: SlotParams) -> mjx.Model:
    """The template with one scene's obstacles written into its slots (traced-friendly)."""
    return template.tree_replace(
        {
            "geom_pos": template.geom_pos.at[slot_ids].set(slots.pos),
            "geom_quat": template.geom_quat.at[slot_ids].set(slots.quat),
            "geom_size": template.geom_size.at[slot_ids].set(slots.size),
            "geom_rbound": template.geom_rbound.at[slot_ids].set(slots.rbound),
            "geom_aabb": template.geom_aabb.at[slot_ids].set(slots.aabb),
        }
    )
