"""Export of the Flax networks to PyTorch state_dicts and ONNX, with parity checks (imports torch).

- `convert`: Flax variables -> state_dict of the NCHW PyTorch mirrors of `tvenet_jax.deploy.torch_modules`
  (`flax_to_state_dict`, `build_torch`, `load_torch`); `onnx_export`: `export_onnx`, `check_parity`; `bundle`:
  `export_all`; `python -m tvenet_jax.export` (`__main__`): a checkpoint -> an export folder the robot runs.
"""

import importlib

_WHERE = {
    "export_all": "bundle",
    "build_torch": "convert",
    "flax_to_state_dict": "convert",
    "load_torch": "convert",
    "state_dict_from_flax": "convert",
    "check_parity": "onnx_export",
    "export_onnx": "onnx_export",
}
__all__ = sorted(_WHERE)


def __getattr__(name):  # lazy: `python -m tvenet_jax.export --help` works without torch installed
    if name in _WHERE:
        return getattr(importlib.import_module(f"tvenet_jax.export.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'tvenet_jax.export' has no attribute {name!r}")
