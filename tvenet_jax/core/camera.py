"""Camera models from a calibration, their per-pixel ray tables and the crop the robot runtime applies.

One rule for the simulator (which casts one ray per pixel of the model) and the robot runtime (which crops and
resizes a real frame to the networks' input): numpy only, no jax.

Models (`CameraModel.model`):
- "ideal": the simulator's default square pinhole, `f = (S/2) / tan(hfov/2)` at the env's image size with
  `robot.hfov_deg` (docs/CONVENTIONS.md); it has no parameters here and keeps the renderer's hfov path (hfov jitter
  included), so nothing changes by default;
- "pinhole": OpenCV's calib3d model, distortion `(k1, k2, p1, p2[, k3[, k4, k5, k6]])` (`cv2.undistortPoints`);
- "fisheye": OpenCV's `cv2.fisheye` (equidistant, Kannala-Brandt) model, distortion `(k1, k2, k3, k4)`.

Pixel coordinates are OpenCV's: the centre of pixel (row v, column u) is at (u, v), so an ideal pinhole of S
pixels has cx = cy = S/2 - 0.5. Camera frame: OpenCV's (x right, y down, z forward); the robot body frame of the
renderer is (forward, left, up) = (z, -x, -y).

Depth convention: every model's depth image holds *planar* depth, the distance along the optical axis (z), as the
ideal pinhole always did and as depth cameras report: the 3-D point of pixel p with depth d is d * (x, y, 1),
(x, y) = `normalized(p)` (what `cv2.undistortPoints` returns). The ray tables here are unit vectors; the renderer
scales them to unit forward component, so its ray parameter is that planar depth. (Euclidean range along the ray
is d * |(x, y, 1)| = d / cos(angle to the axis).) Pixels must look less than `MAX_ANGLE_DEG` off the axis, which
OpenCV's fisheye model (θ = atan(r)) implies anyway.

Calibration files (`load_calibration`): OpenCV FileStorage YAML or JSON as its calibration tools write them
(`camera_matrix` / `cameraMatrix` / `K`, `distortion_coefficients` / `dist_coeffs` / `D`, `image_width` /
`image_height` or `cameraResolution`; fisheye when `fisheye_model: 1`, `model: fisheye` or
`distortion_model: equidistant`), ROS `camera_info` YAML (`camera_matrix`, `distortion_model` plumb_bob /
rational_polynomial / equidistant, `distortion_coefficients`, `image_width` / `image_height`; also the message's
own `K` / `D` / `width` / `height`), Kalibr camchain YAML (first camera; radtan / equidistant) and this module's
own JSON (`CameraModel.to_dict`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

MODELS = ("ideal", "pinhole", "fisheye")
PINHOLE_COEFFS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
FISHEYE_COEFFS = ("k1", "k2", "k3", "k4")
MAX_ANGLE_DEG = 89.0  # planar depth needs every ray in front of the camera
_TOL = 1e-12  # undistortion residual (normalised image units, ~1e-9 pixel)


class CameraError(ValueError):
    """A calibration that cannot be read or used (bad file, unsupported model, pixels without a ray)."""


def _first_turn(grid: np.ndarray, slope: np.ndarray) -> float:
    """The first grid value after which a sampled function stops increasing (slope[i] over grid[i]..grid[i+1]
    not > 0), +inf if it increases over the whole grid."""
    bad = np.flatnonzero(~(slope > 0))
    return float(grid[bad[0]]) if bad.size else math.inf


def center_square(height: int, width: int) -> tuple[int, int, int]:
    """(top, left, side) of the centre square crop of an image — what the robot runtime does to every camera
    frame before resizing it to the networks' input (`deploy.runtime.to_square`), and what `network_camera`
    models for the simulator."""
    side = min(int(height), int(width))
    return (int(height) - side) // 2, (int(width) - side) // 2, side


@dataclasses.dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera at one image size (frozen and hashable: it lives in the static `EnvConfig`).

    model: "ideal" (default: the simulator's square pinhole from `robot.hfov_deg`; no other field is used),
    "pinhole" or "fisheye" (see the module doc); size: (width, height) pixels; fx, fy, cx, cy: OpenCV camera
    matrix entries (no skew); dist: the model's distortion coefficients in OpenCV order (pinhole: 0, 4, 5 or 8
    of `PINHOLE_COEFFS`, missing ones are 0; fisheye: the 4 of `FISHEYE_COEFFS`); name: free text.
    """

    model: str = "ideal"
    size: tuple = ()
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    dist: tuple = ()
    name: str = ""

    def __post_init__(self):
        if self.model not in MODELS:
            raise CameraError(f"camera model {self.model!r}; use one of {MODELS}")
        for f in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, f, float(getattr(self, f)))
        object.__setattr__(self, "dist", tuple(float(d) for d in self.dist))
        object.__setattr__(self, "size", tuple(int(s) for s in self.size))
        if self.model == "ideal":
            return
        if len(self.size) != 2 or min(self.size) < 1:
            raise CameraError(f"camera size {self.size}: need (width, height) >= 1 pixel")
        if not (self.fx > 0 and self.fy > 0) or not all(math.isfinite(v) for v in (self.cx, self.cy)):
            raise CameraError(f"camera matrix fx={self.fx}, fy={self.fy}, cx={self.cx}, cy={self.cy}: need fx, fy > 0")
        if not all(math.isfinite(d) for d in self.dist):
            raise CameraError(f"distortion {self.dist}: coefficients must be finite")
        n = len(self.dist)
        if self.model == "pinhole" and n not in (0, 4, 5, 8):
            extra = self.dist[8:] if n in (12, 14) else None
            if extra is None or any(extra):
                raise CameraError(
                    f"pinhole distortion has {n} coefficients; supported: 4, 5 or 8 (k1, k2, p1, p2[, k3[, k4, "
                    "k5, k6]]) — the thin-prism / tilted-sensor terms of the 12/14-coefficient models are not"
                )
            object.__setattr__(self, "dist", self.dist[:8])
        if self.model == "fisheye" and n != 4:
            raise CameraError(f"fisheye distortion needs 4 coefficients (k1, k2, k3, k4), got {n}")

    # -- construction --------------------------------------------------------------------------------------
    @classmethod
    def ideal_pinhole(cls, size: int, hfov: float) -> CameraModel:
        """The simulator's default camera as an explicit OpenCV pinhole (square, no distortion)."""
        f = (size / 2.0) / math.tan(hfov / 2.0)
        return cls("pinhole", (size, size), f, f, size / 2.0 - 0.5, size / 2.0 - 0.5, (), f"ideal {size}px")

    @property
    def is_ideal(self) -> bool:
        return self.model == "ideal"

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    def matrix(self) -> np.ndarray:
        """The OpenCV camera matrix K float64[3, 3]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def coeffs(self) -> np.ndarray:
        """Distortion float64[8] (pinhole, zero-padded) or float64[4] (fisheye), OpenCV order."""
        n = 4 if self.model == "fisheye" else 8
        return np.array(list(self.dist) + [0.0] * (n - len(self.dist)))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def _need_calibrated(self):
        if self.is_ideal:
            raise CameraError(
                "the 'ideal' camera has no intrinsics of its own; use CameraModel.ideal_pinhole(size, hfov)"
            )

    # -- resampling: what happens to a frame on its way to the networks --------------------------------------
    def scaled(self, width: int, height: int) -> CameraModel:
        """The model of the frames resized to width x height (any aspect; cv2.resize's pixel-centre mapping
        u' = (u + 0.5) * s - 0.5, which GStreamer's scalers follow too)."""
        self._need_calibrated()
        sx, sy = width / self.width, height / self.height
        return dataclasses.replace(
            self,
            size=(int(width), int(height)),
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
        )

    def cropped(self, top: int, left: int, width: int, height: int) -> CameraModel:
        """The model of the width x height window of the frames starting at (top, left)."""
        self._need_calibrated()
        return dataclasses.replace(self, size=(int(width), int(height)), cx=self.cx - left, cy=self.cy - top)

    # -- geometry -------------------------------------------------------------------------------------------
    def project(self, points) -> np.ndarray:
        """Pixel coordinates float64[..., 2] of camera-frame points float[..., 3] (z > 0) — `cv2.projectPoints`
        / `cv2.fisheye.projectPoints` with zero pose."""
        self._need_calibrated()
        p = np.asarray(points, np.float64)
        x, y = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
        xd, yd = self._distort(x, y)
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)

    def _distort(self, x, y):
        """Normalised undistorted (x, y) -> normalised distorted (x_d, y_d)."""
        if self.model == "fisheye":
            k1, k2, k3, k4 = self.coeffs()
            r = np.hypot(x, y)
            th = np.arctan(r)
            t2 = th * th
            thd = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            s = np.where(r > 1e-15, thd / np.maximum(r, 1e-300), 1.0)
            return x * s, y * s
        k1, k2, p1, p2, k3, k4, k5, k6 = self.coeffs()
        r2 = x * x + y * y
        rad = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return xd, yd

    def _undistort_pinhole(self, xd, yd):
        """Newton's method on the 2-D distortion map, from the distorted point; returns (x, y, ok)."""
        k1, k2, p1, p2, k3, k4, k5, k6 = self.coeffs()
        x, y = xd.copy(), yd.copy()

        def residual(x, y):
            fx_, fy_ = self._distort(x, y)
            return fx_ - xd, fy_ - yd

        ex, ey = residual(x, y)
        for _ in range(100):
            r2 = x * x + y * y
            num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
            dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
            dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
            rad = num / den
            drad = (dnum * den - num * dden) / (den * den)  # d rad / d r2
            j00 = rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x
            j01 = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
            j11 = rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x
            det = j00 * j11 - j01 * j01  # j10 == j01
            det = np.where(np.abs(det) < 1e-30, 1e-30, det)
            sx = (j11 * ex - j01 * ey) / det
            sy = (j00 * ey - j01 * ex) / det
            step = np.ones_like(x)
            err = np.hypot(ex, ey)
            for _ in range(30):  # backtracking: accept the largest step 2^-k that lowers the residual
                nx, ny = x - step * sx, y - step * sy
                nex, ney = residual(nx, ny)
                worse = ~(np.hypot(nex, ney) < err) & (err > _TOL)
                if not worse.any():
                    break
                step = np.where(worse, step * 0.5, step)
            x, y, ex, ey = nx, ny, nex, ney
            if np.all(np.hypot(ex, ey) <= _TOL):
                break
        ok = np.hypot(ex, ey) <= 1e-9
        # The inverse is the one on the monotone branch: r * rad(r) increasing from the centre to the point.
        r = np.hypot(x, y)
        s = np.linspace(0.0, 1.0, 4097) * (1.001 * float(np.max(r, initial=0.0)) + 1e-9)
        s2 = s * s
        rd = s * (1.0 + s2 * (k1 + s2 * (k2 + s2 * k3))) / (1.0 + s2 * (k4 + s2 * (k5 + s2 * k6)))
        ok &= r < _first_turn(s, np.diff(rd))
        return x, y, ok

    def _undistort_fisheye(self, xd, yd):
        """Unit rays float64[..., 3] and ok of distorted fisheye points (1-D Newton on theta_d(theta))."""
        k = self.coeffs()
        thd = np.hypot(xd, yd)
        th = np.minimum(thd, math.pi / 2)

        def poly(t):
            t2 = t * t
            return t * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))) - thd

        def deriv(t):
            t2 = t * t
            return 1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))

        for _ in range(100):
            d = deriv(th)
            th = np.clip(th - poly(th) / np.where(np.abs(d) < 1e-12, 1e-12, d), 0.0, math.pi / 2)
            if np.all(np.abs(poly(th)) <= _TOL):
                break
        ok = np.abs(poly(th)) <= 1e-9
        s = np.linspace(0.0, math.pi / 2, 4097)
        ok &= th < _first_turn(s, deriv(s[1:]))
        scale = np.where(thd > 1e-15, np.sin(th) / np.maximum(thd, 1e-300), 1.0)
        return np.stack([xd * scale, yd * scale, np.cos(th)], axis=-1), ok

    def _rays_ok(self, pixels):
        p = np.asarray(pixels, np.float64)
        xd, yd = (p[..., 0] - self.cx) / self.fx, (p[..., 1] - self.cy) / self.fy
        if self.model == "fisheye":
            rays, ok = self._undistort_fisheye(xd, yd)
        else:
            x, y, ok = self._undistort_pinhole(xd, yd)
            rays = np.stack([x, y, np.ones_like(x)], axis=-1)
            rays = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
        ok &= rays[..., 2] > math.cos(math.radians(MAX_ANGLE_DEG))
        return rays, ok

    def unit_rays(self, pixels) -> np.ndarray:
        """Unit camera-frame rays float64[..., 3] of pixel coordinates float[..., 2] (u, v); raises CameraError
        where the model gives no ray (outside the monotone part of the distortion, or >= MAX_ANGLE_DEG off
        the axis)."""
        self._need_calibrated()
        rays, ok = self._rays_ok(pixels)
        if not ok.all():
            bad = np.asarray(pixels, np.float64)[~ok]
            raise CameraError(
                f"{self.name or self.model} camera: {len(bad)} pixel(s) (e.g. u, v = {bad[0].round(1).tolist()}) "
                f"have no ray in front of the camera (distortion not invertible there, or >= {MAX_ANGLE_DEG} deg "
                "off the axis); crop the image (cropped) or check the calibration"
            )
        return rays

    def normalized(self, pixels) -> np.ndarray:
        """Undistorted normalised coordinates (x, y) = (X/Z, Y/Z) float64[..., 2] of pixels — what
        `cv2.undistortPoints` / `cv2.fisheye.undistortPoints` return."""
        r = self.unit_rays(pixels)
        return r[..., :2] / r[..., 2:]

    def pixel_centres(self) -> np.ndarray:
        """float64[H, W, 2] (u, v) of every pixel centre."""
        v, u = np.meshgrid(
            np.arange(self.height, dtype=np.float64), np.arange(self.width, dtype=np.float64), indexing="ij"
        )
        return np.stack([u, v], axis=-1)

    def ray_table(self) -> np.ndarray:
        """Unit camera-frame (x right, y down, z forward) ray of every pixel centre, float64[H, W, 3]."""
        self._need_calibrated()
        return self.unit_rays(self.pixel_centres())

    def body_ray_table(self) -> np.ndarray:
        """The ray table in the robot body frame (forward, left, up), float32[H, W, 3] unit vectors: what the
        renderer (`rays=`) and the ground-truth back-projection take."""
        r = self.ray_table()
        return np.ascontiguousarray(np.stack([r[..., 2], -r[..., 0], -r[..., 1]], axis=-1), np.float32)

    def fov_deg(self) -> dict[str, float]:
        """Full field of view (degrees) through the image centre lines and the diagonal (pixel-centre extent)."""
        self._need_calibrated()
        w, h = self.width - 1, self.height - 1
        cx, cy = w / 2.0, h / 2.0

        def angle(a, b):
            ra, rb = self.unit_rays(np.array([a, b], np.float64))
            return math.degrees(math.acos(float(np.clip(ra @ rb, -1.0, 1.0))))

        return {
            "horizontal": angle((0, cy), (w, cy)),
            "vertical": angle((cx, 0), (cx, h)),
            "diagonal": angle((0, 0), (w, h)),
        }


