"""Bilinear sampling of a cell grid, shared by registration (jax), map matching and the robot runtime (numpy)."""

from __future__ import annotations

from tvenet_jax.core.frames import array_namespace


def sample_bilinear(img, ij):
    """Samples [..., C] of img[H, W, C] at continuous cells ij[..., 2] (cell centres at integers), in img's dtype;
    taps outside the image count as 0. Works on numpy and jax arrays alike.

    The image gets one ring of zero cells, so a tap outside it is clipped onto the ring and reads 0: no masks, and
    each tap is one gather from the flat image (the robot runtime's hot path). The bilinear weights are float32
    and each tap's product is cast to img's dtype before it is summed (bf16 maps stay bf16)."""
    xp = array_namespace(img, ij)
    h, w = img.shape[:2]
    i0, j0 = xp.floor(ij[..., 0]), xp.floor(ij[..., 1])
    fi, fj = (ij[..., 0] - i0).astype(xp.float32), (ij[..., 1] - j0).astype(xp.float32)
    i0, j0 = i0.astype(xp.int32), j0.astype(xp.int32)
    flat = xp.pad(img, ((1, 1), (1, 1)) + ((0, 0),) * (img.ndim - 2)).reshape((h + 2) * (w + 2), -1)
    rows = [xp.clip(i0 + 1 + di, 0, h + 1) * (w + 2) for di in (0, 1)]
    cols = [xp.clip(j0 + 1 + dj, 0, w + 1) for dj in (0, 1)]
    out = None
    for r, wi in zip(rows, (1.0 - fi, fi), strict=True):
        for c, wj in zip(cols, (1.0 - fj, fj), strict=True):
            tap = (wi * wj)[..., None] * xp.take(flat, r + c, axis=0)
            tap = tap if tap.dtype == img.dtype else tap.astype(img.dtype)
            out = tap if out is None else out + tap
    return out.reshape(ij.shape[:-1] + img.shape[2:])
