"""Pictures and videos for training logs, evaluation and deployment: map colouring, tiling, mp4 writing.

Host-side numpy helpers (not jitted). Maps follow docs/CONVENTIONS.md: allocentric row index grows with y, so
`map_to_rgb` flips rows to show north (+y) up; the egocentric map already has "ahead" at row 0.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tvenet_jax.maps.frames import MapGeometry, world_to_cell
from tvenet_jax.maps.ground_truth import FREE, OCCUPIED, UNKNOWN

UNKNOWN_RGB = (255, 255, 255)
FREE_RGB = (170, 210, 245)
OCCUPIED_RGB = (60, 60, 60)
TRAJECTORY_RGB = (220, 40, 40)
GOAL_RGB = (30, 160, 30)
ROBOT_RGB = (220, 40, 40)


def _check_frames(frames) -> np.ndarray:
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.shape[0] < 1:
        raise ValueError(f"frames must be uint8[T, H, W, 3] with T >= 1, got shape {frames.shape}")
    if frames.dtype != np.uint8:
        raise ValueError(
            f"frames must be uint8 RGB, got dtype {frames.dtype} (convert with np.uint8 / clip first)"
        )
    return frames


def write_png_frames(frames, folder: str | Path) -> Path:
    """Write frames uint8[T, H, W, 3] as `<folder>/frame_00000.png`, ...; returns the folder."""
    frames = _check_frames(frames)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for t, f in enumerate(frames):
        if not cv2.imwrite(str(folder / f"frame_{t:05d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {folder / f'frame_{t:05d}.png'} (is the folder writable?)")
    return folder


def write_video(frames, path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB frames uint8[T, H, W, 3] to an mp4 (OpenCV, mp4v) and return its path. Where OpenCV has no
    mp4v encoder, write PNG frames into `<path without suffix>_frames/` instead and return that folder."""
    frames = _check_frames(frames)
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
    if writer.isOpened():
        for f in frames:
            writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
        writer.release()
        if path.is_file() and path.stat().st_size > 0:
            return path
    else:
        writer.release()
    return write_png_frames(frames, path.with_name(path.stem + "_frames"))


