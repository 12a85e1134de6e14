"""Procedural, seamlessly tiling texture images (wood planks, tiles, carpet, striped wallpaper).

Images are a deterministic function of the `Texture` record (colours, size, count, seed), so a spec fully
describes its PNG files.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from scenes.spec import Texture


def _periodic_noise(
    rng: np.random.Generator, h: int, w: int, terms: int = 6, max_freq: int = 4
) -> np.ndarray:
    """Smooth noise in [-1, 1] that tiles: a sum of sinusoids with integer frequencies."""
    yy, xx = np.meshgrid(np.arange(h) / h, np.arange(w) / w, indexing="ij")
    out = np.zeros((h, w))
    for _ in range(terms):
        fx, fy = rng.integers(0, max_freq + 1, size=2)
        if fx == 0 and fy == 0:
            fx = 1
        out += rng.uniform(0.5, 1.0) * np.sin(2 * np.pi * (fx * xx + fy * yy) + rng.uniform(0, 2 * np.pi))
    return out / (np.abs(out).max() + 1e-9)


def _mix(c1, c2, t: np.ndarray) -> np.ndarray:
    c1, c2 = np.asarray(c1, float), np.asarray(c2, float)
    return c1 * (1.0 - t[..., None]) + c2 * t[..., None]


def _wood(tex: Texture, rng) -> np.ndarray:
    h, w, n = tex.height, tex.width, max(1, tex.count)
    rows = np.arange(h)
    plank = (rows * n) // h
    tone = rng.uniform(0.0, 1.0, n)[plank]
    phase = rng.uniform(0.0, 1.0, n)[plank]
    xx = np.arange(w)[None, :] / w
    wobble = 0.08 * _periodic_noise(rng, h, w, terms=3, max_freq=2)
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (int(rng.integers(3, 7)) * (xx + phase[:, None]) + wobble) * 3)
    t = np.clip(0.6 * tone[:, None] + 0.25 * grain + 0.05 * rng.standard_normal((h, w)), 0, 1)
    img = _mix(tex.rgb1, tex.rgb2, t)
    first_row = np.r_[True, plank[1:] != plank[:-1]]
    img[first_row] *= 0.55  # seams between planks
    joints = rng.integers(0, w, n)
    img[rows, joints[plank]] *= 0.6  # one end joint per plank
    return img


def _tiles(tex: Texture, rng) -> np.ndarray:
    h, w, n = tex.height, tex.width, max(1, tex.count)
    ty, tx = (np.arange(h) * n) // h, (np.arange(w) * n) // w
    shade = rng.uniform(0.92, 1.08, (n, n))[ty[:, None], tx[None, :]]
    img = np.asarray(tex.rgb1, float)[None, None, :] * shade[..., None]
    img = img * (1.0 + 0.03 * rng.standard_normal((h, w, 1)))
    grout_y = np.r_[True, ty[1:] != ty[:-1]]
    grout_x = np.r_[True, tx[1:] != tx[:-1]]
    g = max(1, h // (16 * n))
    gy = np.zeros(h, bool)
    gx = np.zeros(w, bool)
    for k in range(g):
        gy |= np.roll(grout_y, k)
        gx |= np.roll(grout_x, k)
    img[gy[:, None] | gx[None, :]] = tex.rgb2
    return img


def _carpet(tex: Texture, rng) -> np.ndarray:
    h, w = tex.height, tex.width
    t = 0.5 + 0.3 * _periodic_noise(rng, h, w) + 0.2 * rng.uniform(-1, 1, (h, w))
    return _mix(tex.rgb1, tex.rgb2, np.clip(t, 0, 1))


def _stripes(tex: Texture, rng) -> np.ndarray:
    h, w, n = tex.height, tex.width, 2 * max(1, tex.count // 2)
    idx = (np.arange(w) * n) // w
    img = np.where((idx % 2 == 0)[None, :, None], np.asarray(tex.rgb1), np.asarray(tex.rgb2)).repeat(h, 0)
    edge = np.r_[True, idx[1:] != idx[:-1]]
    img[:, edge] = 0.5 * (np.asarray(tex.rgb1) + np.asarray(tex.rgb2))
    return img * (1.0 + 0.02 * rng.standard_normal((h, 1, 1)))


_DRAW = {"wood": _wood, "tiles": _tiles, "carpet": _carpet, "stripes": _stripes}


def render_texture(tex: Texture) -> np.ndarray:
    """RGB image uint8[height, width, 3] of an image texture (wood, tiles, carpet, stripes)."""
    if not tex.is_image:
        raise ValueError(
            f"Texture {tex.name!r} is the builtin {tex.kind!r}; only image kinds are rendered to PNG"
        )
    img = _DRAW[tex.kind](tex, np.random.default_rng(tex.seed))
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)


def write_texture(tex: Texture, directory: Path) -> Path:
    """Write `<directory>/<tex.file>` (PNG) and return its path."""
    path = Path(directory) / tex.file
    if not cv2.imwrite(str(path), cv2.cvtColor(render_texture(tex), cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write texture {path}; check that {directory} exists and is writable")
    return path
