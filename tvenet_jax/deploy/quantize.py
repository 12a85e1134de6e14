"""int8 ONNX networks for the robot runtime: static QDQ quantisation with calibration inputs (onnxruntime).

    from tvenet_jax.deploy.quantize import quantize_export
    quantize_export("runs/export", {"tfpm": frames, "local_policy": lp_inputs})

Weights are quantised per output channel (int8, symmetric), activations per tensor (uint8) from the ranges seen
on the calibration inputs; the QDQ graph runs in onnxruntime's int8 kernels on x86 (VNNI / AMX) and ARM and is
the form TensorRT takes for explicit int8. The float file stays beside the int8 one and the manifest keeps its
name (`files["onnx_float"]`), so `quantize_export` can be undone by editing the manifest. Measure what it costs
(`mask_iou` of the int8 mapper against the float one on the same frames) before trusting it on the robot.
Imports only numpy, onnx and onnxruntime (never jax or torch).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np


def quantize_onnx(src: str | Path, dst: str | Path, calibration: Sequence[dict[str, np.ndarray]]) -> Path:
    """Statically quantise the ONNX model `src` into `dst` (QDQ, int8 per-channel weights, uint8 activations)
    with activation ranges from `calibration`: a list of feeds {input name: array}."""
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if not calibration:
        raise ValueError("quantize_onnx needs at least one calibration feed")

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.it = iter(calibration)

        def get_next(self):
            return next(self.it, None)

    src, dst = Path(src), Path(dst)
    pre = dst.with_name(dst.stem + ".pre.onnx")
    try:
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        model_in = pre
    except Exception:  # shape inference of an exotic graph failed: quantise the model as exported
        model_in = src
    quantize_static(
        str(model_in),
        str(dst),
        Reader(),
        quant_format=QuantFormat.QDQ,
        per_channel=True,
        weight_type=QuantType.QInt8,
        activation_type=QuantType.QUInt8,
        extra_options={"ActivationSymmetric": False, "WeightSymmetric": True},
    )
    pre.unlink(missing_ok=True)
    return dst


def input_names(path: str | Path) -> list[str]:
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    inits = {i.name for i in model.graph.initializer}
    return [i.name for i in model.graph.input if i.name not in inits]


def quantize_export(
    export_dir: str | Path, calibration: dict[str, Iterable[Sequence[np.ndarray]]], suffix: str = ".int8.onnx"
) -> dict[str, str]:
    """Quantise networks of an export folder in place: for each name of `calibration` (a network of the manifest
    with an ONNX file), the inputs (positional arrays, as the runtime feeds them) calibrate it; the manifest's
    `files["onnx"]` then names the int8 file and `files["onnx_float"]` the float one. Returns {name: int8 file}."""
    export_dir = Path(export_dir)
    manifest_path = export_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    done = {}
    for name, feeds in calibration.items():
        files = manifest["networks"][name]["files"]
        src = export_dir / files.get("onnx_float", files["onnx"])
        names = input_names(src)
        cal = [dict(zip(names, (np.asarray(a) for a in feed), strict=True)) for feed in feeds]
        dst = quantize_onnx(src, export_dir / f"{name}{suffix}", cal)
        files["onnx_float"] = src.name
        files["onnx"] = dst.name
        done[name] = dst.name
    manifest_path.write_text(json.dumps(manifest, indent=2))
    return done


def mask_iou(a: np.ndarray, b: np.ndarray, threshold: float = 0.5) -> float:
    """IoU of the masks a > threshold and b > threshold (1.0 when both are empty)."""
    ma, mb = np.asarray(a) > threshold, np.asarray(b) > threshold
    union = np.logical_or(ma, mb).sum()
    return 1.0 if union == 0 else float(np.logical_and(ma, mb).sum() / union)
