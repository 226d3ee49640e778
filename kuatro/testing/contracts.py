"""Contract checks that a plugin's own tests call: ``check_view(MyView, options=...)``.

Each check drives the plugin the way Kuatro does and raises ``AssertionError`` naming the
promise that was broken. They need no hardware, network peers or files beyond what the
plugin's options name.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from kuatro.bodyframe import BodyFrame
from kuatro.calibration.base import Calibration, CalibrationResult, PointPairs
from kuatro.clock import VirtualClock
from kuatro.errors import CalibrationError, ConfigError, SensorUnavailable
from kuatro.scene import SceneFrame
from kuatro.sensor import Sensor
from kuatro.sound import ControlEvent, NoteEvent
from kuatro.testing.frames import FrameBuilder, standing_at
from kuatro.view import View
from kuatro.viewhost import Show, ViewHost
from kuatro.wire.protocol import check_body_frame

_UNKNOWN = "no_such_option_kuatro"


def _check_identity(cls: type, base: type, kind: str) -> None:
    assert isinstance(cls, type) and issubclass(cls, base), f"{cls!r} is not a {base.__name__} subclass"
    assert isinstance(cls.name, str) and cls.name and cls.name == cls.name.strip(), (
        f"{kind} {cls.__name__}: name must be set"
    )
    assert ":" not in cls.name and "," not in cls.name, (
        f"{kind} {cls.name}: ':' and ',' cannot be in a name used on the command line"
    )
    assert cls.description, f"{kind} {cls.name}: description is empty (`kuatro plugins` shows it)"
    assert dataclasses.is_dataclass(cls.Options), f"{kind} {cls.name}: Options must be a dataclass"


def _check_unknown_option(make: Any, kind: str, name: str) -> None:
    try:
        make({_UNKNOWN: 1})
    except ConfigError as e:
        assert _UNKNOWN in str(e), f"{kind} {name}: the error for an unknown option does not name it: {e}"
    else:
        raise AssertionError(f"{kind} {name}: an unknown option was accepted silently")


def _frozen(frame: SceneFrame) -> SceneFrame:
    """The frame with read-only arrays: views share frames, so none may write to them."""
    for a in (frame.user_ids, frame.positions, frame.confidence, frame.hands):
        a.setflags(write=False)
    return frame


class FrameWritten(AssertionError, ValueError):
    """A view wrote into a shared frame: a broken promise of the contract (an AssertionError),
    and still the ``ValueError`` numpy raised, for callers that caught that."""


def check_view(cls: type[View], argument: str | None = None, options: Mapping[str, Any] | None = None) -> View:
    """Host ``cls(argument, options)`` as ``kuatro server`` and ``kuatro perform`` do, strictly:
    open, two seconds of frames (people arriving and leaving, an empty stage), the piece's notes
    and controls when it ``accepts_sound``, a tick per frame, one close. Also: a well-formed
    class, unknown options named, and ``close()`` safe on a view that never opened. Returns the
    view after its run, for the caller's own checks of what it produced."""
    _check_identity(cls, View, "view")
    _check_unknown_option(lambda extra: cls(argument, {**(options or {}), **extra}), "view", cls.name)
    try:
        cls(argument, options).close()  # a host closes a view whose open failed
    except Exception as e:
        raise AssertionError(
            f"view {cls.name}: close() raised on a view that never opened ({type(e).__name__}: {e}); "
            "a host calls close() after a failed open(), so close() must not assume open() ran"
        ) from e

    view = cls(argument, options)
    clock = VirtualClock(0.0)
    show = Show(clock=clock)
    builder = FrameBuilder(noise_m=0.005, seed=1)
    frames = [*builder.scene(2.0, people=3), builder.frame(2.0), builder.frame(2.1, {7: (0.0, 0.0)})]
    with ViewHost([view], strict=True, show=show) as host:
        assert view.show is show, f"view {cls.name}: the host's show was not kept"
        for k, frame in enumerate(frames):
            clock.sleep_until(frame.t)
            try:
                host.update(_frozen(frame))
            except ValueError as e:
                if "read-only" not in str(e):
                    raise
                raise FrameWritten(
                    f"view {cls.name}: _update() wrote into the frame ({e}); frames are shared by every view: "
                    "copy what you change (frame.positions.copy())"
                ) from e
            if cls.accepts_sound and k % 10 == 0:
                where = None if k % 20 else (0.5, 1.2, -0.5)
                host.play(
                    NoteEvent(t=frame.t, pitch=48 + k % 24, velocity=90, duration_s=0.25, channel=k % 2, position=where)
                )
                host.play(ControlEvent(t=frame.t, value=64, control=7))
            host.tick(frame.t)
    return view


