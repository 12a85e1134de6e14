"""Robot-runtime latency in the layout of the paper's Table 1: `python -m tvenet_jax.bench.deploy`.

For each network size (`paper`: `NetworksConfig()` with the paper's maps, M = 480, V = 64, G = 240, S = 128;
`small`: the CPU training default, `NetworksConfig.small()`, M = 192, V = 32, G = 64, S = 64) the torch
mirrors are built with random weights (latency does not depend on the values), traced to TorchScript (and
exported to ONNX for `--engines onnx`) into a temporary export folder, and the deploy loop
(`tvenet_jax.deploy.loop`) runs `--steps` steps on camera frames of a moving synthetic scene with motors that
do nothing, recording and writing pictures to a temporary folder. Reports the median seconds per column
(prepare input, inference, record, image write) and the inference stages, with `--threads` threads.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from tvenet_jax.deploy.engines import TORCHSCRIPT_SUFFIX, save_torchscript
from tvenet_jax.deploy.loop import COLUMNS, format_table, run_loop
from tvenet_jax.deploy.record import Recorder
from tvenet_jax.deploy.runtime import RobotAgent
from tvenet_jax.deploy.settings import AgentSettings
from tvenet_jax.deploy.torch_modules import build_torch

PAPER_RESULTS = {
    "paper: RTX 3090": {"prepare": 0.0026, "inference": 0.1148, "record": 0.0391, "image_write": 0.2088},
    "paper: Jetson Nano": {"prepare": 0.0066, "inference": 1.51, "record": 0.204, "image_write": 2.25},
}
STAGES = ("global", "mapper", "pose", "register", "plan", "local")


def train_config(size: str):
    """TrainConfig of a benchmark size ('paper' or 'small')."""
    if size == "paper":
        from train.configs.paper import get_config
    elif size == "small":
        from train.configs.default import get_config
    else:
        raise ValueError(f"size must be 'paper' or 'small', got {size!r}")
    return get_config()


def torch_inputs(name: str, settings: AgentSettings) -> tuple[torch.Tensor, ...]:
    """Example NCHW inputs (batch 1) of an exported network, for tracing."""
    s = settings.agent
    if name in ("tfpm", "resnet18"):
        return (torch.rand(1, 3, s.image_size, s.image_size),)
    if name == "pose":
        v = s.maps.ego_size
        return torch.rand(1, 2, v, v), torch.rand(1, 2, v, v)
    if name == "global_policy":
        return (torch.rand(1, 4, s.global_map_size, s.global_map_size),)
    if name == "local_policy":
        return (
            torch.rand(1, 3, s.lp_image_size, s.lp_image_size),
            torch.rand(1) * 3,
            torch.rand(1) * 6 - 3,
            torch.randint(0, 500, (1,), dtype=torch.int32),
            torch.zeros(1, s.lp_hidden),
        )
    raise ValueError(f"unknown network {name!r}")


def random_modules(cfg, seed: int = 0) -> dict[str, torch.nn.Module]:
    """The agent's torch mirrors (configured mapper, pose, global and local policy), torch's random init."""
    torch.manual_seed(seed)
    names = (cfg.nets.mapper.kind, "pose", "global_policy", "local_policy")
    return {n: build_torch(n, cfg.nets).eval() for n in names}


def write_export(
    modules: dict[str, torch.nn.Module],
    settings: AgentSettings,
    out_dir: str | Path,
    sim: dict | None = None,
    onnx: bool = False,
) -> Path:
    """An export folder the runtime can load (state dicts and TorchScript, optionally ONNX, manifest with the agent
    settings)."""
    from tvenet_jax.export.onnx_export import export_onnx

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    manifest = {
        "format": "tvenet_jax-export-1",
        "networks": {},
        "agent": settings.to_dict(),
        "random_weights": True,
    }
    if sim is not None:
        manifest["sim"] = sim
    for name, module in modules.items():
        ex = torch_inputs(name, settings)
        torch.save(module.state_dict(), out / f"{name}.pt")
        files = {"state_dict": f"{name}.pt",
                 "torchscript": save_torchscript(module, ex, out / f"{name}{TORCHSCRIPT_SUFFIX}").name}
        if onnx:
            with torch.no_grad():
                outs = module(*ex)
            n_out = len(outs) if isinstance(outs, tuple) else 1
            export_onnx(
                module,
                ex,
                out / f"{name}.onnx",
                [f"in{i}" for i in range(len(ex))],
                [f"out{i}" for i in range(n_out)],
            )
            files["onnx"] = f"{name}.onnx"
        manifest["networks"][name] = {"files": files}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return out


class SyntheticCamera:
    """Frames of a textured pattern that shifts every read (so every step sees a different image)."""

    def __init__(self, size: int, seed: int = 0):
        rng = np.random.default_rng(seed)
        base = rng.integers(0, 256, (size // 8 + 1, 2 * size // 8 + 1, 3), dtype=np.uint8)
        self.base = np.kron(base, np.ones((8, 8, 1), np.uint8))
        self.size, self.k = size, 0

    def read(self, timeout_s: float = 1.0) -> np.ndarray:
        del timeout_s
        off = self.k % self.size
        self.k += 3
        return np.ascontiguousarray(self.base[: self.size, off : off + self.size])

    def close(self) -> None:
        pass


class NullMotors:
    def execute(self, action: int) -> None:
        pass

    def stop(self) -> None:
        pass

    def close(self) -> None:
        pass


def quantize_mapper(export: Path, cfg, seed: int = 0, frames: int = 16) -> dict:
    """Quantise the export's mapper to int8 (`deploy.quantize`, calibrated on `frames` synthetic camera frames)
    and compare it with the float one on `frames` others: mask IoU of occupied / explored (> 0.5) and the largest
    probability difference. With the bench's random weights the IoU only says how far int8 moves the outputs; the
    accuracy cost of trained weights is in docs/PERFORMANCE.md."""
    import onnxruntime as ort

    from tvenet_jax.deploy.quantize import mask_iou, quantize_export
    from tvenet_jax.deploy.runtime import image_tensor

    s = cfg.nets.mapper.kind
    size = cfg.env.image_size
    cam = SyntheticCamera(size, seed + 1)
    shots = [image_tensor(cam.read(), size) for _ in range(2 * frames)]
    t0 = time.perf_counter()
    quantize_export(export, {s: [(f,) for f in shots[:frames]]})
    files = json.loads((export / "manifest.json").read_text())["networks"][s]["files"]
    sessions = [
        ort.InferenceSession(str(export / files[k]), providers=["CPUExecutionProvider"]) for k in ("onnx_float", "onnx")
    ]
    name = sessions[0].get_inputs()[0].name
    a, b = (np.concatenate([sess.run(None, {name: f})[0] for f in shots[frames:]]) for sess in sessions)
    return {
        "int8_quantize_s": time.perf_counter() - t0,
        "int8_iou_occupied": mask_iou(a[:, 0], b[:, 0]),
        "int8_iou_explored": mask_iou(a[:, 1], b[:, 1]),
        "int8_max_abs_diff": float(np.abs(a - b).max()),
    }


def bench(size: str, engine: str, steps: int, threads: int, seed: int = 0) -> dict:
    """Median seconds per Table 1 column and per inference stage for one size and engine ('torchscript',
    'onnx', or 'onnx-int8': ONNX Runtime with the mapper quantised to int8, `quantize_mapper`)."""
    cfg = train_config(size)
    settings = AgentSettings.from_train_config(cfg)
    int8 = engine == "onnx-int8"
    engine = "onnx" if int8 else engine
    with tempfile.TemporaryDirectory(prefix="tvenet_bench_") as tmp:
        export = write_export(
            random_modules(cfg, seed), settings, Path(tmp) / "export", onnx=(engine == "onnx")
        )
        quant = quantize_mapper(export, cfg, seed) if int8 else {}
        agent = RobotAgent(export, engine=engine, seed=seed, num_threads=threads)
        cam = SyntheticCamera(settings.agent.image_size, seed)
        warm = run_loop(
            agent, cam, NullMotors(), 3, None, log=None
        )  # TorchScript profiling runs, allocations
        agent.reset()
        recorder = Recorder(Path(tmp) / "run")
        t0 = time.perf_counter()
        result = run_loop(agent, cam, NullMotors(), steps, recorder, log=None)
        wall = time.perf_counter() - t0
        recorder.close()
    med = result.medians()
    med["steps"] = result.steps
    med["inference_mean"] = float(np.mean([t.inference for t in result.timings]))
    goal_steps = [t.stages["global"] for k, t in enumerate(result.timings) if k % settings.agent.local_steps == 0]
    med["global_on_goal_steps"] = float(np.median(goal_steps))
    med["wall_per_step"] = wall / max(result.steps, 1)
    med["warmup_first_step"] = warm.timings[0].inference
    med.update(quant)
    return med


def interleaved(size: str, steps: int, threads: int, seed: int = 0) -> dict[str, dict]:
    """Float and int8-mapper agents (`quantize_mapper`) of one random-weights export stepped in turn on the same
    synthetic frames, so both see the same load of a shared CPU: {setup: wall seconds of `act` (median, mean)
    and the median of each stage}."""
    import shutil

    cfg = train_config(size)
    settings = AgentSettings.from_train_config(cfg)
    with tempfile.TemporaryDirectory(prefix="tvenet_bench_") as tmp:
        export = write_export(random_modules(cfg, seed), settings, Path(tmp) / "float", onnx=True)
        export8 = Path(tmp) / "int8"
        shutil.copytree(export, export8)
        quant = quantize_mapper(export8, cfg, seed)
        agents = {
            "float": RobotAgent(export, engine="onnx", seed=seed, num_threads=threads),
            "int8 mapper": RobotAgent(export8, engine="onnx", seed=seed, num_threads=threads),
        }
        cam = SyntheticCamera(settings.agent.image_size, seed)
        runs = {k: [] for k in agents}
        for t in range(steps + 3):
            frame = cam.read()
            for k, agent in agents.items():
                inp = agent.prepare(frame)
                t0 = time.perf_counter()
                out = agent.act(inp)
                if t >= 3:  # warm-up
                    runs[k].append((time.perf_counter() - t0, out.timings))
    res = {}
    for k, r in runs.items():
        walls = [w for w, _ in r]
        res[k] = {"median": float(np.median(walls)), "mean": float(np.mean(walls))}
        res[k].update({f"stage.{s}": float(np.median([st[s] for _, st in r])) for s in STAGES})
    res["int8 mapper"].update(quant)
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tvenet_jax.bench.deploy", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--sizes", default="paper,small")
    p.add_argument(
        "--engines", default="torchscript", help="comma-separated: torchscript, onnx, onnx-int8 (int8 mapper)"
    )
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", help="also write the numbers here")
    p.add_argument(
        "--interleave",
        action="store_true",
        help="instead: float vs int8-mapper ONNX agents stepped in turn on the same frames (a shared CPU's load "
        "hits both alike); prints wall time of the agent step per size",
    )
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    load_before = os.getloadavg()[0]
    if args.interleave:
        out = {}
        for size in args.sizes.split(","):
            out[size] = res = interleaved(size, args.steps, args.threads)
            print(f"\n{size}, {args.steps} interleaved steps, {args.threads} threads:")
            for k, r in res.items():
                st = " ".join(f"{s} {r['stage.' + s] * 1e3:.1f}" for s in STAGES)
                print(f"  {k}: median {r['median'] * 1e3:.1f} ms, mean {r['mean'] * 1e3:.1f} ms | {st}")
            q = res["int8 mapper"]
            print(
                f"  int8 vs float mapper (random weights): IoU occupied {q['int8_iou_occupied']:.3f}, explored "
                f"{q['int8_iou_explored']:.3f}"
            )
        print(f"load average {load_before:.1f} -> {os.getloadavg()[0]:.1f}")
        if args.json:
            Path(args.json).write_text(json.dumps(out, indent=2))
        return 0
    rows, stages = {}, {}
    for size in args.sizes.split(","):
        for engine in args.engines.split(","):
            med = bench(size, engine, args.steps, args.threads)
            name = f"{size} ({engine}, {args.threads} threads)"
            rows[name], stages[name] = med, {k: med[f"stage.{k}"] for k in STAGES}
            print(f"{name}: done, inference median {med['inference'] * 1e3:.1f} ms", flush=True)
    wait = os.environ.get("OMP_WAIT_POLICY", "default (spinning)")
    print(
        f"\nCPU: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"torch {torch.__version__}, OMP_WAIT_POLICY={wait}, load average {load_before:.1f} -> "
        f"{os.getloadavg()[0]:.1f}; {args.steps} steps (median; the global goal every local_steps steps is "
        "included in the mean)\n"
    )
    print(format_table({**rows, **PAPER_RESULTS}))
    print("\nInference stages (ms, median):\n")
    print("| setup | " + " | ".join(STAGES) + " |")
    print("|---" * (len(STAGES) + 1) + "|")
    for name, st in stages.items():
        print(f"| {name} | " + " | ".join(f"{st[k] * 1e3:.1f}" for k in STAGES) + " |")
    print("\nPer step, mean inference (ms) and the global policy on goal steps (ms):\n")
    for name, med in rows.items():
        print(
            f"- {name}: mean {med['inference_mean'] * 1e3:.1f}, "
            f"global {med['global_on_goal_steps'] * 1e3:.1f}"
        )
        if "int8_iou_occupied" in med:
            print(
                f"  int8 mapper vs float on 16 other frames: IoU occupied {med['int8_iou_occupied']:.3f}, "
                f"explored {med['int8_iou_explored']:.3f}, max |p diff| {med['int8_max_abs_diff']:.3f} "
                "(random weights)"
            )
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "columns": COLUMNS}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
