import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

DATA = Path(__file__).parent / "data"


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