def network_camera(frames: CameraModel, size: int) -> CameraModel:
    """The model of the networks' size x size input made from frames of `frames`: the runtime's centre square
    crop (`center_square`) resized to size (`deploy.runtime.image_tensor`)."""
    top, left, side = center_square(frames.height, frames.width)
    return frames.cropped(top, left, side, side).scaled(size, size)


def sim_ray_table(camera: CameraModel, size: int) -> np.ndarray | None:
    """Body-frame ray table float32[size, size, 3] of the size x size network input of `camera` (the model of
    the frames the runtime receives), or None for the ideal pinhole (the renderer's own hfov rays)."""
    if camera.is_ideal:
        return None
    return network_camera(camera, size).body_ray_table()


# ------------------------------------------------------------------------------------------ calibration files


def _matrix(value, where: str) -> np.ndarray:
    """An OpenCV matrix node ({rows, cols, data}), a ROS {rows, cols, data} block or a plain (nested) list."""
    if isinstance(value, dict):
        if "data" not in value:
            raise CameraError(f"{where}: matrix without 'data'")
        data = np.asarray(value["data"], np.float64).reshape(-1)
        rows, cols = value.get("rows"), value.get("cols")
        if rows is not None and cols is not None and int(rows) * int(cols) != data.size:
            raise CameraError(f"{where}: {rows}x{cols} matrix with {data.size} values")
        return data
    try:
        return np.asarray(value, np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise CameraError(f"{where}: not a matrix ({e})") from None


def _first(d: dict, *keys):
    for k in keys:
        if k in d:
            return d[k], k
    return None, None


def _model_name(text, where: str) -> str:
    t = str(text).strip().lower()
    if t in ("plumb_bob", "rational_polynomial", "radtan", "pinhole", "opencv", "brown", "brown_conrady"):
        return "pinhole"
    if t in ("equidistant", "fisheye", "kannala_brandt", "kb4", "opencv_fisheye"):
        return "fisheye"
    raise CameraError(
        f"{where}: distortion model {text!r} is not supported (plumb_bob, rational_polynomial, "
        "radtan: OpenCV pinhole; equidistant / fisheye: cv2.fisheye)"
    )


def calibration_from_dict(d: dict, where: str = "calibration") -> CameraModel:
    """A CameraModel from a parsed calibration file (any of the formats of the module doc)."""
    if not isinstance(d, dict):
        raise CameraError(f"{where}: expected a mapping at the top level")
    if "model" in d and "fx" in d:  # this module's own format
        try:
            return CameraModel(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})
        except TypeError as e:
            raise CameraError(f"{where}: {e}") from None
    if "cam0" in d and isinstance(d["cam0"], dict):  # Kalibr camchain
        c = d["cam0"]
        fu, fv, pu, pv = (float(v) for v in c["intrinsics"][:4])
        w, h = (int(v) for v in c["resolution"])
        model = _model_name(c.get("distortion_model", "radtan"), where)
        return CameraModel(
            model, (w, h), fu, fv, pu, pv, tuple(c.get("distortion_coeffs", ())), str(c.get("rostopic", "cam0"))
        )
    k, kname = _first(d, "camera_matrix", "cameraMatrix", "camera_Matrix", "K", "k", "intrinsic_matrix")
    if k is None:
        raise CameraError(f"{where}: no camera matrix (camera_matrix / cameraMatrix / K)")
    k = _matrix(k, f"{where}: {kname}")
    if k.size != 9:
        raise CameraError(f"{where}: {kname} has {k.size} values, expected 3x3")
    k = k.reshape(3, 3)
    if abs(k[0, 1]) > 1e-9 * abs(k[0, 0]):
        raise CameraError(f"{where}: camera matrix with skew {k[0, 1]} is not supported")
    dist, dname = _first(
        d, "distortion_coefficients", "dist_coeffs", "distCoeffs", "distortion_coeffs", "dist_coeff", "D", "d"
    )
    dist = () if dist is None else tuple(_matrix(dist, f"{where}: {dname}").tolist())
    w, _ = _first(d, "image_width", "width", "imageWidth")
    h, _ = _first(d, "image_height", "height", "imageHeight")
    res, _ = _first(d, "cameraResolution", "image_size", "resolution", "imageSize")
    if (w is None or h is None) and res is not None:
        w, h = (int(v) for v in _matrix(res, f"{where}: resolution")[:2])
    if w is None or h is None:
        raise CameraError(f"{where}: no image size (image_width / image_height or cameraResolution)")
    model = "pinhole"
    dm, _ = _first(d, "distortion_model", "model", "camera_model")
    if dm is not None and str(dm).strip():
        model = _model_name(dm, where)
    if int(d.get("fisheye_model", 0) or 0) == 1 or d.get("fisheye") is True:
        model = "fisheye"
    name = str(d.get("camera_name", d.get("name", "")) or "")
    return CameraModel(model, (int(w), int(h)), k[0, 0], k[1, 1], k[0, 2], k[1, 2], dist, name)


