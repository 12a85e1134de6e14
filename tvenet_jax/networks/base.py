"""The `Network` wrapper every factory returns, tensor specs and shape checks.

A `Network` is a frozen pair `(init, apply)` over a linen module:

- `init(key, *example_inputs) -> variables` (`{'params': ..., 'batch_stats': ...}`),
- `apply(variables, *inputs, train=False, rngs=None)`: with `train=False` returns the outputs, using BatchNorm
  running averages and no dropout; with `train=True` returns `(outputs, updates)` where `updates` holds the new
  values of every mutable collection (`{'batch_stats': ...}`, or `{}` for a network without BatchNorm) and
  dropout draws from `rngs['dropout']` (required when the network has dropout).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.core.config import require  # noqa: F401  (re-exported)
from tvenet_jax.core.modes import PRECISIONS


@dataclasses.dataclass(frozen=True)
class TensorSpec:
    """One input or output of a network, without the leading batch axis.

    `kind` is `image` (channels-last in JAX, NCHW in the torch/ONNX export), `vector` (`[B, D]`), or `scalar`
    (`[B]`). `low`/`high` bound the values used for random example inputs.
    """

    name: str
    shape: tuple[int, ...]
    dtype: str = "float32"
    kind: str = "image"
    low: float = 0.0
    high: float = 1.0

    def torch_shape(self) -> tuple[int, ...]:
        """Shape in the export layout (NCHW for images), without the batch axis."""
        if self.kind == "image":
            h, w, c = self.shape
            return (c, h, w)
        return self.shape

    def random(self, key: jax.Array, batch: int) -> jax.Array:
        """A random batch `[batch, *shape]` in `[low, high)` of this spec's dtype.

        With a concrete key the numbers come from NumPy (no XLA compilation per shape, see `init_variables`).
        """
        shape = (batch, *self.shape)
        is_int = self.dtype.startswith("int")
        if isinstance(key, jax.core.Tracer):
            if is_int:
                return jax.random.randint(key, shape, int(self.low), int(self.high), dtype=jnp.dtype(self.dtype))
            return jax.random.uniform(key, shape, jnp.float32, self.low, self.high)
        gen = _numpy_rng(key)
        if is_int:
            return jnp.asarray(gen.integers(int(self.low), int(self.high), shape), jnp.dtype(self.dtype))
        return jnp.asarray(gen.uniform(self.low, self.high, shape), jnp.float32)


@dataclasses.dataclass(frozen=True)
class Network:
    """A linen module with explicit train/eval handling (see the module docstring)."""

    name: str
    module: nn.Module
    cfg: Any
    inputs: tuple[TensorSpec, ...]
    outputs: tuple[TensorSpec, ...]
    uses_dropout: bool = False
    # Mixed precision: "bfloat16" runs `apply` on bfloat16 copies of the float parameters and inputs (convolutions,
    # attention and matmuls in bf16) and returns float32 outputs and updates; the stored parameters, their
    # gradients (the casts' transposes) and the optimizer state stay float32. None: float32 throughout.
    compute_dtype: str | None = None

    def init(self, key: jax.Array, *example_inputs: Any) -> dict:
        """Initialise variables from example inputs (any batch size; default: `example_inputs(key, 1)`).

        See `init_variables` for the initialisation scheme.
        """
        if not example_inputs:
            example_inputs = self.example_inputs(jax.random.fold_in(key, 1), 1)
        return init_variables(self.module, key, *example_inputs)

    def apply(self, variables: dict, *inputs: Any, train: bool = False, rngs: dict | None = None,
              method: str | Callable | None = None) -> Any:
        """Run the network; `train=True` returns `(outputs, updates)` (see the module docstring)."""
        kwargs = {} if method is None else {"method": method}
        if self.compute_dtype is None:
            return self._apply(variables, inputs, train, rngs, kwargs)
        variables = {**variables, "params": cast_floats(variables["params"], self.compute_dtype)}
        # Images only: scalar inputs (distances, angles) pick embedding buckets and keep their float32 values.
        kinds = [spec.kind for spec in self.inputs] + ["vector"] * max(0, len(inputs) - len(self.inputs))
        inputs = tuple(cast_floats(x, self.compute_dtype) if k == "image" else x
                       for x, k in zip(inputs, kinds, strict=False))
        return cast_floats(self._apply(variables, inputs, train, rngs, kwargs), jnp.float32)

    def _apply(self, variables, inputs, train, rngs, kwargs):
        if not train:
            return self.module.apply(variables, *inputs, train=False, **kwargs)
        if self.uses_dropout and (rngs is None or "dropout" not in rngs):
            raise ValueError(f"{self.name}: apply(train=True) needs rngs={{'dropout': key}} (it has dropout)")
        mutable = [c for c in variables if c != "params"]
        out, updates = self.module.apply(variables, *inputs, train=True, rngs=rngs, mutable=mutable, **kwargs)
        return out, dict(updates)

    def example_inputs(self, key: jax.Array, batch: int = 1) -> tuple[jax.Array, ...]:
        """Random inputs matching `inputs` (images in [0, 1], maps in [0, 1], scalars in their ranges)."""
        keys = jax.random.split(key, len(self.inputs))
        return tuple(spec.random(k, batch) for spec, k in zip(self.inputs, keys, strict=True))


def cast_floats(tree, dtype):
    """`tree` with its floating-point leaves cast to `dtype` (a no-op for leaves already of that dtype)."""
    dtype = jnp.dtype(dtype)
    return jax.tree_util.tree_map(
        lambda x: x.astype(dtype) if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating) else x, tree)


def resolve_compute_dtype(precision: str, backend: str | None = None) -> str | None:
    """The `Network.compute_dtype` for a config's `precision`: "auto" is bfloat16 on GPU/TPU and float32 on the
    CPU (XLA:CPU runs bf16 convolutions slower than float32); None means float32."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision={precision!r}: expected one of {', '.join(PRECISIONS)}")
    if precision == "auto":
        precision = "float32" if (backend or jax.default_backend()) == "cpu" else "bfloat16"
    return None if precision == "float32" else precision


