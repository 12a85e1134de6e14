"""What a real camera does to the picture: exposure, white balance, noise, JPEG-like quantisation, motion blur and
frame latency, randomised per episode (sim-to-real; `EnvConfig.sensor`, off by default).

Pure JAX functions of one frame (vmap them for a batch). Photometric effects work on linear intensity: the
rendered uint8 picture is taken as sRGB-like display values (gamma 2.2), linearised, and re-encoded at the end, so
gain and white balance scale light, shot noise grows with the signal, and clipping happens where a sensor clips.

Chain (`apply`, the order of a camera pipeline): motion blur (during the exposure) -> exposure gain -> white
balance -> read + shot noise -> clip -> gamma -> JPEG-like 8x8 DCT quantisation -> uint8. Latency is the env's
camera lag (`JetbotEnv._lagged`, a buffer of past frames and poses): the agent sees the frame of up to
`latency_frames` steps ago, as the robot does when the camera pipeline lags behind its loop.
"""

from __future__ import annotations

import dataclasses
import math

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

GAMMA = 2.2
MAX_LATENCY_FRAMES = 16

# The JPEG standard's (ITU-T T.81 Annex K) luminance and chrominance quantisation tables, at quality 50.
_JPEG_LUMA = np.array(
    [
        [16, 11, 10, 16, 24, 40, 51, 61],
        [12, 12, 14, 19, 26, 58, 60, 55],
        [14, 13, 16, 24, 40, 57, 69, 56],
        [14, 17, 22, 29, 51, 87, 80, 62],
        [18, 22, 37, 56, 68, 109, 103, 77],
        [24, 35, 55, 64, 81, 104, 113, 92],
        [49, 64, 78, 87, 103, 121, 120, 101],
        [72, 92, 95, 98, 112, 100, 103, 99],
    ],
    np.float32,
)
_JPEG_CHROMA = np.full((8, 8), 99.0, np.float32)
_JPEG_CHROMA[:4, :4] = [[17, 18, 24, 47], [18, 21, 26, 66], [24, 26, 56, 99], [47, 66, 99, 99]]


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """Per-episode ranges of the sensor effects (all 0 = off, the default; static, part of `EnvConfig`).

    exposure_stops: gain 2**U(-e, e) on linear intensity (exposure time x analogue gain);
    white_balance: red and blue gains U(1 - w, 1 + w) (green fixed);
    read_noise: Gaussian read noise, sigma U(0, r) of full scale (linear);
    shot_noise: photon noise, variance U(0, s) x signal (linear, full scale 1);
    jpeg_quality: 0 off, else JPEG quality drawn U(q, 95) per episode (8x8 DCT of Y, Cb, Cr quantised with the
      standard tables scaled as libjpeg does; no chroma subsampling);
    motion_blur: fraction of the step's commanded motion (0.25 m forward / 10 deg turn) during the exposure,
      U(0, m) per episode; 0 for STOP;
    latency_frames: the camera lags the loop by d steps, d drawn from {0, ..., L} per episode: the observation
      after an action is the picture (RGB, depth, segmentation) of d actions ago, while odometry is current (the
      env keeps the last L frames: `env.CameraLag`; `delay` is the same ring for one frame stream).
    """

    exposure_stops: float = 0.0
    white_balance: float = 0.0
    read_noise: float = 0.0
    shot_noise: float = 0.0
    jpeg_quality: float = 0.0
    motion_blur: float = 0.0
    latency_frames: int = 0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = float(getattr(self, f.name))
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"SensorConfig.{f.name}={v}: must be a finite number >= 0 (0 = off)")
        if self.white_balance >= 1:
            raise ValueError(f"SensorConfig.white_balance={self.white_balance}: must be < 1")
        if self.jpeg_quality > 95:
            raise ValueError(f"SensorConfig.jpeg_quality={self.jpeg_quality}: use 1..95 (0 = off)")
        if self.latency_frames != int(self.latency_frames) or self.latency_frames > MAX_LATENCY_FRAMES:
            raise ValueError(
                f"SensorConfig.latency_frames={self.latency_frames}: use a whole number of frames in 0.."
                f"{MAX_LATENCY_FRAMES} (0 = off)"
            )

    @property
    def enabled(self) -> bool:
        return any(float(getattr(self, f.name)) > 0 for f in dataclasses.fields(self))

    @property
    def photometric(self) -> bool:
        """Any effect on the picture itself (everything but the latency)."""
        return any(float(getattr(self, f.name)) > 0 for f in dataclasses.fields(self) if f.name != "latency_frames")


