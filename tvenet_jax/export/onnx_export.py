"""ONNX export of the torch mirrors and Flax / torch / onnxruntime parity checks.

Layout conversion: `image`-kind tensors are NHWC in Flax and NCHW in torch/ONNX; everything else is the same.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np
import torch

from tvenet_jax.networks.base import Network

OPSET = 17
MIN_OPSET = 13  # the oldest opset export_all writes (Resize, GRU and the rest exist there)
PARITY_TOL = 1e-4


def export_onnx(module: torch.nn.Module, example_inputs: Sequence[torch.Tensor], path: str | os.PathLike,
                input_names: Sequence[str], output_names: Sequence[str], opset: int = OPSET,
                dynamic_batch: bool = True) -> Path:
    """Export `module` (eval mode) with the TorchScript exporter (`dynamo=False`). Axis 0 is a dynamic batch, or
    with `dynamic_batch=False` fixed to the example inputs' batch (every shape static, as TensorRT engines built
    without optimisation profiles want)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    axes = {n: {0: "batch"} for n in [*input_names, *output_names]} if dynamic_batch else None
    module.eval()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings about shape-dependent Python ints, deprecation notes
        torch.onnx.export(module, tuple(example_inputs), str(path), input_names=list(input_names),
                          output_names=list(output_names), opset_version=opset, dynamic_axes=axes,
                          dynamo=False, do_constant_folding=True)
    return path


def to_export_layout(specs, arrays) -> list[np.ndarray]:
    """Flax-layout arrays -> export layout (NHWC -> NCHW for image specs) as NumPy."""
    out = []
    for spec, a in zip(specs, arrays, strict=True):
        a = np.asarray(a)
        out.append(np.array(a.transpose(0, 3, 1, 2) if spec.kind == "image" else a, copy=True, order="C"))
    return out


def flax_outputs(net: Network, variables: dict, inputs: Sequence[jax.Array], apply_fn=None) -> list[np.ndarray]:
    """Eval-mode Flax outputs in the export layout and `net.outputs` order.

    `apply_fn(variables, *inputs)` defaults to a fresh `jax.jit(net.apply)`; pass one to reuse its compilation.
    """
    apply_fn = apply_fn or jax.jit(net.apply)
    out = apply_fn(variables, *inputs)
    return to_export_layout(net.outputs, jax.tree_util.tree_leaves(out))


def run_torch(module: torch.nn.Module, export_inputs: Sequence[np.ndarray]) -> list[np.ndarray]:
    with torch.no_grad():
        out = module.eval()(*[torch.from_numpy(np.array(a)) for a in export_inputs])
    out = out if isinstance(out, tuple) else (out,)
    return [o.numpy() for o in out]


def run_onnx(path: str | os.PathLike, input_names: Sequence[str], export_inputs: Sequence[np.ndarray]):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    arrays = [np.asarray(a) for a in export_inputs]
    fixed = sess.get_inputs()[0].shape[0]
    batch = arrays[0].shape[0]
    if not isinstance(fixed, int) or fixed == batch:
        return sess.run(None, dict(zip(input_names, arrays, strict=True)))
    # A static-batch model: run fixed-size chunks (the last one padded by repeating its final sample), then trim.
    chunks = []
    for start in range(0, batch, fixed):
        idx = np.minimum(np.arange(start, start + fixed), batch - 1)
        chunks.append(sess.run(None, {n: a[idx] for n, a in zip(input_names, arrays, strict=True)}))
    return [np.concatenate([c[i] for c in chunks])[:batch] for i in range(len(chunks[0]))]


def check_parity(net: Network, variables: dict, inputs: Sequence[jax.Array], torch_module=None,
                 onnx_path=None, tol: float = PARITY_TOL, apply_fn=None) -> dict:
    """Max abs error of torch and/or ONNX outputs vs Flax on `inputs` (Flax layout). Does not raise.

    Returns `{'torch': {output: err}, 'onnx': {output: err}, 'max_abs_err': float, 'tol': tol, 'ok': bool,
    'batch': B}` (only the back-ends given appear).
    """
    ref = flax_outputs(net, variables, inputs, apply_fn)
    ex = to_export_layout(net.inputs, inputs)
    names = [s.name for s in net.outputs]
    report: dict = {"batch": int(np.asarray(inputs[0]).shape[0]), "tol": tol}
    runs = {}
    if torch_module is not None:
        runs["torch"] = run_torch(torch_module, ex)
    if onnx_path is not None:
        runs["onnx"] = run_onnx(onnx_path, [s.name for s in net.inputs], ex)
    worst = 0.0
    for backend, outs in runs.items():
        if len(outs) != len(ref):
            raise ValueError(f"{net.name}: {backend} returned {len(outs)} outputs, Flax {len(ref)} ({names})")
        errs = {}
        for n, r, o in zip(names, ref, outs, strict=True):
            if tuple(r.shape) != tuple(o.shape):
                raise ValueError(f"{net.name}: {backend} output {n} has shape {o.shape}, Flax {r.shape}")
            errs[n] = float(np.max(np.abs(r.astype(np.float64) - o.astype(np.float64)))) if r.size else 0.0
        report[backend] = errs
        worst = max(worst, *errs.values())
    report["max_abs_err"] = worst
    report["ok"] = bool(worst <= tol)
    return report