def _numpy_rng(key: jax.Array) -> np.random.Generator:
    """NumPy PCG64 generator seeded by the bits of a concrete JAX key (typed or raw uint32)."""
    data = jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key
    return np.random.default_rng(np.asarray(data).astype(np.uint64).ravel().tolist())


_ORTHOGONAL_PARENTS = ("hr", "hz", "hn")  # Flax GRUCell's recurrent kernels
# Output layers that start at zero (their modules say why): the pose estimator's correction heads.
_ZERO_PARENTS = ("head_x_fc2", "head_y_fc2", "head_theta_fc2")
_TRUNC_STD = 0.87962566103423978  # std of a standard normal truncated to [-2, 2] (Flax variance_scaling)


def _init_kinds(abstract: dict) -> tuple[list, Any, list[str]]:
    leaves, treedef = jax.tree_util.tree_flatten_with_path(abstract)
    kinds = []
    for path, leaf in leaves:
        names = [str(getattr(p, "key", p)) for p in path]
        col, name, parent = names[0], names[-1], names[-2] if len(names) > 1 else ""
        if col == "batch_stats":
            kinds.append("one" if name == "var" else "zero")
        elif name == "kernel" and parent in _ZERO_PARENTS:
            kinds.append("zero")
        elif name == "kernel":
            kinds.append("orthogonal" if parent in _ORTHOGONAL_PARENTS else "lecun")
        elif name == "embedding":
            kinds.append("embed")
        elif name in ("bias", "scale"):
            kinds.append("zero" if name == "bias" else "one")
        else:
            raise ValueError(f"init_variables: no initialiser rule for {'/'.join(names)} {leaf.shape}")
    return [leaf for _, leaf in leaves], treedef, kinds


