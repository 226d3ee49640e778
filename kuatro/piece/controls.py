"""Continuous mappings: a source (``kuatro.piece.sources``) through a range, a curve and
smoothing to a destination — a MIDI control, pitch bend, aftertouch, the tempo, an OSC
``/kuatro/control`` value — or, with ``follow``, to a number a phrase reads as it starts (its
dynamics, its transposition).

```python
control(cc=74, source=distance(person(0), person(1)), range=(0.5, 3.0))
control(bend=2, source=height("HandRight", who=1), range=(0.8, 2.1), smooth_s=0.1)
control(tempo=(50, 90), source=quantity_of_motion(), range=(0.05, 0.8))
control(osc="reach", source=distance(joint("HandLeft"), joint("HandRight")), range=(0.2, 1.6))
play("theme", dynamics=follow(quantity_of_motion(), range=(0.05, 0.6), to=(0.5, 1.3)))
```

How a mapping turns a reading into a change (every frame, vectorised within the source):
``range`` (lo, hi) in the source's units → 0..1, clipped (``lo > hi`` inverts); then the
``curve`` (``"linear"``, ``"exponential"`` x², ``"logarithmic"`` √x, ``"s-curve"``, or a
positive exponent); then one-pole smoothing with time constant ``smooth_s`` seconds; then the
destination's scale. A change is sent only when the destination's value changes, and at most
``rate_hz`` times a second, so a CC stream stays within what a MIDI cable carries. While the
source cannot be read (the person is not seen) the last value holds and nothing is sent.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from kuatro.piece.gestures.motion import Motion
from kuatro.piece.sources import Source
from kuatro.piece.where import Where, caller
from kuatro.sound import ControlEvent

# What `from ... import *` gives: the names a composer uses, not this module's imports.
__all__ = ["CURVES", "Control", "Follow", "control", "follow", "shape"]

CURVES = ("linear", "exponential", "logarithmic", "s-curve")
DEFAULT_RATE_HZ = 30.0
TEMPO_STEP_BPM = 1.0  # a tempo mapping changes the tempo in whole beats per minute


def _number(value: Any, what: str, where: Where) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise where.error(f"{what} is a number, got {value!r}")
    return float(value)


def _pair(value: Any, what: str, where: Where) -> tuple[float, float]:
    if not (isinstance(value, (tuple, list)) and len(value) == 2):
        raise where.error(f"{what} is a pair (low, high), got {value!r}")
    lo, hi = (_number(v, what, where) for v in value)
    if lo == hi:
        raise where.error(f"{what}: low and high must differ, got {value!r}")
    return lo, hi


def _curve(curve: Any, where: Where) -> float | str:
    if isinstance(curve, str):
        if curve not in CURVES:
            from kuatro.piece.where import did_you_mean

            raise where.error(
                f"curve is one of {', '.join(CURVES)} or an exponent, got {curve!r}{did_you_mean(curve, CURVES)}"
            )
        return curve
    exponent = _number(curve, "curve", where)
    if exponent <= 0:
        raise where.error(f"a curve's exponent is positive, got {curve!r}")
    return exponent


def shape(x: np.ndarray | float, curve: float | str) -> np.ndarray:
    """The curve applied to ``x`` in 0..1 (vectorised)."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    if curve == "linear":
        return x
    if curve == "exponential":
        return x * x
    if curve == "logarithmic":
        return np.sqrt(x)
    if curve == "s-curve":
        return x * x * (3.0 - 2.0 * x)
    return x ** float(curve)


def _shape1(x: float, curve: float | str) -> float:
    """``shape`` of one number in 0..1, in plain floats: a frame reads one value per mapping."""
    if curve == "linear":
        return x
    if curve == "exponential":
        return x * x
    if curve == "logarithmic":
        return math.sqrt(x)
    if curve == "s-curve":
        return x * x * (3.0 - 2.0 * x)
    return x ** float(curve)


