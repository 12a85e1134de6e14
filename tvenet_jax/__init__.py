"""tvenet_jax: TVENet visual exploration on MuJoCo + JAX."""

__version__ = "0.1.0"
