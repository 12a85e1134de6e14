import os
import shutil
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")
# The suite compiles hundreds of small programs and runs each a few times, so XLA:CPU's LLVM optimisation costs
# more than it saves (about a sixth of the suite's time on a 2-core CPU: 23.5 -> 20 min). Numerics stay within
# the tests' tolerances; the library and the entry points keep XLA's defaults. Inherited by the CLI tests'
# subprocesses. The price is run time: compute-heavy programs run 5-20x slower at this level (the frontier rollout
# of test_baselines 34 s instead of 2.4 s; level 1 fixes that but compiles slower: 18 instead of 16 min in all), so
# keep test rollouts short.
FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {FAST_COMPILE}".strip()
# Tests build many envs and sessions whose programs are the same HLO under new closures, in two xdist workers and
# in the CLI tests' subprocesses: one persistent compilation cache per test run lets each compile once (20 -> 16 min
# on a 2-core CPU).
# The controlling pytest process makes the folder (xdist workers inherit the variable) and removes it at the end.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="tvenet_jax-tests-xla-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1.0")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

DATA = Path(__file__).parent / "data"


def pytest_unconfigure(config):
    if _OWN_CACHE and not hasattr(config, "workerinput"):
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


@pytest.fixture(scope="session")
def parity_room() -> Path:
    return DATA / "parity_room.xml"


@pytest.fixture(scope="session")
def small_env():
    """A JetbotEnv with few physics slots and small images, shared so tests reuse its compiled functions."""
    from tvenet_jax.sim.env import EnvConfig, JetbotEnv
    from tvenet_jax.sim.physics import PhysicsConfig

    cfg = EnvConfig(
        image_size=32,
        max_geoms=64,
        spawn_points=64,
        physics=PhysicsConfig(box_slots=24, cylinder_slots=8, sphere_slots=4),
    )
    return JetbotEnv(cfg)


@pytest.fixture(scope="session")
def generated_apartments(tmp_path_factory):
    """`get(count, capacity)`: the first `count` generated train apartments that load into `capacity` geom slots
    (LoadedScene list), written once per session."""
    cache = {}

    def get(count: int, capacity: int):
        if (count, capacity) not in cache:
            gen = pytest.importorskip("scenes.generate")
            from scenes.config import GenConfig
            from scenes.mjcf import write_scene
            from tvenet_jax.sim.scene_loader import SceneError, load_scene

            tmp = tmp_path_factory.mktemp(f"apartments_{count}_{capacity}")
            out, index = [], 0
            while len(out) < count and index < 12:
                spec = gen.sample_spec(gen.scene_seed("train", index), "train", GenConfig(max_geoms=capacity))
                index += 1
                try:
                    out.append(load_scene(write_scene(spec, tmp), capacity=capacity))
                except SceneError:
                    continue
            assert len(out) == count
            cache[(count, capacity)] = out
        return cache[(count, capacity)]

    return get