def tile(images, cols: int) -> np.ndarray:
    """Grid uint8[rows*H, cols*W, 3] of N same-sized images uint8[H, W, 3] (or [H, W], shown grey), row-major,
    missing cells black."""
    imgs = [np.asarray(i) for i in images]
    if not imgs:
        raise ValueError("tile needs at least one image")
    if int(cols) != cols or cols < 1:
        raise ValueError(f"cols must be a positive int, got {cols!r}")
    imgs = [np.repeat(i[..., None], 3, axis=-1) if i.ndim == 2 else i for i in imgs]
    shape = imgs[0].shape
    for k, i in enumerate(imgs):
        if i.shape != shape or i.ndim != 3 or i.shape[-1] != 3:
            raise ValueError(
                f"image {k} has shape {i.shape}; all images must be [H, W, 3] like image 0 {shape}"
            )
    rows = -(-len(imgs) // cols)
    h, w = shape[:2]
    out = np.zeros((rows * h, cols * w, 3), np.uint8)
    for k, i in enumerate(imgs):
        r, c = divmod(k, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = i
    return out


def _labels(m) -> np.ndarray:
    """UNKNOWN / FREE / OCCUPIED labels uint8[H, W] of a label map or a float[H, W, 2] (occupied, explored)
    probability map, thresholded at 0.5 like the metrics."""
    m = np.asarray(m)
    if m.ndim == 2:
        if not np.issubdtype(m.dtype, np.integer) and m.dtype != bool:
            raise ValueError(
                f"a 2-D map must hold integer labels (0 unknown, 1 free, 2 occupied), got {m.dtype}"
            )
        if m.size and (m.min() < 0 or m.max() > OCCUPIED):
            raise ValueError(
                f"labels must be 0 unknown, 1 free, 2 occupied; got values in [{m.min()}, {m.max()}]"
            )
        return m.astype(np.uint8)
    if m.ndim == 3 and m.shape[-1] == 2:
        explored = m[..., 1] > 0.5
        occ = m[..., 0] > 0.5
        return np.where(explored, np.where(occ, OCCUPIED, FREE), UNKNOWN).astype(np.uint8)
    raise ValueError(f"map must be labels uint8[M, M] or probabilities float[M, M, 2], got shape {m.shape}")


def _colour(labels: np.ndarray, scale: int) -> np.ndarray:
    lut = np.zeros((OCCUPIED + 1, 3), np.uint8)
    lut[UNKNOWN], lut[FREE], lut[OCCUPIED] = UNKNOWN_RGB, FREE_RGB, OCCUPIED_RGB
    rgb = lut[labels]
    if scale != 1:
        rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    return np.ascontiguousarray(rgb)


def _to_cells(points, mapg: MapGeometry | None, what: str) -> np.ndarray:
    p = np.asarray(points, np.float64)
    if p.ndim == 1:
        p = p[None]
    if p.ndim != 2 or p.shape[1] not in (2, 3) or not np.all(np.isfinite(p)):
        raise ValueError(f"{what} must be finite float[T, 2] (or poses [T, 3]), got shape {np.shape(points)}")
    return world_to_cell(p[:, :2], mapg) if mapg is not None else p[:, :2]


def _pixel(ij: np.ndarray, scale: int) -> np.ndarray:
    """cv2 (x, y) pixel points int32[T, 2] of continuous cell coordinates (i, j) (centres at integers)."""
    return np.round(np.stack([(ij[:, 1] + 0.5) * scale - 0.5, (ij[:, 0] + 0.5) * scale - 0.5], -1)).astype(
        np.int32
    )


def map_to_rgb(m, trajectory=None, goal=None, mapg: MapGeometry | None = None, scale: int = 1) -> np.ndarray:
    """North-up picture uint8[M*scale, M*scale, 3] of an allocentric map.

    m: probabilities float[M, M, 2] (occupied, explored; thresholded at 0.5) or labels uint8[M, M]
       (`ground_truth.UNKNOWN / FREE / OCCUPIED`). Unknown is white, free light blue, occupied dark grey.
    trajectory: float[T, 2] (or poses [T, 3]) drawn as a red line ending in a dot; goal: float[2] drawn as a
       green disc. Both are map cells (i, j) (centres at integers), or world (x, y) when `mapg` is given.
    Rows are flipped so that +y is up (row 0 of the picture is the map's last row).
    """
    if int(scale) != scale or scale < 1:
        raise ValueError(f"scale must be a positive int, got {scale!r}")
    scale = int(scale)
    img = _colour(_labels(m), scale)
    r = max(1, scale)
    if trajectory is not None:
        pts = _pixel(_to_cells(trajectory, mapg, "trajectory"), scale)
        if len(pts) > 1:
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, TRAJECTORY_RGB, thickness=max(1, scale // 2))
        cv2.circle(img, tuple(int(v) for v in pts[-1]), r, TRAJECTORY_RGB, thickness=-1)
    if goal is not None:
        g = _pixel(_to_cells(goal, mapg, "goal"), scale)[0]
        cv2.circle(img, (int(g[0]), int(g[1])), r, GOAL_RGB, thickness=-1)
    return np.ascontiguousarray(img[::-1])


def ego_to_rgb(ego, scale: int = 1) -> np.ndarray:
    """Picture uint8[V*scale, V*scale, 3] of an egocentric map float[V, V, 2] (or labels [V, V]) as stored:
    ahead is up, the robot's left is left; a red triangle at the bottom centre marks the robot."""
    if int(scale) != scale or scale < 1:
        raise ValueError(f"scale must be a positive int, got {scale!r}")
    scale = int(scale)
    img = _colour(_labels(ego), scale)
    v, cx = img.shape[0], img.shape[1] // 2
    h = max(1, round(1.5 * scale))
    tri = np.array([[cx, v - 1 - h], [cx - h, v - 1], [cx + h, v - 1]], np.int32)
    cv2.fillPoly(img, [tri.reshape(-1, 1, 2)], ROBOT_RGB)
    return img