def _load_yaml(text: str, where: str):
    try:
        import yaml
    except ImportError as e:
        raise CameraError(f"{where}: reading YAML needs PyYAML (pip install pyyaml), or give the JSON") from e

    class Loader(yaml.SafeLoader):
        pass

    def opencv_node(loader, node):
        return loader.construct_mapping(node, deep=True)

    for tag in ("tag:yaml.org,2002:opencv-matrix", "tag:yaml.org,2002:opencv-nd-matrix"):
        Loader.add_constructor(tag, opencv_node)
    # OpenCV writes a "%YAML:1.0" directive, which is not YAML 1.1 syntax.
    lines = [ln for ln in text.splitlines() if not ln.startswith("%YAML")]
    try:
        return yaml.load("\n".join(lines), Loader=Loader)  # noqa: S506 (SafeLoader subclass)
    except yaml.YAMLError as e:
        raise CameraError(f"{where}: not valid YAML ({str(e).splitlines()[0]})") from None


def load_calibration(path: str | Path) -> CameraModel:
    """Read a calibration file (.yaml / .yml / .json; formats of the module doc) into a CameraModel at the
    calibration's image size."""
    p = Path(path)
    if not p.is_file():
        raise CameraError(f"{p}: calibration file not found")
    text = p.read_text()
    if p.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise CameraError(f"{p}: not valid JSON ({e})") from None
    else:
        data = _load_yaml(text, str(p))
    try:
        return calibration_from_dict(data, str(p))
    except (KeyError, TypeError, ValueError) as e:
        if isinstance(e, CameraError):
            raise
        raise CameraError(f"{p}: not a usable calibration ({type(e).__name__}: {e})") from None
