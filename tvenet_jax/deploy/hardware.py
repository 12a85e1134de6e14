"""The real Jetbot: camera (OpenCV / GStreamer), motors (the `jetbot` package) and the stop-the-motors safety.

Interfaces shared with the virtual backend (`tvenet_jax.deploy.virtual`):
- camera: `read(timeout_s) -> uint8 RGB [H, W, 3] | None` (None: no new frame in time), `close()`;
- motors: `execute(action)` (blocking: runs one discrete action, then stops), `stop()`, `close()`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
from collections.abc import Callable

import cv2
import numpy as np

from tvenet_jax.constants import FORWARD, STOP, TURN_LEFT, TURN_RIGHT


class CameraLost(RuntimeError):
    """The camera delivered no frame within the timeout."""


def csi_pipeline(
    sensor_id: int = 0,
    capture_width: int = 1280,
    capture_height: int = 720,
    fps: int = 30,
    flip_method: int = 0,
    width: int = 224,
    height: int = 224,
) -> str:
    """GStreamer pipeline string for the Jetson CSI camera (nvarguscamerasrc), BGR frames into an appsink that
    keeps only the newest frame."""
    return (
        f"nvarguscamerasrc sensor-id={sensor_id} ! video/x-raw(memory:NVMM), width={capture_width}, "
        f"height={capture_height}, framerate={fps}/1, format=NV12 ! nvvidconv flip-method={flip_method} ! "
        f"video/x-raw, width={width}, height={height}, format=BGRx ! videoconvert ! "
        "video/x-raw, format=BGR ! "
        "appsink drop=true max-buffers=1 sync=false"
    )


class CameraSource:
    """OpenCV capture (device index, file, or a GStreamer pipeline string) read by a background thread.

    The thread keeps only the newest frame, so a step never works on a stale buffered image; `read` waits
    for a frame newer than the previous one and returns None after `timeout_s` (camera unplugged, pipeline
    stalled).
    """

    def __init__(
        self,
        source: int | str = 0,
        width: int | None = None,
        height: int | None = None,
        capture: Callable[[], object] | None = None,
    ):
        if capture is not None:
            self.cap = capture()
        elif isinstance(source, str) and "!" in source:
            self.cap = cv2.VideoCapture(source, cv2.CAP_GSTREAMER)
        else:
            self.cap = cv2.VideoCapture(source)
            if width:
                self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            if height:
                self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        if not self.cap.isOpened():
            raise CameraLost(
                f"camera {source!r} could not be opened; check the device index, or for the CSI camera "
                "that OpenCV has GStreamer support (cv2.getBuildInformation()) and use csi_pipeline()"
            )
        self._cond = threading.Condition()
        self._frame: np.ndarray | None = None
        self._seq = 0
        self._taken = 0
        self._running = True
        self._thread = threading.Thread(target=self._grab, name="camera", daemon=True)
        self._thread.start()

    def _grab(self) -> None:
        while self._running:
            ok, bgr = self.cap.read()
            if not ok:
                time.sleep(0.005)
                continue
            with self._cond:
                self._frame = bgr
                self._seq += 1
                self._cond.notify_all()

    def read(self, timeout_s: float = 1.0) -> np.ndarray | None:
        with self._cond:
            if not self._cond.wait_for(lambda: self._seq > self._taken, timeout=timeout_s):
                return None
            self._taken, bgr = self._seq, self._frame
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
        self.cap.release()


@dataclasses.dataclass(frozen=True)
class MotionCalibration:
    """Motor commands of the discrete actions: wheel speeds in the `jetbot` package's [-1, 1] units held for
    a duration. Defaults are starting points for a stock Jetbot on a hard floor; calibrate with `rescaled`.

    forward_speed, forward_s: both wheels for FORWARD (target 0.25 m); turn_speed, turn_s: opposite wheels for
    TURN_LEFT / TURN_RIGHT (target 10 deg); left_trim, right_trim multiply the wheel speeds (to straighten
    a drift);
    settle_s: pause after stopping so the camera sees a still scene.
    """

    forward_speed: float = 0.3
    forward_s: float = 0.9
    turn_speed: float = 0.25
    turn_s: float = 0.12
    left_trim: float = 1.0
    right_trim: float = 1.0
    settle_s: float = 0.15

    def __post_init__(self):
        for name, high in (
            ("forward_speed", 1.0),
            ("turn_speed", 1.0),
            ("left_trim", 2.0),
            ("right_trim", 2.0),
        ):
            v = getattr(self, name)
            if not 0.0 < v <= high:
                raise ValueError(f"MotionCalibration.{name}={v} must be in (0, {high:g}]")
        for name in ("forward_s", "turn_s", "settle_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"MotionCalibration.{name}={getattr(self, name)} must be >= 0 seconds")

    def rescaled(
        self,
        measured_forward_m: float | None = None,
        measured_turn_deg: float | None = None,
        target_forward_m: float = 0.25,
        target_turn_deg: float = 10.0,
    ) -> MotionCalibration:
        """Durations scaled so that one action moves the target amount, from what one action with these
        settings was measured to do (motion is close to linear in the duration at a fixed speed)."""
        out = self
        if measured_forward_m:
            out = dataclasses.replace(out, forward_s=self.forward_s * target_forward_m / measured_forward_m)
        if measured_turn_deg:
            out = dataclasses.replace(out, turn_s=self.turn_s * target_turn_deg / abs(measured_turn_deg))
        return out

    def command(self, action: int) -> tuple[float, float, float]:
        """(left, right, seconds) of an action id."""
        if action == FORWARD:
            left, right, secs = self.forward_speed, self.forward_speed, self.forward_s
        elif action == TURN_LEFT:
            left, right, secs = -self.turn_speed, self.turn_speed, self.turn_s
        elif action == TURN_RIGHT:
            left, right, secs = self.turn_speed, -self.turn_speed, self.turn_s
        elif action == STOP:
            return 0.0, 0.0, 0.0
        else:
            raise ValueError(f"invalid action {action!r}: use FORWARD=0, TURN_LEFT=1, TURN_RIGHT=2, STOP=3")
        return left * self.left_trim, right * self.right_trim, secs


class JetbotMotors:
    """The Jetbot's motors through `jetbot.Robot` (`set_motors(left, right)`, `stop()`), an optional
    dependency
    (pass `robot=` to use anything with that interface)."""

    def __init__(
        self,
        calibration: MotionCalibration = MotionCalibration(),
        robot=None,
        sleep: Callable[[float], None] = time.sleep,
    ):
        if robot is None:
            try:
                from jetbot import Robot
            except ImportError as e:
                raise ImportError(
                    "backend 'jetbot' needs the `jetbot` package (github.com/NVIDIA-AI-IOT/jetbot) "
                    "on the robot; use --backend virtual elsewhere"
                ) from e
            robot = Robot()
        self.robot, self.calibration, self.sleep = robot, calibration, sleep
        self.max_motion_s = max(calibration.forward_s, calibration.turn_s)

    def execute(self, action: int) -> None:
        left, right, secs = self.calibration.command(int(action))
        if secs > 0:
            try:
                self.robot.set_motors(left, right)
                self.sleep(secs)
            finally:
                self.stop()
        self.sleep(self.calibration.settle_s)

    def stop(self) -> None:
        self.robot.stop()

    def close(self) -> None:
        self.stop()


class Watchdog:
    """Calls `on_timeout` (stop the motors) if `kick()` is not called within `timeout_s` while armed.

    Guards against a step that hangs while the wheels may be turning (a stalled bus write, a blocked sleep).
    """

    def __init__(self, timeout_s: float, on_timeout: Callable[[], None]):
        self.timeout_s, self.on_timeout = float(timeout_s), on_timeout
        self.fired = False
        self._deadline: float | None = None
        self._cond = threading.Condition()
        self._running = True
        self._thread = threading.Thread(target=self._watch, name="watchdog", daemon=True)
        self._thread.start()

    def kick(self) -> None:
        with self._cond:
            self._deadline = time.monotonic() + self.timeout_s
            self._cond.notify_all()

    def disarm(self) -> None:
        with self._cond:
            self._deadline = None
            self._cond.notify_all()

    def _watch(self) -> None:
        with self._cond:
            while self._running:
                if self._deadline is None:
                    self._cond.wait()
                    continue
                left = self._deadline - time.monotonic()
                if left > 0:
                    self._cond.wait(timeout=left)
                    continue
                self._deadline = None
                self.fired = True
                try:
                    self.on_timeout()
                except Exception:  # noqa: BLE001 - the watchdog must survive a failing stop
                    pass

    def close(self) -> None:
        with self._cond:
            self._running = False
            self._cond.notify_all()
        self._thread.join(timeout=1.0)


class SafetyStop:
    """Context manager that always stops the motors on exit (normal end, camera loss, timeout, exception,
    Ctrl-C); with `motion_timeout_s`, a `Watchdog` also stops them if one motion overruns.

        with SafetyStop(motors, motion_timeout_s=3.0) as safety:
            for ...:
                with safety.motion():
                    motors.execute(action)
                if safety.reason:  # the watchdog fired
                    break
    """

    def __init__(self, motors, motion_timeout_s: float | None = None, log: Callable[[str], None] = print):
        self.motors, self.log = motors, log
        self.motion_timeout_s = motion_timeout_s
        self.watchdog: Watchdog | None = None
        self.reason: str | None = None

    def __enter__(self) -> SafetyStop:
        if self.motion_timeout_s:
            self.watchdog = Watchdog(self.motion_timeout_s, self._timeout)
        return self

    def _timeout(self) -> None:
        self.reason = "motion timeout"
        self.log(f"safety: a motion did not finish within {self.motion_timeout_s:.1f} s, stopping the motors")
        self.motors.stop()

    @contextlib.contextmanager
    def motion(self):
        """Guard one motor command with the watchdog (no-op without `motion_timeout_s`)."""
        if self.watchdog is None:
            yield
            return
        self.watchdog.kick()
        try:
            yield
        finally:
            self.watchdog.disarm()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self.watchdog is not None:
            self.watchdog.close()
        if exc_type is not None and self.reason is None:
            self.reason = "camera lost" if issubclass(exc_type, CameraLost) else f"{exc_type.__name__}: {exc}"
        try:
            self.motors.stop()
        except Exception as e:  # noqa: BLE001 - report, but do not hide the original error
            self.log(f"safety: stopping the motors failed: {e!r}")
            if exc_type is None:
                raise
        if exc_type is not None:
            self.log(f"safety: motors stopped ({self.reason})")
        return False
