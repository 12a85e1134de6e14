"""Generated scene sets for training and evaluation, cached on disk by split and index."""

from __future__ import annotations

from pathlib import Path

from tvenet_jax.training.config import SceneSetConfig


def ensure_scenes(cfg: SceneSetConfig, split: str, count: int, cache_dir: str | Path, max_geoms: int) -> list[Path]:
    """Paths of scenes 0..count-1 of `split`, generating (deterministically) any that are missing."""
    from scenes.config import GenConfig
    from scenes.generate import sample_spec, scene_seed
    from scenes.mjcf import write_scene

    gen = GenConfig(
        min_rooms=cfg.min_rooms,
        max_rooms=cfg.max_rooms,
        min_area=cfg.min_area,
        max_area=cfg.max_area,
        max_geoms=max_geoms,
    )
    tag = f"r{cfg.min_rooms}-{cfg.max_rooms}_a{cfg.min_area:g}-{cfg.max_area:g}_g{max_geoms}"
    out = Path(cache_dir) / f"{split}_{tag}"
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        spec = sample_spec(scene_seed(split, i), split, gen)
        path = out / f"{spec.name}.xml"
        if not path.is_file():
            path = write_scene(spec, out)
        paths.append(path)
    return paths
