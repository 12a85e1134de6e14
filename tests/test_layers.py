"""The layer order of docs/CONVENTIONS.md ("Layers"), enforced: an import graph of the project parsed with `ast`
(every import, function-level ones included) has no cycle and no upward import; the jax-free layers import no jax,
flax or mujoco; and `tvenet_jax.core` and `tvenet_jax.deploy` import in a fresh interpreter where those packages
cannot be imported at all."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tvenet_jax", "scenes", "train")

# Bottom to top; a module may import modules of its own layer or of layers below. A module belongs to the layer of
# its longest matching name (so `tvenet_jax.deploy.virtual` sits in "apps" while the rest of `tvenet_jax.deploy`
# sits in "deploy"). Keep in step with the diagram in docs/CONVENTIONS.md.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("core", ("tvenet_jax", "tvenet_jax.constants", "tvenet_jax.core")),
    ("scenes", ("scenes",)),
    ("deploy", ("tvenet_jax.deploy",)),
    ("networks", ("tvenet_jax.networks",)),
    ("scene model", ("tvenet_jax.sim.geoms", "tvenet_jax.sim.jetbot")),
    ("maps", ("tvenet_jax.maps",)),
    ("planning", ("tvenet_jax.planning",)),
    ("render", ("tvenet_jax.render",)),
    ("sim", ("tvenet_jax.sim",)),
    ("agents", ("tvenet_jax.agents",)),
    ("training", ("tvenet_jax.training", "tvenet_jax.agents.registry")),
    ("export", ("tvenet_jax.export",)),
    (
        "apps",
        ("train", "tvenet_jax.bench", "tvenet_jax.deploy.__main__", "tvenet_jax.deploy.virtual", "scenes.validate"),
    ),
)
RANK = {name: i for i, (name, _) in enumerate(LAYERS)}
# Third-party packages a layer must never import (anywhere in its modules, lazily or not).
HEAVY = ("jax", "jaxlib", "flax", "optax", "orbax", "mujoco", "chex")
FORBIDDEN = {"core": HEAVY + ("torch", "cv2", "scipy"), "deploy": HEAVY}
CORE_THIRD_PARTY = {"numpy"}  # besides the standard library
CORE_OPTIONAL = {"yaml"}  # optional readers, imported inside the function that needs them (core.camera)

BLOCKER = f"""
import importlib.abc, sys

class _Blocked(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {set(HEAVY)!r}:
            raise ImportError(f"{{name}}: blocked (this process must run without jax, flax and mujoco)")
        return None

sys.meta_path.insert(0, _Blocked())
"""


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def layer_of(module: str) -> str:
    best, best_len = None, -1
    for layer, prefixes in LAYERS:
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best_len:
                best, best_len = layer, len(p)
    if best is None:
        raise AssertionError(
            f"{module}: in no layer of LAYERS; add its package to tests/test_layers.py and the "
            "diagram in docs/CONVENTIONS.md"
        )
    return best


def _imports(name: str, path: Path) -> list[tuple[str, int, bool]]:
    """(imported name, line, lazy) of every import statement of a module, relative imports resolved; lazy: inside a
    function."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    lazy_nodes = {
        id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)) for n in ast.walk(f)
    }
    out = []
    for node in ast.walk(tree):
        lazy = id(node) in lazy_nodes
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno, lazy) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            out.append((base, node.lineno, lazy))
            out += [(f"{base}.{a.name}", node.lineno, lazy) for a in node.names]
    return out


def _graph() -> tuple[dict[str, set[str]], dict[tuple[str, str], int], dict[str, set[tuple[str, bool]]]]:
    """Project edges (module -> modules it imports), the line of each edge, and third-party top-level packages
    (name, lazy)."""
    edges, lines, external = {}, {}, {}
    for name, path in MODULES.items():
        edges[name], external[name] = set(), set()
        for target, line, lazy in _imports(name, path):
            top = target.split(".")[0]
            if top in PACKAGES:
                # `from a.b import c`: the module a.b.c if it is one, else a.b; `import a.b.c`: a.b.c
                while target and target not in MODULES:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    edges[name].add(target)
                    lines.setdefault((name, target), line)
            elif top and top not in sys.stdlib_module_names and top != "__future__":
                external[name].add((top, lazy))
    return edges, lines, external


