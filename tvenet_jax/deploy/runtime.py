"""The TVENet agent on the robot: exported networks + NumPy maps + host A*, one step per camera frame.

Reads the export's `manifest.json["agent"]`: the trainer's `AgentConfig` (`core.config`) and the trained pose gate.
Mirrors `tvenet_jax.agents.tvenet` (the JAX agent's `TVENetAgent.act`) step by step:
1. perceive: the mapper predicts the ego map from RGB; odometry (here: the commanded motion of the last action,
   0.25 m / 10 deg, unless measured odometry is given) composes the pose, and the pose estimator's correction
   (from the current ego map and the previous one warped by odometry) is bounded and weighted by the shared rule
   of `core.pose_rule` (`bounded_correction`, `correction_weight` of the exported register_pose / pose_gate),
   then map matching against the map so far (`core.localize`, where the agent config enables it; with commanded
   odometry it first tests whether the commanded move happened in full, half or not at all, `match_motion`,
   since a FORWARD into a wall moves a robot without wheel encoders by nothing); the ego map
   is registered into the global map with that pose; the held short-term goal counts as reached if the new pose
   is within `success_radius` of it;
2. every `local_steps` steps the Global Policy samples a long-term goal cell from the G x G view of the
   *updated* maps, masked to goal cells holding frontier of the map (`mapping.goal_mask`);
3. the host A* (`core.astar.plan_on_map`) on the global map gives a short-term goal `step_m` along the path, held
   until reached, a new long-term goal, no path, or `stg_timeout` steps (A* runs only when a new one is needed);
4. the Local Policy (RGB, distance and angle to the short-term goal, step, GRU state) gives the action
   distribution, and the action is *sampled* from it, as the paper does on the Jetbot.
Imports only torch, NumPy and OpenCV (never jax).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from tvenet_jax.core.astar import MapPlan, plan_on_map
from tvenet_jax.core.camera import center_square
from tvenet_jax.core.config import AgentConfig
from tvenet_jax.core.frames import cell_to_world, compose, world_to_cell_index
from tvenet_jax.core.localize import match_motion, match_pose
from tvenet_jax.core.modes import GOAL_ARRIVAL_M
from tvenet_jax.core.pose_rule import bounded_correction
from tvenet_jax.deploy import mapping
from tvenet_jax.deploy.engines import load_engine, read_manifest
from tvenet_jax.deploy.settings import AgentSettings


@dataclasses.dataclass
class PreparedInput:
    """Network inputs of one frame: mapper_rgb / lp_rgb float32[1, 3, S, S] in [0, 1] (NCHW)."""

    mapper_rgb: np.ndarray
    lp_rgb: np.ndarray


@dataclasses.dataclass
class StepOutput:
    """One agent step.

    action int: sampled action id; probs float32[A]: the action distribution it was drawn from; value
    float; t int: step index; pose float64[3]: estimated map-frame pose (x, y, yaw) after registration; cell
    (i, j): its map cell; ego float32[V, V, 2]: predicted ego map; correction float64[3]: the pose
    estimator's correction applied this step (bounded and weighted; zeros when not applied); goal_cell (i, j):
    long-term goal; new_goal: the goal was chosen this step; goal_mask bool[grid^2]: the goal cells it was
    sampled among (None on other steps); reached: this move reached the held short-term goal; replanned: A* ran
    this step and set the short-term goal; plan: the result of the last A* run, whose stg_xy is the held
    short-term goal; stg_age: steps it has been held; rho, phi: polar short-term goal; timings: seconds per
    stage (mapper, pose, register, global, plan, local).
    """

    action: int
    probs: np.ndarray
    value: float
    t: int
    pose: np.ndarray
    cell: tuple[int, int]
    ego: np.ndarray
    correction: np.ndarray
    goal_cell: tuple[int, int]
    new_goal: bool
    goal_mask: np.ndarray | None
    reached: bool
    replanned: bool
    plan: MapPlan
    stg_age: int
    rho: float
    phi: float
    timings: dict[str, float]


def softmax(logits: np.ndarray) -> np.ndarray:
    z = np.asarray(logits, np.float64) - np.max(logits)
    p = np.exp(z)
    return p / p.sum()


def to_square(rgb: np.ndarray) -> np.ndarray:
    """Centre crop of an [H, W, 3] image to its shorter side (`core.camera.center_square`, the crop the simulator
    models for a calibrated camera, `core.camera.network_camera`)."""
    top, left, s = center_square(*rgb.shape[:2])
    return rgb[top : top + s, left : left + s]


def image_tensor(rgb: np.ndarray, size: int) -> np.ndarray:
    """uint8 RGB [H, W, 3] -> float32[1, 3, size, size] in [0, 1] (centre crop, area resize)."""
    sq = to_square(rgb)
    if sq.shape[0] != size:
        interp = cv2.INTER_AREA if sq.shape[0] > size else cv2.INTER_LINEAR
        sq = cv2.resize(sq, (size, size), interpolation=interp)
    return np.ascontiguousarray(sq.transpose(2, 0, 1)[None], dtype=np.float32) / np.float32(255.0)


class RobotAgent:
    """Loads an export folder (`python -m tvenet_jax.export`) and runs the agent loop on the host.

    engine: 'torchscript' (default, torch only), 'torch' (the `.pt` state dicts in the torch mirrors of
    `deploy.torch_modules`, torch only) or 'onnx' (onnxruntime); seed: action/goal sampling;
    num_threads: torch (and onnxruntime) intra-op threads, None leaves torch's default; onnx_providers:
    onnxruntime execution providers (default CPU; e.g. ["TensorrtExecutionProvider",
    "CUDAExecutionProvider"] on a Jetson).
    """

    def __init__(
        self,
        export_dir: str | Path,
        engine: str = "torchscript",
        seed: int = 0,
        num_threads: int | None = None,
        onnx_providers: list[str] | None = None,
    ):
        self.export_dir = Path(export_dir)
        if not self.export_dir.is_dir():
            raise FileNotFoundError(
                f"{self.export_dir}: export folder not found; create it with `python -m "
                "tvenet_jax.export --checkpoint DIR --out DIR`"
            )
        self.manifest = read_manifest(self.export_dir)
        if "agent" not in self.manifest:
            raise ValueError(
                f"{self.export_dir / 'manifest.json'}: no 'agent' section (written by export_all "
                "alone?); export with `python -m tvenet_jax.export` to get the runtime settings"
            )
        self.settings = AgentSettings.from_dict(self.manifest["agent"])
        a = self.config
        if num_threads:
            torch.set_num_threads(int(num_threads))

        def load(name):
            return load_engine(self.export_dir, self.manifest, name, engine, num_threads, onnx_providers, a.nets)

        self.mapper, self.pose_net = load(a.mapper_kind), load("pose")
        self.global_policy, self.local_policy = load("global_policy"), load("local_policy")
        self.engine = engine
        self.seed = seed
        self.reset()

    @property
    def config(self) -> AgentConfig:
        """The agent's config (the trainer's `AgentConfig`, from the manifest)."""
        return self.settings.agent

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode: empty maps, the robot at the map centre with yaw 0."""
        a = self.config
        m, v = a.maps.map_size, a.maps.ego_size
        self.rng = np.random.default_rng(self.seed if seed is None else seed)
        self.global_map = np.zeros((m, m, 2), np.float32)
        self.visited = np.zeros((m, m), np.float32)
        self.pose = np.zeros(3)
        self.prev_ego = np.zeros((v, v, 2), np.float32)
        self.h = np.zeros((1, a.lp_hidden), np.float32)
        self.goal_cell = (m // 2, m // 2)
        self.goal_index = 0
        # the held short-term goal (JAX TVENetState.stg_*): map-frame xy, held?, A* result, steps held
        self.stg_xy = self.pose[:2].copy()
        self.stg_valid = False
        self.stg_age = 0
        self.plan: MapPlan | None = None
        self.t = 0
        self.last_action: int | None = None

    def prepare(self, rgb: np.ndarray) -> PreparedInput:
        """Camera frame uint8 RGB [H, W, 3] (any size; centre-cropped to square) -> network inputs."""
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"frame must be uint8 RGB [H, W, 3], got {rgb.dtype} {rgb.shape}")
        a = self.config
        mapper_rgb = image_tensor(rgb, a.image_size)
        lp_rgb = mapper_rgb if a.lp_image_size == a.image_size else image_tensor(rgb, a.lp_image_size)
        return PreparedInput(mapper_rgb, lp_rgb)

    def commanded_delta(self) -> np.ndarray:
        """Odometry of the last action from its commanded motion (zero before the first action)."""
        if self.last_action is None:
            return np.zeros(3)
        return np.asarray(self.settings.nominal_deltas[self.last_action], np.float64)

    def _decide_goal(self) -> np.ndarray:
        """Sample a long-term goal among the allowed goal cells (`tvenet.decide_goals`); returns the mask."""
        a = self.config
        view = mapping.policy_view(self.global_map, self.visited, self.pose, a)
        mask = mapping.goal_mask(self.global_map, a.goal_grid, a.goal_mask, a.frontier_min_unknown)
        logits, _ = self.global_policy(view.transpose(2, 0, 1)[None])
        logits = np.where(mask, logits[0].astype(np.float64), -1e9)  # tvenet.masked_logits
        index = int(self.rng.choice(logits.shape[-1], p=softmax(logits)))
        self.goal_index = index
        if a.goal_point == "frontier":
            self.goal_cell = mapping.frontier_point(self.global_map, self.pose, index, a)
        else:
            self.goal_cell = mapping.goal_cell_of(index, a.maps.map_size, a.goal_grid)
        return mask

    def _goal_over(self) -> bool:
        """Whether the held long-term goal is over before its period (`tvenet.goal_over`): the robot is within
        GOAL_ARRIVAL_M of the goal point, or, under the frontier goal mask, the goal cell holds no frontier of the
        map any more."""
        a = self.config
        d = cell_to_world(np.asarray(self.goal_cell), a.maps.mapg) - self.pose[:2]
        mask = mapping.goal_mask(self.global_map, a.goal_grid, a.goal_mask, a.frontier_min_unknown)
        return bool(np.hypot(d[0], d[1]) < GOAL_ARRIVAL_M) or not bool(mask[self.goal_index])

    def _perceive(self, ego: np.ndarray, delta: np.ndarray, commanded: bool) -> tuple[np.ndarray, np.ndarray]:
        """The pose of this frame (`tvenet.perceive`): odometry composed with the estimator's correction,
        bounded to 3 sigma of odometry noise and weighted by the exported rule, then map matching (a `commanded`
        odometry's translation first tested against the map, `match_motion`). Returns (pose, correction)."""
        correction = np.zeros(3)
        if self.t == 0:
            return self.pose, correction
        a = self.config
        ego32 = ego.astype(np.float32)
        if a.localize.enabled and commanded and np.any(delta[:2]):
            delta = match_motion(self.global_map, ego32, self.pose.astype(np.float32), delta, a.maps.mapg,
                                 a.maps.ego, a.localize).astype(np.float64)
        weight = self.settings.correction_weight
        if weight:
            warped = mapping.warp_ego_by_delta(self.prev_ego, delta, self.config.maps)
            nchw = lambda x: x.transpose(2, 0, 1)[None]  # noqa: E731
            raw = np.asarray(self.pose_net(nchw(ego), nchw(warped))[0][0], np.float32)
            correction = weight * bounded_correction(raw).astype(np.float64)
        pose = compose(compose(self.pose, delta), correction)
        if a.localize.enabled:  # map matching against the map so far (`core.localize`, as the JAX agent)
            pose = match_pose(self.global_map, ego32, pose.astype(np.float32), a.maps.mapg, a.maps.ego,
                              a.localize).astype(np.float64)
        return pose, correction

    def _track_short_term_goal(self, new_pose: np.ndarray) -> bool:
        """Whether the move to new_pose reached the held short-term goal (`tvenet.track_short_term_goal`): it
        is then dropped."""
        d = np.asarray(self.stg_xy, np.float64) - new_pose[:2]
        reached = self.stg_valid and self.t > 0 and float(np.hypot(d[0], d[1])) < self.config.success_radius
        self.stg_valid = self.stg_valid and not reached
        return reached

    def _plan(self, new_goal: bool) -> bool:
        """Keep the held short-term goal, or plan a new one when none is held, a new long-term goal was chosen,
        or it was held `stg_timeout` steps (`tvenet.plan`). Returns whether A* ran."""
        a = self.config
        replan = not self.stg_valid or new_goal or self.stg_age >= a.stg_timeout or self.plan is None
        if replan:
            self.plan = plan_on_map(self.global_map, self.pose, self.goal_cell, a.maps.mapg, a.robot_radius, a.step_m,
                                    a.planner_downsample)
            self.stg_xy = np.asarray(self.plan.stg_xy, np.float64)
            self.stg_valid = bool(self.plan.found and self.plan.stg_dist_m > 0)
            self.stg_age = 0
        else:
            self.stg_age += 1
        return replan

    def act(self, inp: PreparedInput, odom_delta: np.ndarray | None = None) -> StepOutput:
        """One agent step. odom_delta: body-frame motion since the last frame; None uses `commanded_delta`."""
        a = self.config
        times: dict[str, float] = {}
        clock = time.perf_counter()

        def lap(name):
            nonlocal clock
            now = time.perf_counter()
            times[name] = now - clock
            clock = now

        ego = np.ascontiguousarray(self.mapper(inp.mapper_rgb)[0][0].transpose(1, 2, 0))
        lap("mapper")
        commanded = odom_delta is None
        delta = self.commanded_delta() if commanded else np.asarray(odom_delta, np.float64)
        pose, correction = self._perceive(ego, delta, commanded)
        reached = self._track_short_term_goal(pose)
        self.pose = pose
        lap("pose")
        mapping.register(self.global_map, ego, self.pose, a.maps)
        mapping.mark_visited(self.visited, self.pose, a.maps)
        self.prev_ego = ego
        lap("register")
        new_goal = self.t % a.local_steps == 0 or (a.goal_until == "arrival" and self._goal_over())
        mask = self._decide_goal() if new_goal else None
        lap("global")
        replanned = self._plan(new_goal)
        rho, phi = mapping.goal_polar(self.pose, self.stg_xy)
        lap("plan")
        logits, value, h = self.local_policy(
            inp.lp_rgb, np.float32([rho]), np.float32([phi]), np.int32([a.policy_step(self.t)]), self.h
        )
        logits = logits[0].astype(np.float64)
        if not a.allow_stop:
            logits[self.settings.actions["STOP"]] = -1e9
        probs = softmax(logits)
        action = int(self.rng.choice(len(probs), p=probs))
        lap("local")
        cell = tuple(int(c) for c in np.clip(world_to_cell_index(self.pose[:2], a.maps.mapg), 0, a.maps.map_size - 1))
        out = StepOutput(
            action=action,
            probs=probs.astype(np.float32),
            value=float(value[0]),
            t=self.t,
            pose=self.pose.copy(),
            cell=cell,
            ego=ego,
            correction=correction,
            goal_cell=self.goal_cell,
            new_goal=new_goal,
            goal_mask=mask,
            reached=reached,
            replanned=replanned,
            plan=self.plan,
            stg_age=self.stg_age,
            rho=rho,
            phi=phi,
            timings=times,
        )
        self.h = h
        self.t += 1
        self.last_action = action
        return out

    def step(self, rgb: np.ndarray, odom_delta: np.ndarray | None = None) -> StepOutput:
        return self.act(self.prepare(rgb), odom_delta)

    def explored_cells(self) -> int:
        return int((self.global_map[..., 1] > 0.5).sum())
