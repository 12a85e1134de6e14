"""Inference engines over the exported networks: TorchScript (`<name>.ts`, the default), the state dicts
(`<name>.pt` loaded into the torch mirrors of `deploy.torch_modules`, built from the agent's config in the
manifest) or ONNX (`<name>.onnx`, onnxruntime, e.g. with TensorRT on a Jetson). The first two need nothing but
torch; none needs jax or flax. Engines take and return NumPy arrays in the export layout (NCHW images, see
manifest.json).
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import torch

from tvenet_jax.deploy.torch_modules import load_state_dict_file

ENGINES = ("torchscript", "torch", "onnx")
TORCHSCRIPT_SUFFIX = ".ts"
_FILE_KEY = {"torchscript": "torchscript", "torch": "state_dict", "onnx": "onnx"}


class TorchScriptEngine:
    """A TorchScript module; `__call__(*arrays) -> list[np.ndarray]`.

    Runs without the profiling executor's optimisation passes: on the 2-core dev CPU they made no difference
    in steady state but re-optimised after a few calls, and at 2 threads under load some optimised graphs
    ran 30x slower; plain execution has the same latency from the first call.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # torch.jit deprecation notes
                self.module = torch.jit.load(str(self.path), map_location="cpu").eval()
        except Exception as e:  # a truncated / overwritten file: torch raises RuntimeError with a C++ trace
            raise ValueError(
                f"{self.path}: corrupted TorchScript file ({type(e).__name__}: {str(e).splitlines()[0][:120]}); "
                "re-export with `python -m tvenet_jax.export`, or use --engine onnx"
            ) from None

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        with torch.inference_mode(), torch.jit.optimized_execution(False):
            out = self.module(*[torch.from_numpy(np.ascontiguousarray(a)) for a in inputs])
        out = out if isinstance(out, (tuple, list)) else (out,)
        return [o.numpy() for o in out]


class TorchEngine:
    """A torch mirror (`deploy.torch_modules`) holding an exported state dict; `__call__(*arrays) -> arrays`."""

    def __init__(self, module: torch.nn.Module):
        self.module = module.eval()

    @classmethod
    def from_state_dict(cls, name: str, nets, path: str | Path) -> TorchEngine:
        """Network `name` of the networks config `nets` (`core.config.NetworksConfig`) with the state dict at `path`."""
        return cls(load_state_dict_file(name, nets, path))

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        with torch.inference_mode():
            out = self.module(*[torch.from_numpy(np.ascontiguousarray(a)) for a in inputs])
        out = out if isinstance(out, (tuple, list)) else (out,)
        return [o.numpy() for o in out]


class OnnxEngine:
    """An onnxruntime session (imported lazily: onnxruntime is optional on the robot)."""

    def __init__(
        self,
        path: str | Path,
        num_threads: int | None = None,
        providers: list[str] | None = None,
        spinning: bool | None = None,
    ):
        try:
            import onnxruntime as ort
        except ImportError as e:
            raise ImportError(
                "engine 'onnx' needs onnxruntime (pip install onnxruntime, or onnxruntime-gpu on a "
                "Jetson); or use --engine torchscript"
            ) from e
        self.path = Path(path)
        opts = ort.SessionOptions()
        opts.log_severity_level = 3
        if num_threads:
            opts.intra_op_num_threads = int(num_threads)
        if spinning is None:  # follow the OpenMP knob torch uses, so one setting governs both engines
            spinning = os.environ.get("OMP_WAIT_POLICY", "").upper() != "PASSIVE"
        opts.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
        try:
            self.session = ort.InferenceSession(str(self.path), opts, providers=providers or ["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime's InvalidProtobuf / Fail for a damaged file
            raise ValueError(
                f"{self.path}: corrupted ONNX file ({type(e).__name__}: {str(e).splitlines()[0][:120]}); "
                "re-export with `python -m tvenet_jax.export`, or use --engine torchscript"
            ) from None
        self.names = [i.name for i in self.session.get_inputs()]

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        return self.session.run(
            None, {n: np.ascontiguousarray(a) for n, a in zip(self.names, inputs, strict=True)}
        )


def read_manifest(export_dir: str | Path) -> dict:
    path = Path(export_dir) / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no manifest.json; export a checkpoint first with `python -m "
            f"tvenet_jax.export --checkpoint DIR --out {export_dir}`"
        )
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: corrupted manifest.json ({type(e).__name__}); re-export the checkpoint") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("networks", {}), dict):
        raise ValueError(f"{path}: not an export manifest (no 'networks' object); re-export the checkpoint")
    failed = [
        f"{name} {check}"
        for name, entry in manifest.get("networks", {}).items()
        for check, result in (entry.get("parity") or {}).items()
        if isinstance(result, dict) and result.get("ok") is False
    ]
    if manifest.get("ok") is False or failed:
        raise ValueError(
            f"{path}: the export failed its checks (ok: false{'; ' + ', '.join(failed[:4]) if failed else ''}); "
            "do not run it: re-export a good checkpoint with `python -m tvenet_jax.export`"
        )
    return manifest


def load_engine(
    export_dir: str | Path,
    manifest: dict,
    name: str,
    kind: str = "torchscript",
    num_threads: int | None = None,
    onnx_providers: list[str] | None = None,
    nets=None,
):
    """The engine of network `name` of an export folder; kind 'torch' needs `nets`, the agent's networks config."""
    if kind not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {kind!r}")
    entry = manifest.get("networks", {}).get(name)
    if entry is None:
        raise ValueError(
            f"{Path(export_dir) / 'manifest.json'}: no network {name!r} (has "
            f"{sorted(manifest.get('networks', {}))}); re-export the checkpoint"
        )
    files = entry.get("files", {})
    key = _FILE_KEY[kind]
    if key not in files:
        raise ValueError(
            f"{Path(export_dir) / 'manifest.json'}: network {name!r} has no {key} file; re-export "
            "with `python -m tvenet_jax.export`"
        )
    path = Path(export_dir) / files[key]
    if not path.is_file():
        raise FileNotFoundError(f"{path}: listed in manifest.json but missing; copy the whole export folder")
    if kind == "torchscript":
        return TorchScriptEngine(path)
    if kind == "torch":
        if nets is None:
            raise ValueError("engine 'torch' needs the agent's networks config (nets) to build the torch mirrors")
        return TorchEngine.from_state_dict(name, nets, path)
    return OnnxEngine(path, num_threads, onnx_providers)


def save_torchscript(module: torch.nn.Module, example_inputs, path: str | Path) -> Path:
    """Trace an eval-mode module on example tensors and save it (`torch.jit.load` reads it back)."""
    path = Path(path)
    module = module.eval()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter(
            "ignore"
        )  # deprecation notes and tracer warnings about shape-derived Python ints
        traced = torch.jit.trace(module, tuple(example_inputs), check_trace=False)
        torch.jit.save(traced, str(path))
    return path