def _parents() -> dict[str, set[str]]:
    """Importing a module runs its parent packages' `__init__` first: module -> the parents whose `__init__` imports
    something (the others cost nothing). Checked against the layers, not for cycles (Python resolves those)."""
    out = {}
    for name in MODULES:
        parts = name.split(".")
        out[name] = {".".join(parts[:i]) for i in range(1, len(parts)) if EDGES.get(".".join(parts[:i]))}
    return out


EDGES, LINES, EXTERNAL = _graph()
PARENTS = _parents()


def test_every_module_has_a_layer():
    for name in MODULES:
        layer_of(name)


def test_no_upward_imports():
    bad = []
    for a in MODULES:
        for b in sorted(EDGES[a] | PARENTS[a]):
            la, lb = layer_of(a), layer_of(b)
            if RANK[lb] > RANK[la]:
                where = f"line {LINES[(a, b)]}" if (a, b) in LINES else f"its package {b}/__init__.py"
                bad.append(f"{MODULES[a].relative_to(ROOT)} ({where}): {a} ({la}) imports {b} ({lb})")
    assert not bad, "upward imports (see the layer diagram in docs/CONVENTIONS.md):\n" + "\n".join(sorted(bad))


def test_no_import_cycles():
    """Module-level cycles, lazy (function-level) imports included: a lazy import only hides a cycle."""
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(EDGES.get(m, ())):
            if state.get(n, 0) == 0:
                visit(n)
            elif state[n] == 1:
                cycles.append(stack[stack.index(n) :] + [n])
        stack.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if state.get(m, 0) == 0:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_jax_free_layers_import_no_jax():
    bad = []
    for name, tops in EXTERNAL.items():
        forbidden = FORBIDDEN.get(layer_of(name), ())
        hits = sorted({t for t, _ in tops if t in forbidden})
        if layer_of(name) == "core":  # the standard library and numpy; optional readers only lazily
            hits += sorted(
                {t for t, lazy in tops if t not in CORE_THIRD_PARTY | set(hits) and not (lazy and t in CORE_OPTIONAL)}
            )
        if hits:
            bad.append(f"{name} ({layer_of(name)}) imports {', '.join(hits)}")
    assert not bad, "\n".join(bad)


def test_the_graph_sees_lazy_imports():
    """The parser must count function-level imports: the runtime's virtual Jetbot builds the simulator lazily."""
    assert "tvenet_jax.sim.env" in EDGES["tvenet_jax.deploy.virtual"]
    assert layer_of("tvenet_jax.deploy.virtual") == "apps" and layer_of("tvenet_jax.deploy.runtime") == "deploy"


def _run_blocked(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCKER + code], capture_output=True, text=True, timeout=300, cwd=ROOT)


def test_blocker_blocks():
    res = _run_blocked("import jax\n")
    assert res.returncode != 0 and "blocked" in res.stderr


def test_core_and_deploy_import_without_jax_flax_mujoco():
    pytest.importorskip("torch")
    core = sorted(m for m in MODULES if layer_of(m) == "core")
    deploy = sorted(m for m in MODULES if m.startswith("tvenet_jax.deploy"))
    code = "import importlib\n" + "".join(f"importlib.import_module({m!r})\n" for m in core + deploy)
    code += (
        "from tvenet_jax.core import frames\n"
        "import numpy as np\n"
        "p = frames.compose(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.5]))\n"
        "assert isinstance(p, np.ndarray) and frames.array_namespace(p) is np\n"
        "print('ok')\n"
    )
    res = _run_blocked(code)
    assert res.returncode == 0 and res.stdout.strip().endswith("ok"), res.stderr


def test_start_up_prints_no_warp_probe_notes():
    """`mujoco.mjx` prints two "Failed to import ..." lines when NVIDIA Warp is absent; the package imports it through
    `tvenet_jax.sim.mjx_import`, which keeps them (and only them) out of every command's output."""
    pytest.importorskip("mujoco")
    res = subprocess.run(
        [sys.executable, "-m", "train.evaluate", "--help"], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert res.returncode == 0, res.stderr
    assert "usage:" in res.stdout and "Failed to import" not in res.stdout + res.stderr
    importers = sorted(m for m, path in MODULES.items() if any(t == "mujoco.mjx" for t, _, _ in _imports(m, path)))
    assert importers == ["tvenet_jax.sim.mjx_import"], importers