@flax.struct.dataclass
class SensorParams:
    """One episode's draw: gain float32, wb float32[3], read_sigma float32, shot float32, quality float32
    (0 = no quantisation), blur float32 (fraction of the commanded motion)."""

    gain: jnp.ndarray
    wb: jnp.ndarray
    read_sigma: jnp.ndarray
    shot: jnp.ndarray
    quality: jnp.ndarray
    blur: jnp.ndarray


def identity_params() -> SensorParams:
    z = jnp.float32(0.0)
    return SensorParams(gain=jnp.float32(1.0), wb=jnp.ones(3, jnp.float32), read_sigma=z, shot=z, quality=z, blur=z)


def sample_params(cfg: SensorConfig, key) -> SensorParams:
    """Draw one episode's sensor parameters from the ranges of `cfg`."""
    k = jax.random.split(key, 6)
    u = lambda i, lo=0.0, hi=1.0, shape=(): jax.random.uniform(k[i], shape, minval=lo, maxval=hi)  # noqa: E731
    wb = 1.0 + cfg.white_balance * u(1, -1.0, 1.0, (3,))
    q = jnp.where(cfg.jpeg_quality > 0, u(4, cfg.jpeg_quality, 95.0), 0.0)
    return SensorParams(
        gain=jnp.exp2(cfg.exposure_stops * u(0, -1.0, 1.0)).astype(jnp.float32),
        wb=wb.at[1].set(1.0).astype(jnp.float32),
        read_sigma=(cfg.read_noise * u(2)).astype(jnp.float32),
        shot=(cfg.shot_noise * u(3)).astype(jnp.float32),
        quality=jnp.asarray(q, jnp.float32),
        blur=(cfg.motion_blur * u(5)).astype(jnp.float32),
    )


# ------------------------------------------------------------------------------------------ the effects


def to_linear(rgb_u8):
    """uint8 display values -> linear intensity float32 in [0, 1]."""
    return (rgb_u8.astype(jnp.float32) / 255.0) ** GAMMA


def to_display(lin):
    """Linear intensity (clipped to [0, 1]) -> display values float32 in [0, 1]."""
    return jnp.clip(lin, 0.0, 1.0) ** (1.0 / GAMMA)


def expose(lin, gain):
    """Exposure x gain on linear intensity (no clipping here; `to_display` clips as the sensor saturates)."""
    return lin * gain


def white_balance(lin, wb):
    """Per-channel gains wb float[3] on linear intensity float[H, W, 3]."""
    return lin * wb


def add_noise(key, lin, read_sigma, shot):
    """Read noise (Gaussian, sigma read_sigma) plus shot noise (variance shot x signal), linear full scale 1."""
    var = read_sigma**2 + shot * jnp.maximum(lin, 0.0)
    return lin + jnp.sqrt(var) * jax.random.normal(key, lin.shape, lin.dtype)


def _dct_matrix() -> np.ndarray:
    n = np.arange(8)
    m = np.cos((2 * n[None, :] + 1) * n[:, None] * np.pi / 16) * np.sqrt(2 / 8)
    m[0] /= np.sqrt(2)
    return m.astype(np.float32)  # orthonormal: X = M x M^T


def jpeg_tables(quality):
    """libjpeg's tables for a quality in [1, 100] (traced): (luma, chroma) float32[8, 8]."""
    q = jnp.clip(quality, 1.0, 100.0)
    scale = jnp.where(q < 50, 5000.0 / q, 200.0 - 2.0 * q)
    return tuple(jnp.clip(jnp.floor((t * scale + 50.0) / 100.0), 1.0, 255.0) for t in (_JPEG_LUMA, _JPEG_CHROMA))


