"""Run an exported agent on the Jetbot or on the virtual one.

    python -m tvenet_jax.deploy --backend virtual --scene scenes/examples/studio.xml --export DIR --steps 50 \
        --out RUN [--camera tvenet_jax/deploy/calibrations/jetbot_imx219_160.yaml [--frame-size csi]]
    python -m tvenet_jax.deploy --backend jetbot --export DIR --steps 500 --out RUN [--camera csi]

Prints one line per step (action, its distribution, the pose estimate, and the prepare / inference / record
/ image-write times of the paper's Table 1) and the medians at the end; with --out writes the trajectory, the
maps and picture panels (see `tvenet_jax.deploy.record`). Exit status 0 when all steps ran, 2 when the safety
path stopped the run (camera lost, motion timeout).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from tvenet_jax.core.modes import add_goal_rule_args, goal_rule_overrides
from tvenet_jax.deploy.hardware import CameraLost, CameraSource, JetbotMotors, MotionCalibration, csi_pipeline
from tvenet_jax.deploy.loop import format_table, run_loop
from tvenet_jax.deploy.record import Recorder
from tvenet_jax.deploy.runtime import RobotAgent


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.deploy", description=__doc__.split("\n\n")[0])
    p.add_argument("--backend", choices=("virtual", "jetbot"), required=True)
    p.add_argument("--export", required=True, help="folder written by `python -m tvenet_jax.export`")
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--scene", help="MJCF scene (virtual backend)")
    p.add_argument("--out", help="write trajectory, maps and pictures here")
    p.add_argument("--engine", choices=("torchscript", "torch", "onnx"), default="torchscript")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="inference threads (default: torch's; use 1 on a CPU shared with other jobs)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise-scale", type=float, default=1.0, help="virtual: actuation/odometry noise scale")
    p.add_argument(
        "--camera",
        default=None,
        help="jetbot: 'csi' (default), a device index, or a GStreamer pipeline; virtual: a calibration file "
        "(OpenCV / ROS camera_info YAML or JSON, e.g. tvenet_jax/deploy/calibrations/jetbot_imx219_160.yaml) "
        "to render through, or 'sim' (default: the camera in the export's sim config)",
    )
    p.add_argument(
        "--frame-size",
        default="csi",
        help="virtual --camera: size of the frames the runtime receives from that camera: 'csi' (the CSI "
        "pipeline's output, 224x224, aspect not kept), 'native' (the calibration's size) or WxH",
    )
    p.add_argument(
        "--latency-frames", type=int, default=0, help="virtual: the camera delivers the frame of N actions ago"
    )
    add_goal_rule_args(p, "the export's")
    p.add_argument("--frame-timeout", type=float, default=2.0, help="seconds without a frame = camera lost")
    p.add_argument("--motion-timeout", type=float, default=3.0, help="seconds one motion may take (watchdog)")
    cal = MotionCalibration()
    for name in ("forward_speed", "forward_s", "turn_speed", "turn_s", "left_trim", "right_trim", "settle_s"):
        p.add_argument(
            f"--{name.replace('_', '-')}",
            type=float,
            default=getattr(cal, name),
            help=f"jetbot motion calibration (default {getattr(cal, name)})",
        )
    args = p.parse_args(argv)
    if args.backend == "virtual" and not args.scene:
        p.error("--backend virtual needs --scene FILE.xml")
    if args.camera is None:
        args.camera = "csi" if args.backend == "jetbot" else "sim"
    if args.backend == "jetbot" and args.camera.lower().endswith((".yaml", ".yml", ".json")):
        p.error(f"--camera {args.camera}: a calibration file is for --backend virtual; on the robot --camera is "
                "the frame source ('csi', a device index or a GStreamer pipeline)")
    if args.steps < 1:
        p.error(f"--steps {args.steps}: need at least 1 step")
    for name in ("noise_scale", "frame_timeout", "motion_timeout"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value >= 0):
            p.error(f"--{name.replace('_', '-')} {value}: must be a finite number >= 0")
    if args.latency_frames < 0:
        p.error(f"--latency-frames {args.latency_frames}: must be >= 0")
    if args.threads is not None and args.threads < 1:
        p.error(f"--threads {args.threads}: must be >= 1")
    return args


def _devices(args, agent: RobotAgent):
    if args.backend == "virtual":
        from tvenet_jax.deploy.virtual import VirtualJetbot, frames_camera
        camera = None if args.camera == "sim" else frames_camera(args.camera, args.frame_size)
        bot = VirtualJetbot(
            args.scene,
            agent.manifest.get("sim"),
            seed=args.seed,
            noise_scale=args.noise_scale,
            image_size=agent.config.image_size,
            camera=camera,
            latency_frames=args.latency_frames,
            agent=agent.config,  # the map the exported agent was trained with must hold the scene
        )
        return bot.camera, bot.motors, bot
    source = (
        csi_pipeline()
        if args.camera == "csi"
        else (int(args.camera) if args.camera.isdigit() else args.camera)
    )
    cal = MotionCalibration(
        **{
            k: getattr(args, k)
            for k in (
                "forward_speed",
                "forward_s",
                "turn_speed",
                "turn_s",
                "left_trim",
                "right_trim",
                "settle_s",
            )
        }
    )
    motors = JetbotMotors(cal)
    try:
        camera = CameraSource(source)
    except Exception:
        motors.stop()
        raise
    return camera, motors, None


def _check_out(out: str) -> None:
    """--out must be a folder we can write, checked before the robot moves."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {path}: is a file, not a folder; choose another --out")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write_probe"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ValueError(f"--out {path}: cannot write there ({e.strerror or e}); choose a writable --out") from None


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    try:
        if args.out:
            _check_out(args.out)
        if args.backend == "virtual":  # the scene's checks (MuJoCo only), before loading networks or jax
            from scenes.validate import check_model, load_model

            check_model(load_model(args.scene), f"--scene {args.scene}")
        agent = RobotAgent(args.export, engine=args.engine, seed=args.seed, num_threads=args.threads)
        if rules := goal_rule_overrides(args):
            agent.settings = agent.settings.replace(**rules)
    except (FileNotFoundError, ValueError, ImportError) as e:
        print(f"deploy: error: {e}", file=sys.stderr)
        return 1
    try:
        camera, motors, bot = _devices(args, agent)
    except (ImportError, CameraLost, FileNotFoundError, ValueError) as e:  # ValueError: SceneError, bad sim
        print(f"deploy: error: {e}", file=sys.stderr)
        return 1
    recorder = Recorder(args.out) if args.out else None
    try:
        result = run_loop(
            agent, camera, motors, args.steps, recorder, args.frame_timeout, args.motion_timeout
        )
    finally:
        camera.close()
        motors.close()
        if recorder is not None:
            recorder.close()
    print(
        format_table(
            {f"{args.backend} ({args.engine})": result.medians()},
            f"Time per step (s), median over {max(result.steps - 1, 1)} steps",
        )
    )
    summary = f"deploy: {result.steps} steps, {result.reason}; explored {agent.explored_cells()} cells"
    if bot is not None:
        tp = bot.true_pose()
        summary += f"; true pose ({tp[0]:+.2f}, {tp[1]:+.2f}, {tp[2]:+.2f}), {bot.collisions} collisions"
        if bot.coverage is not None:
            area, ratio = bot.coverage.area_m2()
            summary += f"; coverage {area:.2f} m2 ({100 * ratio:.0f} % of the floor, ground truth)"
    print(summary)
    return 0 if result.reason == "done" else 2


if __name__ == "__main__":
    sys.exit(main())
