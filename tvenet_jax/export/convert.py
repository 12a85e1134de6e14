"""Flax variables -> PyTorch state_dict for the torch mirrors (`tvenet_jax.deploy.torch_modules`).

Walks the torch module's leaf layers; each is named like its Flax counterpart, so the Flax path is the torch
path with '.' -> '/'. Per layer type:
- Conv2d: kernel HWIO [kh, kw, in/groups, out] -> weight OIHW (depth-wise convs included).
- Linear: kernel [in, out] -> weight [out, in].
- BatchNorm2d: scale/bias -> weight/bias; batch_stats mean/var -> running_mean/var (eps 1e-5 both sides).
- LayerNorm, GroupNorm: scale/bias -> weight/bias (eps 1e-5 both sides).
- Embedding: embedding [n, d] -> weight [n, d].
- GRU: Flax GRUCell dense layers ir, iz, in (with bias) and hr, hz (no bias), hn (bias) -> weight_ih_l0 =
  [W_ir; W_iz; W_in]^T, weight_hh_l0 = [W_hr; W_hz; W_hn]^T (PyTorch gate order r, z, n),
  bias_ih_l0 = [b_ir; b_iz; b_in], bias_hh_l0 = [0; 0; b_hn] (both compute n = tanh(W_in x + b_in +
  r * (W_hn h + b_hn))).
Missing, unexpected or wrongly shaped Flax leaves raise a ValueError naming the path and the shapes.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import nn

from tvenet_jax.deploy.torch_modules import build_torch  # noqa: F401  (re-exported)


class _Reader:
    """Looks up Flax leaves by path, checking shapes and recording what was used."""

    def __init__(self, name: str, variables: dict):
        if not isinstance(variables, Mapping) or "params" not in variables:
            raise ValueError(f"{name}: expected a Flax variables dict with a 'params' collection, got "
                             f"{type(variables).__name__} with keys {list(getattr(variables, 'keys', list)())}")
        self.name, self.variables, self.used = name, variables, set()

    def get(self, collection: str, path: list[str], leaf: str, expected: tuple[int, ...]) -> np.ndarray:
        full = "/".join([collection, *path, leaf])
        node = self.variables.get(collection, {})
        for key in [*path, leaf]:
            if not isinstance(node, Mapping) or key not in node:
                raise ValueError(f"{self.name}: missing parameter {full} (expected shape {expected}); the "
                                 f"variables do not match the architecture of this config")
            node = node[key]
        arr = np.asarray(node, dtype=np.float32)
        if tuple(arr.shape) != tuple(expected):
            raise ValueError(f"{self.name}: parameter {full} has shape {tuple(arr.shape)}, expected "
                             f"{tuple(expected)}; the variables come from a different config")
        self.used.add(full)
        return arr

    def check_all_used(self) -> None:
        leaves = []

        def walk(node, prefix):
            if isinstance(node, Mapping):
                for k, v in node.items():
                    walk(v, f"{prefix}/{k}" if prefix else k)
            else:
                leaves.append(prefix)

        walk({k: v for k, v in self.variables.items()}, "")
        extra = sorted(set(leaves) - self.used)
        if extra:
            shown = ", ".join(extra[:5]) + (" ..." if len(extra) > 5 else "")
            raise ValueError(f"{self.name}: unexpected parameters not in the architecture: {shown}")


def _t(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.array(a, dtype=np.float32, copy=True))


def _convert_layer(r: _Reader, path: list[str], m: nn.Module, prefix: str, sd: dict) -> None:
    if isinstance(m, nn.Conv2d):
        o, i, kh, kw = m.weight.shape
        sd[prefix + "weight"] = _t(r.get("params", path, "kernel", (kh, kw, i, o)).transpose(3, 2, 0, 1))
        if m.bias is not None:
            sd[prefix + "bias"] = _t(r.get("params", path, "bias", (o,)))
    elif isinstance(m, nn.Linear):
        o, i = m.weight.shape
        sd[prefix + "weight"] = _t(r.get("params", path, "kernel", (i, o)).T)
        if m.bias is not None:
            sd[prefix + "bias"] = _t(r.get("params", path, "bias", (o,)))
    elif isinstance(m, nn.BatchNorm2d):
        c = m.num_features
        sd[prefix + "weight"] = _t(r.get("params", path, "scale", (c,)))
        sd[prefix + "bias"] = _t(r.get("params", path, "bias", (c,)))
        sd[prefix + "running_mean"] = _t(r.get("batch_stats", path, "mean", (c,)))
        sd[prefix + "running_var"] = _t(r.get("batch_stats", path, "var", (c,)))
        sd[prefix + "num_batches_tracked"] = torch.tensor(0, dtype=torch.long)
    elif isinstance(m, (nn.LayerNorm, nn.GroupNorm)):
        c = m.weight.shape[0]
        sd[prefix + "weight"] = _t(r.get("params", path, "scale", (c,)))
        sd[prefix + "bias"] = _t(r.get("params", path, "bias", (c,)))
    elif isinstance(m, nn.Embedding):
        sd[prefix + "weight"] = _t(r.get("params", path, "embedding", tuple(m.weight.shape)))
    elif isinstance(m, nn.GRU):
        hsz, isz = m.hidden_size, m.input_size
        w_i = [r.get("params", [*path, g], "kernel", (isz, hsz)).T for g in ("ir", "iz", "in")]
        b_i = [r.get("params", [*path, g], "bias", (hsz,)) for g in ("ir", "iz", "in")]
        w_h = [r.get("params", [*path, g], "kernel", (hsz, hsz)).T for g in ("hr", "hz", "hn")]
        b_hn = r.get("params", [*path, "hn"], "bias", (hsz,))
        sd[prefix + "weight_ih_l0"] = _t(np.concatenate(w_i, 0))
        sd[prefix + "weight_hh_l0"] = _t(np.concatenate(w_h, 0))
        sd[prefix + "bias_ih_l0"] = _t(np.concatenate(b_i, 0))
        sd[prefix + "bias_hh_l0"] = _t(np.concatenate([np.zeros(2 * hsz, np.float32), b_hn], 0))


_LEAF_TYPES = (nn.Conv2d, nn.Linear, nn.BatchNorm2d, nn.LayerNorm, nn.GroupNorm, nn.Embedding, nn.GRU)


def state_dict_from_flax(module: nn.Module, variables: dict, name: str = "network") -> dict[str, torch.Tensor]:
    """State dict for `module` (a mirror from `deploy.torch_modules`) from Flax `variables`."""
    r = _Reader(name, variables)
    sd: dict[str, torch.Tensor] = {}
    for mname, m in module.named_modules():
        if isinstance(m, _LEAF_TYPES):
            _convert_layer(r, mname.split("."), m, mname + ".", sd)
    r.check_all_used()
    return sd


def flax_to_state_dict(name: str, variables: dict, cfg) -> dict[str, torch.Tensor]:
    """PyTorch state_dict for network `name` built from `cfg` (NetworksConfig or that network's config)."""
    return state_dict_from_flax(build_torch(name, cfg), variables, name)


def load_torch(name: str, variables: dict, cfg) -> nn.Module:
    """`build_torch` + load the converted Flax variables (strict) -> eval-mode module."""
    module = build_torch(name, cfg)
    module.load_state_dict(state_dict_from_flax(module, variables, name), strict=True)
    return module.eval()
