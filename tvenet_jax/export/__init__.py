"""Export of the Flax networks to PyTorch state_dicts and ONNX, with parity checks (imports torch).

- `torch_modules`: NCHW PyTorch mirrors; `convert`: Flax variables -> state_dict (`flax_to_state_dict`,
  `build_torch`, `load_torch`); `onnx_export`: `export_onnx`, `check_parity`; `bundle`: `export_all`.
"""

from tvenet_jax.export.bundle import export_all
from tvenet_jax.export.convert import build_torch, flax_to_state_dict, load_torch, state_dict_from_flax
from tvenet_jax.export.onnx_export import check_parity, export_onnx

__all__ = ["build_torch", "check_parity", "export_all", "export_onnx", "flax_to_state_dict", "load_torch",
           "state_dict_from_flax"]