def jpeg_quantize(disp, quality):
    """JPEG-like compression of display values float[H, W, 3] in [0, 1]: YCbCr, 8x8 DCT, coefficients rounded
    to the quality's tables, inverse; quality <= 0 returns the input. H, W are padded (edge) to multiples of 8."""
    h, w = disp.shape[:2]
    ph, pw = -h % 8, -w % 8
    x = jnp.pad(disp * 255.0, ((0, ph), (0, pw), (0, 0)), mode="edge")
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    y = 0.299 * r + 0.587 * g + 0.114 * b
    cb = -0.168736 * r - 0.331264 * g + 0.5 * b
    cr = 0.5 * r - 0.418688 * g - 0.081312 * b
    ycc = jnp.stack([y - 128.0, cb, cr], axis=0)  # [3, H, W]
    hh, ww = ycc.shape[1] // 8, ycc.shape[2] // 8
    blocks = ycc.reshape(3, hh, 8, ww, 8).transpose(0, 1, 3, 2, 4)  # [3, hh, ww, 8, 8]
    m = jnp.asarray(_dct_matrix())
    coef = m @ blocks @ m.T
    luma, chroma = jpeg_tables(quality)
    table = jnp.stack([luma, chroma, chroma])[:, None, None]  # [3, 1, 1, 8, 8]
    coef = jnp.round(coef / table) * table
    out = (m.T @ coef @ m).transpose(0, 1, 3, 2, 4).reshape(3, hh * 8, ww * 8)
    y, cb, cr = out[0] + 128.0, out[1], out[2]
    rgb = jnp.stack([y + 1.402 * cr, y - 0.344136 * cb - 0.714136 * cr, y + 1.772 * cb], axis=-1)
    rgb = jnp.clip(rgb[:h, :w] / 255.0, 0.0, 1.0)
    return jnp.where(quality > 0, rgb, disp)


def _bilinear(img, rows, cols):
    """img float[H, W, C] sampled at float[H, W] coordinates (edge-clamped)."""
    return jnp.stack(
        [
            jax.scipy.ndimage.map_coordinates(img[..., c], [rows, cols], order=1, mode="nearest")
            for c in range(img.shape[-1])
        ],
        axis=-1,
    )


def motion_blur(lin, depth, forward_m, turn_rad, fx, cx, cy, samples: int = 8):
    """Blur of a camera that moved `forward_m` along its axis and turned `turn_rad` (left positive) during the
    exposure, ending at the rendered pose; the frame is the average of `samples` views along the motion.

    lin float[H, W, 3] linear intensity; depth float[H, W] planar depth (m); fx, cx, cy: the image's focal length
    and principal point in pixels (pinhole approximation of the view at the centre). A view `a` (in [0, 1]) of the
    motion before the end sees at pixel p what the end view sees at: horizontal shift +fx * a * turn (an earlier,
    more right-looking camera), and radial scale (Z + a * forward) / Z about (cx, cy) (an earlier camera further
    back sees everything closer to the centre).
    """
    h, w = depth.shape
    v, u = jnp.meshgrid(jnp.arange(h, dtype=jnp.float32), jnp.arange(w, dtype=jnp.float32), indexing="ij")
    z = jnp.maximum(depth, 1e-3)

    def view(a):
        s = (z + a * forward_m) / z
        return _bilinear(lin, cy + (v - cy) * s, cx + (u - cx) * s + fx * a * turn_rad)

    a = (jnp.arange(samples, dtype=jnp.float32) + 0.5) / samples
    return jnp.mean(jax.vmap(view)(a), axis=0)


def apply(key, rgb_u8, depth, params: SensorParams, forward_m, turn_rad, fx, cx, cy, blur_samples: int = 8):
    """The whole chain on one rendered frame uint8[H, W, 3] -> uint8[H, W, 3] (module doc); forward_m, turn_rad:
    the commanded motion of the step that ended at this frame (scaled by params.blur)."""
    lin = to_linear(rgb_u8)
    lin = jax.lax.cond(
        params.blur > 0,
        lambda x: motion_blur(x, depth, params.blur * forward_m, params.blur * turn_rad, fx, cx, cy, blur_samples),
        lambda x: x,
        lin,
    )
    lin = white_balance(expose(lin, params.gain), params.wb)
    lin = add_noise(key, lin, params.read_sigma, params.shot)
    disp = jpeg_quantize(to_display(lin), params.quality)
    return jnp.round(disp * 255.0).astype(jnp.uint8)


