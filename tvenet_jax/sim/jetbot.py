"""Differential-drive NVIDIA Jetbot model, inserted into any scene with MjSpec.

The chassis moves on three planar joints (slide x, slide y, hinge yaw) driven by velocity servos; the servo targets
come from the two wheel speeds through diff-drive kinematics (`tvenet_jax.sim.actuation`). The wheels are hinge
joints with their own velocity servos so they spin in pictures; they do not touch the floor. Collisions use one
sphere around the chassis, which is enough against walls and furniture and cheap in MJX.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

ROBOT_BODY = "jetbot"
CAMERA = "jetbot_cam"
COLLISION_GEOM = "jetbot_collision"
JOINTS = ("jetbot_x", "jetbot_y", "jetbot_yaw")
WHEEL_JOINTS = ("jetbot_wheel_left", "jetbot_wheel_right")
ROBOT_GROUP = 3  # geom group hidden from the robot's own camera


@dataclasses.dataclass(frozen=True)
class JetbotConfig:
    """Physical Jetbot parameters (metres, kilograms, degrees for the FOV)."""

    cam_height: float = 0.21
    cam_forward: float = 0.05
    hfov_deg: float = 90.0
    radius: float = 0.09  # collision sphere
    wheel_radius: float = 0.03
    wheel_base: float = 0.10
    chassis_mass: float = 0.6
    contact_margin: float = 0.03  # contacts engage this far from a surface, so the robot never sinks in
    servo_response: float = 0.6  # fraction of the velocity error a chassis servo removes per physics step
    servo_force: float = 8.0  # chassis servo force limit (N): bounds how hard the robot pushes into obstacles


# Camera looking along body +x with body z up: MuJoCo cameras look along their -z axis.
_CAM_MAT = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _mat_to_quat(mat: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, np.float64).reshape(-1))
    return quat


def add_jetbot(spec: mujoco.MjSpec, cfg: JetbotConfig) -> None:
    """Insert the Jetbot into `spec` (in place). The body sits at the origin, so qpos[:3] is the world pose."""
    if spec.body(ROBOT_BODY) is not None:
        raise ValueError(f"scene already contains a body named {ROBOT_BODY!r}; remove it, the loader inserts the robot")
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER  # same discrete dynamics in C MuJoCo and MJX
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_GRAVITY
    spec.add_material(name="jetbot_black", rgba=[0.08, 0.08, 0.08, 1.0])
    spec.add_material(name="jetbot_green", rgba=[0.1, 0.45, 0.2, 1.0])
    body = spec.worldbody.add_body(name=ROBOT_BODY, pos=[0.0, 0.0, 0.0])
    slide = mujoco.mjtJoint.mjJNT_SLIDE
    hinge = mujoco.mjtJoint.mjJNT_HINGE
    body.add_joint(name=JOINTS[0], type=slide, axis=[1, 0, 0], armature=0.05)
    body.add_joint(name=JOINTS[1], type=slide, axis=[0, 1, 0], armature=0.05)
    body.add_joint(name=JOINTS[2], type=hinge, axis=[0, 0, 1], armature=0.002, ref=0.0)
    sphere, box, cyl = mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER
    body.add_geom(
        name=COLLISION_GEOM,
        type=sphere,
        size=[cfg.radius, 0, 0],
        pos=[0, 0, cfg.radius],
        mass=cfg.chassis_mass,
        margin=cfg.contact_margin,
        group=ROBOT_GROUP,
        rgba=[0, 0, 0, 0],
        contype=2,
        conaffinity=1,
    )
    visual = dict(contype=0, conaffinity=0, group=ROBOT_GROUP, mass=0.0)
    body.add_geom(
        name="jetbot_chassis", type=box, size=[0.075, 0.05, 0.03], pos=[0, 0, 0.06], material="jetbot_black", **visual
    )
    body.add_geom(
        name="jetbot_board", type=box, size=[0.06, 0.045, 0.005], pos=[0, 0, 0.095], material="jetbot_green", **visual
    )
    body.add_geom(
        name="jetbot_caster", type=sphere, size=[0.012, 0, 0], pos=[-0.06, 0, 0.012], material="jetbot_black", **visual
    )
    body.add_geom(
        name="jetbot_mast",
        type=box,
        size=[0.01, 0.02, (cfg.cam_height - 0.1) / 2],
        pos=[cfg.cam_forward - 0.015, 0, 0.1 + (cfg.cam_height - 0.1) / 2],
        material="jetbot_black",
        **visual,
    )
    body.add_camera(
        name=CAMERA, pos=[cfg.cam_forward, 0, cfg.cam_height], quat=_mat_to_quat(_CAM_MAT), fovy=cfg.hfov_deg
    )
    wheel_quat = _mat_to_quat(np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]))  # cylinder axis along body y
    for side, name in zip((1, -1), WHEEL_JOINTS, strict=True):
        wheel = body.add_body(name=name + "_body", pos=[0.02, side * cfg.wheel_base / 2, cfg.wheel_radius])
        wheel.add_joint(name=name, type=hinge, axis=[0, 1, 0], armature=1e-4, damping=1e-4)
        wheel.add_geom(
            type=cyl,
            size=[cfg.wheel_radius, 0.008, 0],
            quat=wheel_quat,
            mass=0.02,
            material="jetbot_black",
            **{k: v for k, v in visual.items() if k != "mass"},
        )
    kv = {JOINTS[0]: 1.0, JOINTS[1]: 1.0, JOINTS[2]: 1.0, WHEEL_JOINTS[0]: 1.0, WHEEL_JOINTS[1]: 1.0}  # see tune_servos
    force = {JOINTS[0]: cfg.servo_force, JOINTS[1]: cfg.servo_force, JOINTS[2]: cfg.servo_force / 40.0}
    for joint, gain in kv.items():
        act = spec.add_actuator(name=joint + "_servo", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=gain)
        if joint in force:
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-force[joint], force[joint]]


def tune_servos(model: mujoco.MjModel, cfg: JetbotConfig) -> None:
    """Set each servo's gain from its joint's inertia so that an explicit Euler step removes `servo_response`
    of the velocity error (stable for any timestep, and identical in C MuJoCo and MJX). In place."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    inertia = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, inertia)
    for a in range(model.nu):
        dof = model.jnt_dofadr[model.actuator_trnid[a, 0]]
        kv = cfg.servo_response * inertia[dof, dof] / model.opt.timestep
        model.actuator_gainprm[a, 0] = kv
        model.actuator_biasprm[a, 2] = -kv