class Follow:
    """A source's value through ``range``, ``curve`` and smoothing, scaled to ``to`` (low,
    high): what ``play(dynamics=..., transpose=...)`` read when a phrase starts, and what a
    ``control`` sends. ``level`` is the 0..1 value before ``to``."""

    def __init__(
        self,
        source: Source,
        *,
        range: tuple[float, float] = (0.0, 1.0),
        to: tuple[float, float] = (0.0, 1.0),
        curve: float | str = "linear",
        smooth_s: float = 0.15,
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        if not isinstance(source, Source):
            hint = ' (call it: e.g. height("HandRight"))' if callable(source) else ""
            raise self.where.error(
                f"source= takes a source such as height(...), distance(...), speed(...), got {source!r}{hint}"
            )
        self.source = source
        self.range = _pair(range, "range", self.where)
        self.to = _pair(to, "to", self.where)
        self.curve = _curve(curve, self.where)
        self.smooth_s = _number(smooth_s, "smooth_s", self.where)
        if self.smooth_s < 0:
            raise self.where.error(f"smooth_s is seconds, zero or more, got {smooth_s!r}")
        self.reset()

    def reset(self) -> None:
        """Forget the smoothed value (a new performance)."""
        self.level = math.nan
        self.raw = math.nan
        self._step = -1

    def update(self, m: Motion) -> float:
        """Read the source at ``m`` (once per frame); the smoothed level 0..1, NaN until the
        source has been read once."""
        if self._step == m.step:
            return self.level
        self._step = m.step
        self.raw = self.source.value(m)
        if math.isnan(self.raw):
            return self.level  # not seen: hold
        lo, hi = self.range
        target = _shape1(min(1.0, max(0.0, (self.raw - lo) / (hi - lo))), self.curve)
        if math.isnan(self.level) or self.smooth_s == 0:
            self.level = target
        else:
            alpha = 1.0 - math.exp(-max(m.dt, 0.0) / self.smooth_s)
            self.level += alpha * (target - self.level)
        return self.level

    def value(self) -> float:
        """The current level scaled to ``to`` (NaN before the first reading)."""
        lo, hi = self.to
        return lo + (hi - lo) * self.level


def follow(
    source: Source,
    *,
    range: tuple[float, float] = (0.0, 1.0),
    to: tuple[float, float] = (0.0, 1.0),
    curve: float | str = "linear",
    smooth_s: float = 0.15,
) -> Follow:
    """``source`` through ``range``, ``curve`` and ``smooth_s``, scaled to ``to``: for a phrase's
    ``dynamics`` (a velocity scale) or ``transpose`` (semitones, rounded)."""
    return Follow(source, range=range, to=to, curve=curve, smooth_s=smooth_s, where=caller())


class Control:
    """A continuous mapping to one destination; see the module docstring. Exactly one of
    ``cc`` (a controller number 0..127), ``bend`` (pitch bend; the number is the synth's bend
    range in semitones, for the docs and the display: the full range is sent), ``aftertouch``
    (``True``), ``tempo`` ((low, high) beats per minute) or ``osc`` (a name: OSC only)."""

    def __init__(
        self,
        *,
        source: Source,
        cc: int | None = None,
        bend: float | None = None,
        aftertouch: bool = False,
        tempo: tuple[float, float] | None = None,
        osc: str | None = None,
        range: tuple[float, float] = (0.0, 1.0),
        curve: float | str = "linear",
        smooth_s: float = 0.15,
        rate_hz: float = DEFAULT_RATE_HZ,
        channel: int = 0,
        name: str | None = None,
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        chosen = [k for k, v in (("cc", cc), ("bend", bend), ("tempo", tempo), ("osc", osc)) if v is not None]
        if aftertouch:
            chosen.append("aftertouch")
        if len(chosen) != 1:
            raise self.where.error(
                "control() sends to exactly one of cc=, bend=, aftertouch=True, tempo=(low, high) or osc='name', got "
                f"{chosen or 'none'}"
            )
        self.kind = {"cc": "midi", "bend": "bend", "aftertouch": "aftertouch", "tempo": "tempo", "osc": "osc"}[
            chosen[0]
        ]
        if cc is not None and (isinstance(cc, bool) or not isinstance(cc, int) or not 0 <= cc <= 127):
            raise self.where.error(f"cc is a controller number 0..127, got {cc!r}")
        if bend is not None and not (_number(bend, "bend", self.where) > 0):
            raise self.where.error(f"bend is the synth's bend range in semitones (more than 0), got {bend!r}")
        if osc is not None and (not isinstance(osc, str) or not osc):
            raise self.where.error(f"osc= is the name /kuatro/control carries, got {osc!r}")
        to = (0.0, 1.0)
        if tempo is not None:
            to = _pair(tempo, "tempo", self.where)
            if not all(10 <= b <= 400 for b in to):
                raise self.where.error(f"tempo is (low, high) beats per minute within 10..400, got {tempo!r}")
        self.follow = Follow(source, range=range, to=to, curve=curve, smooth_s=smooth_s, where=self.where)
        self.cc, self.bend, self.osc = cc, bend, osc
        self.rate_hz = _number(rate_hz, "rate_hz", self.where)
        if not 0 < self.rate_hz <= 1000:
            raise self.where.error(f"rate_hz is changes per second (0 < rate ≤ 1000), got {rate_hz!r}")
        if isinstance(channel, bool) or not isinstance(channel, int) or not 0 <= channel <= 15:
            raise self.where.error(f"channel is 0..15, got {channel!r}")
        self.channel = channel
        default = {"midi": f"cc{cc}", "bend": "pitch-bend", "aftertouch": "aftertouch", "tempo": "tempo"}.get(
            self.kind, osc
        )
        self.name = name if name is not None else str(default)
        if not isinstance(self.name, str) or not self.name:
            raise self.where.error(f"a control's name is non-empty text, got {name!r}")
        self.reset()

    def reset(self) -> None:
        self.follow.reset()
        self._sent: int | float | None = None
        self._sent_t = -math.inf

    @property
    def last_value(self) -> float | None:
        """The value it last sent (its destination's units: a CC or bend value, beats per
        minute, an OSC level), None before the first."""
        return None if self._sent is None else float(self._sent)

    def _data(self, level: float) -> tuple[int, float]:
        """(MIDI data value, the level ControlEvent carries) for a level 0..1."""
        if self.kind == "bend":
            return round(-8192 + level * 16383), level
        if self.kind == "tempo":
            bpm = round(self.follow.value() / TEMPO_STEP_BPM) * TEMPO_STEP_BPM
            return round(bpm), bpm
        if self.kind == "osc":
            return round(level * 127), round(level, 4)  # OSC: changes of 1/10000 are changes
        return round(level * 127), level

    def step(self, m: Motion) -> ControlEvent | None:
        """The change to send at ``m``, or None (no change, too soon, or nothing read)."""
        level = self.follow.update(m)
        if math.isnan(level):
            return None
        value, sent_level = self._data(level)
        key = sent_level if self.kind == "osc" else value
        if key == self._sent or m.t - self._sent_t < 1.0 / self.rate_hz - 1e-9:
            return None
        self._sent, self._sent_t = key, m.t
        return ControlEvent(
            t=m.t,
            value=value,
            control=self.cc,
            channel=self.channel,
            name=self.name,
            kind=self.kind,
            level=float(sent_level),
        )

    def __repr__(self) -> str:
        return f"<Control {self.name!r} ← {self.follow.source.describe()} at {self.where}>"


def control(
    *,
    source: Source,
    cc: int | None = None,
    bend: float | None = None,
    aftertouch: bool = False,
    tempo: tuple[float, float] | None = None,
    osc: str | None = None,
    range: tuple[float, float] = (0.0, 1.0),
    curve: float | str = "linear",
    smooth_s: float = 0.15,
    rate_hz: float = DEFAULT_RATE_HZ,
    channel: int = 0,
    name: str | None = None,
) -> Control:
    """A continuous mapping from ``source`` to one destination (see ``Control``)."""
    return Control(
        source=source,
        cc=cc,
        bend=bend,
        aftertouch=aftertouch,
        tempo=tempo,
        osc=osc,
        range=range,
        curve=curve,
        smooth_s=smooth_s,
        rate_hz=rate_hz,
        channel=channel,
        name=name,
        where=caller(),
    )
