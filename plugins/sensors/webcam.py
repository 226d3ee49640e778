"""The ``webcam`` and ``video`` sensors: skeletons from an ordinary camera, through MediaPipe Pose
(SPEC.md §10).

``--sensor webcam[:device=N,...]`` reads a camera by index through OpenCV; ``--sensor
video:PATH[,loop=1,...]`` reads a video file or a still image the same way (a still repeats at
``fps``, default 30). Options for both: ``width``, ``height``, ``fps``, ``hfov_deg`` (default
60) or ``intrinsics`` (a file), ``person_height_m``, ``camera_height_m`` and ``tilt_deg``.
MediaPipe and OpenCV come with ``pip install 'kuatro[webcam]'``; without them the sensor says so
in one line. Only MediaPipe's ``model_complexity=1`` model ships inside its wheel, so that is the
one used: nothing is ever downloaded at run time.

On a real clock the camera is read by one thread and the pose is found by another: the reader
keeps only the newest image, so a slow inference drops images instead of delaying the stream,
and every frame is stamped with its capture time. A video plays at its own frame rate; on a
virtual clock (``--fast``) every image of it is used, one after the other, deterministically.
The geometry (landmarks → joints, placement in camera space) is ``blazepose``, numpy alone.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import logging
import math
import os
import queue
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from kuatro import hookimpl
from kuatro.bodyframe import BodyFrame
from kuatro.clock import Clock, VirtualClock
from kuatro.errors import ConfigError, SensorUnavailable
from kuatro.plugins.sensors.blazepose import Intrinsics, Placement, landmarks_to_joints, place_landmarks
from kuatro.sensor import Sensor
from kuatro.support.options import parse_argument_options

log = logging.getLogger(__name__)

INSTALL = "pip install 'kuatro[webcam]'"
MAX_IDS = 6  # ids 0..5 in rotation, as a Kinect hands them out
STILL_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff"}


class Landmarks(Protocol):
    """One person's landmarks as MediaPipe reports them (``kuatro.sim.pinhole.PoseLandmarks``
    has the same fields): ``image`` ``(33, 3)`` normalised x, y (y down) and relative z;
    ``world`` ``(33, 3)`` metres around the hips; ``visibility`` ``(33,)``."""

    image: np.ndarray
    world: np.ndarray
    visibility: np.ndarray


@dataclasses.dataclass(frozen=True)
class _Found:
    image: np.ndarray
    world: np.ndarray
    visibility: np.ndarray


Estimator = Callable[[np.ndarray], "Landmarks | None"]  # an RGB image → the person in it, or None


def load_cv2(what: str) -> Any:
    """OpenCV, or ``SensorUnavailable`` naming the install command."""
    # OpenCV's own messages (a missing /dev/video0, say) would spill round the one-line error
    # that the sensor gives itself.
    os.environ.setdefault("OPENCV_LOG_LEVEL", "FATAL")
    try:
        cv2 = importlib.import_module("cv2")
    except ImportError as e:
        raise SensorUnavailable(f"{what} needs OpenCV and MediaPipe: {INSTALL} (cv2 does not import: {e})") from e
    set_level = getattr(getattr(cv2, "utils", None), "logging", None)
    if set_level is not None and hasattr(set_level, "setLogLevel"):
        set_level.setLogLevel(getattr(set_level, "LOG_LEVEL_FATAL", 1))
    return cv2


class MediaPipePose:
    """MediaPipe Pose (the legacy ``solutions.pose``) with its bundled full model
    (``model_complexity=1``: the only one inside the wheel; the others download at run time)."""

    def __init__(self, what: str, *, video: bool = True, min_confidence: float = 0.5) -> None:
        if importlib.util.find_spec("mediapipe") is None:
            hint = (
                ""
                if sys.version_info < (3, 13)
                else f" (MediaPipe 0.10.14 has wheels for CPython 3.11 and 3.12; this is {sys.version.split()[0]})"
            )
            raise SensorUnavailable(f"{what} needs MediaPipe: {INSTALL}{hint}")
        try:
            mp = importlib.import_module("mediapipe")
            solutions = mp.solutions
        except (ImportError, AttributeError) as e:
            raise SensorUnavailable(f"{what} needs MediaPipe 0.10.14 with mediapipe.solutions: {INSTALL} ({e})") from e
        self._pose = solutions.pose.Pose(
            static_image_mode=not video,
            model_complexity=1,
            smooth_landmarks=video,
            min_detection_confidence=min_confidence,
            min_tracking_confidence=min_confidence,
        )

    def __call__(self, rgb: np.ndarray) -> Landmarks | None:
        result = self._pose.process(rgb)
        if result.pose_landmarks is None or result.pose_world_landmarks is None:
            return None
        # MediaPipe answers in protobuf messages: reading them is a loop in Python.
        image = np.array([(p.x, p.y, p.z, p.visibility) for p in result.pose_landmarks.landmark])
        world = np.array([(p.x, p.y, p.z) for p in result.pose_world_landmarks.landmark])
        return _Found(image[:, :3], world, image[:, 3])

    def close(self) -> None:
        self._pose.close()


class Skeletons:
    """Landmarks → body frames of one camera: placement, the 33 → 25 mapping, one person with an
    id that changes when they are lost and found again, and the person's size held steady once
    it is known (a size estimated afresh every frame would make the depth jitter)."""

    def __init__(self, placement: Placement, intrinsics: Intrinsics, *, settle_frames: int = 15) -> None:
        self.placement = placement
        self.intrinsics = intrinsics
        self.settle_frames = settle_frames
        self._next_id = 0
        self._uid: int | None = None
        self._log_scale = 0.0
        self._scale_frames = 0
        self._measures_scale = placement.person_height_m is not None or placement.camera_height_m is not None

    def frame(self, found: Landmarks | None, t: float, stamp: float, size: tuple[int, int]) -> BodyFrame:
        """The body frame for one image of ``size`` (width, height): empty when nobody is in it."""
        if found is None:
            self._uid = None
            self._scale_frames = 0
            return BodyFrame.empty(t, stamp=stamp)
        if self._uid is None:
            self._uid = self._next_id
            self._next_id = (self._next_id + 1) % MAX_IDS
        intr = self.intrinsics.scaled_to(*size)
        px = np.asarray(found.image, dtype=float)[:, :2] * np.array(size, dtype=float)
        settled = self._measures_scale and self._scale_frames >= self.settle_frames
        points, scale = place_landmarks(
            px,
            found.world,
            found.visibility,
            intr,
            self.placement,
            scale=math.exp(self._log_scale) if settled else None,
        )
        if self._measures_scale and not settled and math.isfinite(scale) and scale > 0:
            # The running mean of the first frames' sizes becomes the person's size.
            self._scale_frames += 1
            self._log_scale += (math.log(scale) - self._log_scale) / self._scale_frames
        joints, confidence = landmarks_to_joints(points, found.visibility)
        bad = ~np.isfinite(joints).all(-1)
        joints[bad] = np.nan
        confidence[bad] = 0.0
        return BodyFrame.of(t, [self._uid], joints[None], confidence[None], stamp=stamp)


# ------------------------------------------------------------------------------- capture


@dataclasses.dataclass(frozen=True)
class CameraOptions:
    """``width``/``height``/``fps``: ask the camera for this mode (0: its own); ``hfov_deg``:
    its horizontal field of view; ``intrinsics``: a file of its calibrated intrinsics (then
    ``hfov_deg`` is not used); ``person_height_m``, ``camera_height_m`` and ``tilt_deg``
    (degrees it looks down): what is known of the scene; ``min_confidence``: MediaPipe's
    detection and tracking threshold."""

    device: int = 0
    width: int = 0
    height: int = 0
    fps: float = 0.0
    hfov_deg: float = 60.0
    intrinsics: str = ""
    person_height_m: float | None = None
    camera_height_m: float | None = None
    tilt_deg: float = 0.0
    min_confidence: float = 0.5

    def __post_init__(self) -> None:
        if self.device < 0:
            raise ValueError(f"device must be 0 or more, got {self.device}")
        if self.width < 0 or self.height < 0:
            raise ValueError(f"width and height must be 0 (the camera's own) or more, got {self.width}x{self.height}")
        if not (math.isfinite(self.fps) and 0 <= self.fps <= 1000):
            raise ValueError(f"fps must be within 0..1000 (0: the camera's own), got {self.fps}")
        if not 1 <= self.hfov_deg <= 179:
            raise ValueError(f"hfov_deg must be within 1..179, got {self.hfov_deg}")
        if not 0 < self.min_confidence <= 1:
            raise ValueError(f"min_confidence must be within 0..1, got {self.min_confidence}")
        Placement(self.person_height_m, self.camera_height_m, self.tilt_deg)  # checks the ranges


@dataclasses.dataclass(frozen=True)
class VideoOptions(CameraOptions):
    """``path``: a video file or a still image; ``loop``: start over at the end."""

    path: str = ""
    loop: bool = False


class _Source:
    """Images from OpenCV: ``read()`` → an RGB image or None at the end; ``period_s`` the time
    between two images at the source's own rate."""

    def __init__(
        self, capture: Any, cv2: Any, period_s: float, *, still: np.ndarray | None = None, loop: bool = False
    ) -> None:
        self.capture = capture
        self.cv2 = cv2
        self.period_s = period_s
        self.still = still
        self.loop = loop

    def read(self) -> np.ndarray | None:
        if self.still is not None:
            return self.still
        ok, bgr = self.capture.read()
        if not ok and self.loop:
            self.capture.set(self.cv2.CAP_PROP_POS_FRAMES, 0)
            ok, bgr = self.capture.read()
        if not ok or bgr is None:
            return None
        return self.cv2.cvtColor(bgr, self.cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        if self.capture is not None:
            self.capture.release()
            self.capture = None


class _CameraSensor(Sensor):
    """What ``webcam`` and ``video`` share: the estimator, the placement, the two paths."""

    sensor_type = "webcam"
    max_bodies = 1  # MediaPipe Pose follows one person

    #: Tests and benchmarks set this to a callable that makes the estimator (default MediaPipe).
    estimator_factory: Callable[[], Estimator] | None = None

    _source: _Source | None = None
    _estimator: Any = None
    _stop: threading.Event | None = None
    _threads: tuple[threading.Thread, ...] = ()
    dropped = 0  # images the reader replaced before inference took them (real clock)
    timings: list[tuple[float, float, float]]
    inferred = 0

    def _open_source(self) -> _Source:
        raise NotImplementedError

    def _intrinsics(self, size: tuple[int, int]) -> Intrinsics:
        o = self.options
        if o.intrinsics:
            return Intrinsics.read(o.intrinsics).scaled_to(*size)
        return Intrinsics.from_hfov(size[0], size[1], o.hfov_deg)

    def _make_estimator(self) -> Estimator:
        if self.estimator_factory is not None:
            return self.estimator_factory()
        return MediaPipePose(f"sensor {self.name}", video=True, min_confidence=self.options.min_confidence)

    def _frames(self, clock: Clock) -> Iterator[BodyFrame]:
        source = self._source = self._open_source()
        first = source.read()
        if first is None:
            raise SensorUnavailable(f"sensor {self.name}: no image could be read")
        size = (int(first.shape[1]), int(first.shape[0]))
        estimator = self._estimator = self._make_estimator()
        o = self.options
        skeletons = Skeletons(Placement(o.person_height_m, o.camera_height_m, o.tilt_deg), self._intrinsics(size))
        start = clock.now()
        yield BodyFrame.empty(start, stamp=start)  # the camera is open: the client registers at once
        if isinstance(clock, VirtualClock):
            yield from self._every_image(source, first, estimator, skeletons, start)
        else:
            yield from self._live(source, first, estimator, skeletons, clock)

    def _every_image(
        self, source: _Source, first: np.ndarray, estimator: Estimator, skeletons: Skeletons, start: float
    ) -> Iterator[BodyFrame]:
        """Every image in turn, at the source's rate in capture time (``--fast``)."""
        image: np.ndarray | None = first
        k = 0
        while image is not None:
            t = start + k * source.period_s
            self.inferred += 1
            yield skeletons.frame(estimator(image), t, t, (image.shape[1], image.shape[0]))
            k += 1
            image = source.read()

    def _live(
        self, source: _Source, first: np.ndarray, estimator: Estimator, skeletons: Skeletons, clock: Clock
    ) -> Iterator[BodyFrame]:
        """A reader thread keeps the newest image; an inference thread turns it into a frame."""
        stop = self._stop = threading.Event()
        self.timings = []
        latest: list[tuple[np.ndarray, float] | None] = [None]
        fresh = threading.Condition()
        out: queue.Queue[BodyFrame | BaseException | None] = queue.Queue(maxsize=64)
        paced = not self._camera  # a camera delivers at its own rate; a file is paced here
        period = source.period_s

        def reader() -> None:
            try:
                image: np.ndarray | None = first
                t0 = clock.now()
                k = 0
                while image is not None and not stop.is_set():
                    if paced:
                        clock.sleep_until(t0 + k * period)
                    stamp = clock.now()
                    with fresh:
                        if latest[0] is not None:
                            self.dropped += 1
                        latest[0] = (image, stamp)
                        fresh.notify()
                    k += 1
                    image = source.read()
            except BaseException as e:  # noqa: BLE001 - handed to the consumer, raised there
                out.put(e)
            finally:
                with fresh:
                    stop.set()
                    fresh.notify()

        def infer() -> None:
            try:
                while True:
                    with fresh:
                        while latest[0] is None and not stop.is_set():
                            fresh.wait(0.5)
                        item, latest[0] = latest[0], None
                    if item is None:
                        break
                    image, stamp = item
                    taken = clock.now()
                    found = estimator(image)
                    inferred = clock.now()
                    frame = skeletons.frame(found, stamp, stamp, (image.shape[1], image.shape[0]))
                    self.inferred += 1
                    # (capture, taken by the worker, inference done): what the benchmark splits
                    # a frame's latency into.
                    self.timings.append((stamp, taken, inferred))
                    out.put(frame)
            except BaseException as e:  # noqa: BLE001
                out.put(e)
            finally:
                out.put(None)

        self._threads = (
            threading.Thread(target=reader, name=f"kuatro-{self.name}-read", daemon=True),
            threading.Thread(target=infer, name=f"kuatro-{self.name}-pose", daemon=True),
        )
        for thread in self._threads:
            thread.start()
        last_t = -math.inf
        while True:
            item = out.get()
            if item is None:
                return
            if isinstance(item, BaseException):
                raise item
            if item.t >= last_t:  # capture order is inference order: one inference thread
                last_t = item.t
                yield item

    _camera = False

    def close(self) -> None:
        if self._stop is not None:
            self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._threads = ()
        if self._source is not None:
            self._source.close()
            self._source = None
        estimator, self._estimator = self._estimator, None
        if estimator is not None and hasattr(estimator, "close"):
            estimator.close()


class WebcamSensor(_CameraSensor):
    """A camera by index through OpenCV (``--sensor webcam:device=1``)."""

    name = "webcam"
    description = "a webcam through OpenCV, pose from MediaPipe (pip install 'kuatro[webcam]')"
    Options = CameraOptions
    realtime_only = True
    _camera = True

    def __init__(
        self, argument: str | None = None, options: Any = None, *, client_id: str | None = None, seed: int = 0
    ) -> None:
        super().__init__(argument, options, client_id=client_id, seed=seed)
        if client_id is None:  # several cameras on one machine are told apart: webcam0, webcam1, ...
            self.client_id = f"webcam{self.options.device}"

    def _open_source(self) -> _Source:
        cv2 = load_cv2(f"sensor {self.name}")
        o = self.options
        self._make_estimator_check()
        capture = cv2.VideoCapture(o.device)
        if not capture.isOpened():
            capture.release()
            raise SensorUnavailable(f"webcam: no camera at device {o.device}")
        for prop, value in (
            (cv2.CAP_PROP_FRAME_WIDTH, o.width),
            (cv2.CAP_PROP_FRAME_HEIGHT, o.height),
            (cv2.CAP_PROP_FPS, o.fps),
        ):
            if value:
                capture.set(prop, value)
        fps = o.fps or capture.get(cv2.CAP_PROP_FPS) or 30.0
        return _Source(capture, cv2, 1.0 / fps)

    def _make_estimator_check(self) -> None:
        """Say that MediaPipe is missing before the camera is opened."""
        if self.estimator_factory is None and importlib.util.find_spec("mediapipe") is None:
            MediaPipePose(f"sensor {self.name}")


class VideoSensor(_CameraSensor):
    """A video file or a still image as if it were a camera (``--sensor video:PATH``)."""

    name = "video"
    description = "a video file or still image as a camera, pose from MediaPipe (pip install 'kuatro[webcam]')"
    Options = VideoOptions

    def __init__(
        self, argument: str | None = None, options: Any = None, *, client_id: str | None = None, seed: int = 0
    ) -> None:
        super().__init__(argument, options, client_id=client_id, seed=seed)
        if not self.options.path:
            raise ConfigError("sensor video needs a file: --sensor video:PATH (a video or a still image)")
        self.path = Path(self.options.path)
        if not self.path.is_file():
            raise ConfigError(f"sensor video: {self.path}: no such file")
        if client_id is None:
            self.client_id = self.path.stem.split(".")[0] or "video"

    def _parse_argument(self, argument: str | None) -> dict[str, Any]:
        """``PATH[,key=value...]``: the path runs up to the first ``,KEY=`` naming an option."""
        if not argument:
            return {}
        keys = {f.name for f in dataclasses.fields(VideoOptions)} - {"path"}
        parts = argument.split(",")
        cut = len(parts)
        for i in range(1, len(parts)):
            if parts[i].partition("=")[0].strip() in keys and "=" in parts[i]:
                cut = i
                break
        out: dict[str, Any] = {"path": ",".join(parts[:cut])}
        out.update(parse_argument_options(",".join(parts[cut:])))
        return out

    def _open_source(self) -> _Source:
        cv2 = load_cv2(f"sensor {self.name}")
        o = self.options
        if self.estimator_factory is None and importlib.util.find_spec("mediapipe") is None:
            MediaPipePose(f"sensor {self.name}")
        if self.path.suffix.lower() in STILL_SUFFIXES:
            bgr = cv2.imread(str(self.path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise SensorUnavailable(f"sensor video: {self.path}: OpenCV cannot read this image")
            rgb = cv2.cvtColor(_resize(cv2, bgr, o.width, o.height), cv2.COLOR_BGR2RGB)
            return _Source(None, cv2, 1.0 / (o.fps or 30.0), still=rgb, loop=True)
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            capture.release()
            raise SensorUnavailable(f"sensor video: {self.path}: OpenCV cannot open this video")
        fps = o.fps or capture.get(cv2.CAP_PROP_FPS) or 30.0
        if not (math.isfinite(fps) and fps > 0):
            fps = 30.0
        return _Source(capture, cv2, 1.0 / fps, loop=o.loop)


def _resize(cv2: Any, bgr: np.ndarray, width: int, height: int) -> np.ndarray:
    if not width and not height:
        return bgr
    h, w = bgr.shape[:2]
    width = width or round(w * height / h)
    height = height or round(h * width / w)
    return cv2.resize(bgr, (int(width), int(height)), interpolation=cv2.INTER_AREA)


@hookimpl
def register_sensors(register: Any) -> None:
    register(WebcamSensor)
    register(VideoSensor)


__all__ = ["CameraOptions", "MediaPipePose", "Skeletons", "VideoOptions", "VideoSensor", "WebcamSensor", "load_cv2"]