def check_sensor(
    cls: type[Sensor], argument: str | None = None, options: Mapping[str, Any] | None = None, *, seconds: float = 2.0
) -> list[Any]:
    """Run ``cls(argument, options)`` on a virtual clock for ``seconds`` of capture time: capture
    times never go back, everything it yields is finite and well-formed (its body frames pass the
    core's checks, their wire messages SPEC §2's), the same seed gives the same captures, and
    ``close()`` is safe before and after. A sensor whose hardware is missing must say so with
    ``SensorUnavailable`` (then only the class is checked). Returns the captures."""
    _check_identity(cls, Sensor, "sensor")
    _check_unknown_option(lambda extra: cls(argument, {**(options or {}), **extra}), "sensor", cls.name)
    cls(argument, options).close()

    def run(form: str = "captures") -> list[Any]:
        sensor = cls(argument, options, seed=3)
        out: list[Any] = []
        try:
            clock = VirtualClock(0.0)
            start = clock.now()
            for item in itertools.islice(getattr(sensor, form)(clock), 100_000):
                if item.t - start > seconds:
                    break
                out.append(item)
        finally:
            sensor.close()
        return out

    try:
        captures = run()
    except SensorUnavailable as e:
        assert str(e), f"sensor {cls.name}: SensorUnavailable must say what is missing"
        return []
    if cls.realtime_only:
        return captures
    assert captures, f"sensor {cls.name}: nothing captured in {seconds} s"
    times = np.array([c.t for c in captures])
    assert np.isfinite(times).all() and (np.diff(times) >= 0).all(), (
        f"sensor {cls.name}: capture times must be finite and never go back"
    )
    for capture in captures:
        _check_capture(cls.name, capture)
    again = run()
    assert [c.t for c in again] == [c.t for c in captures], f"sensor {cls.name}: the same seed gave other captures"
    frames = run("frames")
    assert frames, f"sensor {cls.name}: no body frame in {seconds} s"
    for frame in frames:
        _check_frame(cls.name, frame)
    assert np.all(np.diff([f.t for f in frames]) >= 0), f"sensor {cls.name}: frame times must never go back"
    return captures


def _check_frame(name: str, frame: Any) -> None:
    assert isinstance(frame, BodyFrame), (
        f"sensor {name}: _frames must yield kuatro.BodyFrame, got {type(frame).__name__}"
    )
    check_body_frame(frame)  # raises BadInput naming what is wrong, as the core would count it
    assert math.isfinite(frame.t) and math.isfinite(frame.timetag), (
        f"sensor {name}: a frame's t and stamp must be finite"
    )


def _check_capture(name: str, capture: Any) -> None:
    from kuatro.wire.protocol import parse_client_message

    for address, args in capture.messages:
        parse_client_message(address, tuple(args))  # raises BadInput naming what is wrong
    assert math.isfinite(capture.timetag), f"sensor {name}: a capture's timetag is not finite"


def _calibration_pairs(seed: int) -> tuple[PointPairs, np.ndarray]:
    """Two people walking about, seen by a sensor 75° round and 2 m away, 1 cm noise."""
    from kuatro.calibration.rigid import apply, rotation_y, to_matrix

    rng = np.random.default_rng(seed)
    truth = to_matrix(rotation_y(np.radians(75)), np.array([1.5, 0.2, -2.0]))
    frames = 90
    track = np.linspace(0, 1, frames)
    bodies = [standing_at(-1.0 + 2.0 * f, 2.0 + 0.8 * math.sin(5 * f)) for f in track]
    bodies += [standing_at(0.8 - 1.2 * f, 3.5 - f) for f in track]
    src = np.array(bodies)
    src[:, :, 1] += rng.normal(0, 0.05, (len(src), 1))  # crouching a little, so the fit sees height
    dst = apply(truth, src) + rng.normal(0, 0.01, src.shape)
    body, joint = np.divmod(np.arange(src.size // 3), src.shape[1])
    return PointPairs(src.reshape(-1, 3), dst.reshape(-1, 3), np.ones(src.size // 3), body / 30, joint, body), truth


def check_calibration(
    cls: type[Calibration],
    options: Mapping[str, Any] | None = None,
    *,
    max_rotation_deg: float = 1.0,
    max_translation_m: float = 0.02,
) -> CalibrationResult:
    """Fit ``cls(options)`` to pairs with a known rigid transform and 1 cm noise: the result is a
    finite 4×4 transform with ``[0, 0, 0, 1]`` below, within the given error of the truth, reports
    its residual and pairs as the base class promises, is the same for the same seed, and too
    few pairs is a ``CalibrationError``. Returns the result."""
    from kuatro.calibration.rigid import transform_error

    _check_identity(cls, Calibration, "calibration")
    _check_unknown_option(lambda extra: cls({**(options or {}), **extra}), "calibration", cls.name)
    pairs, truth = _calibration_pairs(seed=0)
    result = cls(options, seed=0).fit(pairs)
    m = np.asarray(result.matrix)
    assert m.shape == (4, 4) and np.isfinite(m).all(), f"calibration {cls.name}: the matrix must be a finite 4×4"
    assert np.allclose(m[3], [0, 0, 0, 1]), f"calibration {cls.name}: the matrix's last row must be 0 0 0 1"
    rot, trans = transform_error(m, truth, at=pairs.source.mean(axis=0))
    assert rot <= max_rotation_deg and trans <= max_translation_m, (
        f"calibration {cls.name}: {rot:.2f}° and {trans * 100:.1f} cm from the truth"
    )
    assert result.method == cls.name, f"calibration {cls.name}: result.method is {result.method!r}"
    assert 0 < result.pairs <= len(pairs), f"calibration {cls.name}: result.pairs must count the pairs used"
    assert math.isfinite(result.rms_m) and 0.0 <= result.rms_m < 0.1, f"calibration {cls.name}: rms_m {result.rms_m}"
    again = cls(options, seed=0).fit(pairs)
    assert np.allclose(again.matrix, result.matrix), f"calibration {cls.name}: the same seed gave another transform"
    few = PointPairs(
        *(
            np.asarray(getattr(pairs, f))[: cls.min_pairs - 1]
            for f in ("source", "target", "weight", "t", "joint", "body")
        )
    )
    try:
        cls(options, seed=0).fit(few)
    except CalibrationError:
        pass
    else:
        raise AssertionError(
            f"calibration {cls.name}: {len(few)} pairs (below min_pairs) did not raise CalibrationError"
        )
    return result