def init_variables(module: nn.Module, key: jax.Array, *example_inputs: Any) -> dict:
    """Variables of `module` with Flax's default initialiser distributions, without per-leaf RNG calls.

    XLA:CPU compiles every random-number call (and every small op) separately, 0.05-0.6 s each on the 2-core
    dev machine, so `module.init` with ~200 parameters spent up to a minute compiling. Here the tree comes
    from `jax.eval_shape(module.init)` and the values follow Flax's defaults: kernels lecun-normal (normal
    truncated to +-2 std, variance 1 / fan_in); GRUCell recurrent kernels orthogonal; `nn.Embed` tables normal
    with variance 1 / features; biases and norm offsets 0, norm scales 1; BatchNorm running mean 0, var 1;
    the kernels of `_ZERO_PARENTS` 0.
    Any other leaf name raises, so a new layer type cannot silently get a wrong initialiser. With a concrete
    key the numbers come from NumPy (PCG64 seeded by the key's bits, no compilation); under jit/vmap the
    same rules run in JAX from two pooled draws.
    """
    rngs = {"params": jax.random.key(0), "dropout": jax.random.key(1)}
    abstract = jax.eval_shape(lambda: module.init(rngs, *example_inputs, train=False))
    leaves, treedef, kinds = _init_kinds(abstract)
    sizes = [int(np.prod(leaf.shape)) for leaf in leaves]
    n_trunc = sum(n for n, k in zip(sizes, kinds, strict=True) if k == "lecun")
    n_norm = sum(n for n, k in zip(sizes, kinds, strict=True) if k in ("embed", "orthogonal"))
    if isinstance(key, jax.core.Tracer):
        xp = jnp
        k_trunc, k_norm = jax.random.split(key)
        trunc = jax.random.truncated_normal(k_trunc, -2.0, 2.0, (max(n_trunc, 1),))
        norm = jax.random.normal(k_norm, (max(n_norm, 1),))
    else:
        xp = np
        gen = _numpy_rng(key)
        trunc = gen.standard_normal(max(n_trunc, 1), np.float32)
        bad = np.abs(trunc) > 2.0
        while bad.any():  # rejection sampling of the truncated normal
            trunc[bad] = gen.standard_normal(int(bad.sum()), np.float32)
            bad = np.abs(trunc) > 2.0
        norm = gen.standard_normal(max(n_norm, 1), np.float32)

    out, it, inn = [], 0, 0
    for leaf, n, kind in zip(leaves, sizes, kinds, strict=True):
        shape, dtype = leaf.shape, leaf.dtype
        if kind == "zero":
            v = xp.zeros(shape, dtype)
        elif kind == "one":
            v = xp.ones(shape, dtype)
        elif kind == "lecun":
            v = trunc[it:it + n].reshape(shape) / np.float32(_TRUNC_STD * np.sqrt(np.prod(shape[:-1])))
            it += n
        elif kind == "embed":
            v = norm[inn:inn + n].reshape(shape) / np.float32(np.sqrt(shape[-1]))
            inn += n
        else:
            q, r = xp.linalg.qr(norm[inn:inn + n].reshape(shape))
            v = q * xp.sign(xp.diagonal(r))[None, :]
            inn += n
        out.append(jnp.asarray(v, dtype))
    return dict(jax.tree_util.tree_unflatten(treedef, out))


def param_count(variables: dict) -> int:
    """Number of trainable scalars (`variables['params']`, or a bare params tree)."""
    tree = variables.get("params", variables) if isinstance(variables, Mapping) else variables
    return int(sum(np.prod(x.shape) for x in jax.tree_util.tree_leaves(tree)))


def check_input(net: str, field: str, x: jax.Array, expected: Sequence[int | None], what: str = "") -> None:
    """Raise a ValueError naming `field` unless `x.shape == (B, *expected)` (None matches any size)."""
    shape = tuple(x.shape)
    ok = len(shape) == len(expected) + 1 and all(
        e is None or e == s for e, s in zip(expected, shape[1:], strict=True))
    if not ok:
        want = "[B, " + ", ".join("*" if e is None else str(e) for e in expected) + "]"
        hint = f" ({what})" if what else ""
        raise ValueError(f"{net}: input '{field}' must have shape {want}{hint}, got {list(shape)}")
