"""What a cue can do when its gesture fires, beyond ``play``.

```python
when(raise_both, hold("drone"))                    # sounds while the arms stay up
Section("II", loop("ostinato"), when(kick, stop("ostinato")))   # a loop through the section
when(fist, play("a"), fade("ostinato", 4.0), disable(brightness))
when(bow, every(3, play("cadence")), nth(1, play("first-time")))
when(turn, call(lambda s: play("high") if s.level > 0.8 else None))
```

- ``hold(phrase, ...)``: the phrase's notes start as ``play`` would start them, and each lasts
  until the gesture is released by the person who made it (at most ``max_s``): a drone, a swell.
  An endless note pattern plays on, event after event, until the release.
- ``loop(phrase, ...)``: the phrase (or a pattern, or chance material drawn afresh each time)
  again and again, from the firing (or, given to a ``Section`` directly, from the section's
  start) until the section ends, ``until=`` a gesture fires, or ``times=`` repeats are done.
- ``stop(name)``: the notes of that name (a loop, a hold, a play: their ``name=``, else their
  phrase's name) end now and their queued notes are dropped; ``fade(name, s)``: they fade out
  over ``s`` seconds (the velocities of the notes that start meanwhile fall to nothing), then stop.
- ``enable(mapping)``/``disable(mapping)``: switch a ``control(...)`` on or off (by the object,
  or by its name); a disabled mapping sends nothing.
- ``every(n, action)``: the action at every ``n``-th firing of the cue (n, 2n, ...);
  ``nth(k, action)``: at the ``k``-th firing only.
- ``call(f)``: the composer's own function, given a ``Moment`` (the firing's person, part,
  position, speed, the gesture's level, the section, the count of firings, and ``vars``, a
  dictionary kept through the performance). It may return an action (or a list of them) to do
  now. A plain function given to ``when`` is ``call(f)``. Checked when the script loads: ``f``
  must take the moment or nothing.

Every action is checked when the script is loaded; names (``stop``, ``fade``, ``enable``) are
checked against the piece when the ``Piece`` is made.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from kuatro.music.patterns import Pattern
from kuatro.music.phrase import Phrase
from kuatro.piece.controls import Control
from kuatro.piece.gestures import Fire, Gesture
from kuatro.piece.play import Play
from kuatro.piece.where import Where, caller

# What `from ... import *` gives: the names a composer uses, not this module's imports.
__all__ = [
    "Action",
    "Call",
    "Counted",
    "Fade",
    "Hold",
    "Loop",
    "Moment",
    "Runtime",
    "Stop",
    "Switch",
    "call",
    "disable",
    "enable",
    "every",
    "fade",
    "hold",
    "loop",
    "nth",
    "stop",
]

DEFAULT_HOLD_MAX_S = 600.0  # a held note that never hears its release still ends


class Runtime(Protocol):
    """What an action asks of the performance it runs in (``kuatro.piece.voices.Voices``)."""

    def play(self, fire: Fire, action: Play) -> None: ...
    def hold(self, fire: Fire, action: Hold) -> None: ...
    def loop(self, fire: Fire, action: Loop) -> None: ...
    def stop(self, name: str, fire: Fire) -> None: ...
    def fade(self, name: str, seconds: float, fire: Fire) -> None: ...
    def set_enabled(self, mapping: Control | str, on: bool, fire: Fire | None = None) -> None: ...
    def call(self, action: Call, fire: Fire) -> None: ...
    def count(self) -> int: ...


class Action:
    """Something a cue does when its gesture fires (``run``), with what the piece checks when
    it loads (``plays``, ``gestures``, ``names``) and what a new performance forgets (``reset``)."""

    where: Where

    def run(self, runtime: Runtime, fire: Fire) -> None:
        raise NotImplementedError

    def describe(self) -> str:
        """A few words for the display's list of cues."""
        return type(self).__name__.lower()

    def plays(self) -> list[Play]:
        """The plays inside (their phrases are checked against the piece's)."""
        return []

    def gestures(self) -> list[Gesture]:
        """Gestures this action watches itself (``loop(until=...)``)."""
        return []

    def names(self) -> list[str]:
        """The voices it names (``stop``/``fade``), checked against the piece's."""
        return []

    def mappings(self) -> list[Control | str]:
        """The mappings it switches, checked against the piece's."""
        return []

    def reset(self) -> None:
        """Forget counts (a new performance)."""


def as_action(value: Any, where: Where, what: str) -> Action | Play:
    """``value`` as an action: a ``Play`` or ``Action`` as is, a phrase name, a phrase, a note
    pattern or chance material as ``play(value)``, a function as ``call(f)``."""
    if isinstance(value, (Play, Action)):
        return value
    # A note pattern is callable (``pattern(rng)`` is its phrase): it is played, not called.
    if isinstance(value, (str, Phrase, Pattern)) or hasattr(value, "realise"):
        return Play(value, where=where)
    if callable(value):
        return Call(value, where=where)
    raise where.error(
        f"{what}: expected an action (play(...), hold(...), loop(...), stop(...), ...), a phrase name or a function, "
        f"got {value!r}"
    )


def _seconds(value: Any, what: str, where: Where, *, positive: bool = True) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value < 0
        or (positive and value == 0)
    ):
        raise where.error(f"{what} is a number of seconds{' above zero' if positive else ''}, got {value!r}")
    return float(value)


class Hold(Action):
    """Notes that last while the gesture is held (see the module docstring); ``play``'s options.
    An endless note pattern plays on (a bar a turn, as a loop) while the gesture is held."""

    # What a loop asks of its action, for a hold of an endless pattern (``CuePlayer.hold``).
    until: Gesture | None = None
    times: int | None = None
    gap_beats: float = 0.0

    def __init__(
        self, phrase: Any, *, max_s: float = DEFAULT_HOLD_MAX_S, where: Where | None = None, **options: Any
    ) -> None:
        self.where = where or caller()
        options.setdefault("quantise", None)  # a held sound starts with the movement, not on the grid
        self.play = Play(phrase, where=self.where, **options)
        self.max_s = _seconds(max_s, "hold(max_s=...)", self.where)

    @property
    def voice(self) -> str:
        return self.play.voice

    def run(self, runtime: Runtime, fire: Fire) -> None:
        runtime.hold(fire, self)

    def describe(self) -> str:
        return f"hold {self.voice}"

    def plays(self) -> list[Play]:
        return [self.play]


class Loop(Action):
    """A phrase repeated (see the module docstring); ``play``'s options. ``until``: a gesture
    that stops it; ``times``: how many times at most; ``gap_beats``: a rest between repeats."""

    def __init__(
        self,
        phrase: Any,
        *,
        until: Gesture | None = None,
        times: int | None = None,
        gap_beats: float = 0.0,
        where: Where | None = None,
        **options: Any,
    ) -> None:
        self.where = where or caller()
        self.play = Play(phrase, where=self.where, **options)
        if until is not None and not isinstance(until, Gesture):
            raise self.where.error(f"loop(until=...) takes a gesture, got {until!r}")
        if times is not None and (isinstance(times, bool) or not isinstance(times, int) or times < 1):
            raise self.where.error(f"loop(times=...) is a whole number, 1 or more, got {times!r}")
        if isinstance(gap_beats, bool) or not isinstance(gap_beats, (int, float)) or not (0 <= gap_beats < 1e6):
            raise self.where.error(f"loop(gap_beats=...) is beats, zero or more, got {gap_beats!r}")
        self.until, self.times, self.gap_beats = until, times, float(gap_beats)

    @property
    def voice(self) -> str:
        return self.play.voice

    def run(self, runtime: Runtime, fire: Fire) -> None:
        runtime.loop(fire, self)

    def describe(self) -> str:
        return f"loop {self.voice}"

    def plays(self) -> list[Play]:
        return [self.play]

    def gestures(self) -> list[Gesture]:
        return [self.until] if self.until is not None else []


class Stop(Action):
    def __init__(self, name: str, *, where: Where | None = None) -> None:
        self.where = where or caller()
        if not isinstance(name, str) or not name:
            raise self.where.error(f"stop() takes the name of a loop, a hold or a play, got {name!r}")
        self.name = name

    def run(self, runtime: Runtime, fire: Fire) -> None:
        runtime.stop(self.name, fire)

    def describe(self) -> str:
        return f"stop {self.name}"

    def names(self) -> list[str]:
        return [self.name]


class Fade(Action):
    def __init__(self, name: str, seconds: float, *, where: Where | None = None) -> None:
        self.where = where or caller()
        if not isinstance(name, str) or not name:
            raise self.where.error(f"fade() takes the name of a loop, a hold or a play, got {name!r}")
        self.name = name
        self.seconds = _seconds(seconds, "fade(name, seconds)", self.where)

    def run(self, runtime: Runtime, fire: Fire) -> None:
        runtime.fade(self.name, self.seconds, fire)

    def describe(self) -> str:
        return f"fade {self.name} {self.seconds:g} s"

    def names(self) -> list[str]:
        return [self.name]


class Switch(Action):
    """``enable(mapping)`` / ``disable(mapping)``."""

    def __init__(self, mapping: Control | str, on: bool, *, where: Where | None = None) -> None:
        self.where = where or caller()
        verb = "enable" if on else "disable"
        if not (isinstance(mapping, Control) or (isinstance(mapping, str) and mapping)):
            raise self.where.error(f"{verb}() takes a control(...) mapping or its name, got {mapping!r}")
        self.mapping, self.on = mapping, on

    def run(self, runtime: Runtime, fire: Fire) -> None:
        runtime.set_enabled(self.mapping, self.on, fire)

    def describe(self) -> str:
        name = self.mapping if isinstance(self.mapping, str) else self.mapping.name
        return f"{'enable' if self.on else 'disable'} {name}"

    def mappings(self) -> list[Control | str]:
        return [self.mapping]


class Counted(Action):
    """``every(n, action)`` (``nth=False``) or ``nth(k, action)`` (``nth=True``)."""

    def __init__(self, n: int, action: Any, *, nth: bool, where: Where | None = None) -> None:
        self.where = where or caller()
        verb = "nth" if nth else "every"
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise self.where.error(f"{verb}(n, action): n is a whole number, 1 or more, got {n!r}")
        self.n, self.nth = n, nth
        self.action = as_action(action, self.where, f"{verb}({n}, ...)")
        self.seen = 0

    def run(self, runtime: Runtime, fire: Fire) -> None:
        self.seen += 1
        if (self.seen == self.n) if self.nth else (self.seen % self.n == 0):
            self.action.run(runtime, fire)

    def reset(self) -> None:
        self.seen = 0
        self.action.reset()

    def describe(self) -> str:
        return f"{'nth' if self.nth else 'every'} {self.n}: {self.action.describe()}"

    def plays(self) -> list[Play]:
        return self.action.plays()

    def gestures(self) -> list[Gesture]:
        return self.action.gestures()

    def names(self) -> list[str]:
        return self.action.names() if isinstance(self.action, Action) else []

    def mappings(self) -> list[Control | str]:
        return self.action.mappings() if isinstance(self.action, Action) else []


@dataclass
class Moment:
    """What ``call(f)`` gives ``f``: the performance's state at a firing.

    ``person``: the user id of whoever made the gesture (None for ``who="all"`` or a timeout);
    ``part``: which part of an ``any_of`` fired; ``position`` (stage metres) and ``speed``
    (m/s) of the gesture's focus joint; ``level``: how far past its threshold the gesture is
    (1 at the threshold; 1 for gestures without a measure); ``count``: how many times this cue
    has fired, this one included; ``vars``: a dictionary kept through the performance, for the
    composer's own variables."""

    t: float
    section: str
    gesture: str
    person: int | None
    part: str | None
    position: tuple[float, float, float] | None
    speed: float
    level: float
    count: int
    by_hand: bool = False
    vars: dict[str, Any] = field(default_factory=dict)


class Call(Action):
    """The composer's function, given a ``Moment`` (or nothing, if it takes nothing)."""

    def __init__(self, f: Callable[..., Any], *, where: Where | None = None) -> None:
        self.where = where or caller()
        if not callable(f):
            raise self.where.error(f"call() takes a function, got {f!r}")
        self.f = f
        self.takes_moment = _takes_moment(f, self.where)
        self.label = getattr(f, "__name__", "function")

    def run(self, runtime: Runtime, fire: Fire) -> None:
        runtime.call(self, fire)

    def describe(self) -> str:
        return f"{self.label}()"


def _takes_moment(f: Callable[..., Any], where: Where) -> bool:
    """Whether ``f`` takes the moment (one argument) or nothing; anything else is refused now."""
    try:
        signature = inspect.signature(f)
    except (TypeError, ValueError):
        return True  # a builtin without a signature: give it the moment
    for args, takes in (((object(),), True), ((), False)):
        try:
            signature.bind(*args)
            return takes
        except TypeError:
            continue
    name = getattr(f, "__name__", repr(f))
    raise where.error(
        f"call({name}): the function must take one argument (the moment: person, level, section, ...) or none, it "
        f"takes {signature}"
    )


def hold(phrase: Any, *, max_s: float = DEFAULT_HOLD_MAX_S, **play_options: Any) -> Hold:
    """Notes held while the gesture is (``Hold``); ``play_options`` are ``play``'s."""
    return Hold(phrase, max_s=max_s, where=caller(), **play_options)


def loop(
    phrase: Any, *, until: Gesture | None = None, times: int | None = None, gap_beats: float = 0.0, **play_options: Any
) -> Loop:
    """A phrase repeated through the section, until a gesture or ``times`` (``Loop``);
    ``play_options`` are ``play``'s."""
    return Loop(phrase, until=until, times=times, gap_beats=gap_beats, where=caller(), **play_options)


def stop(name: str) -> Stop:
    """End the notes called ``name`` now (a loop, a hold, a play)."""
    return Stop(name, where=caller())


def fade(name: str, seconds: float) -> Fade:
    """Fade the notes called ``name`` out over ``seconds``, then stop them."""
    return Fade(name, seconds, where=caller())


def enable(mapping: Control | str) -> Switch:
    """Switch a mapping on (it sends again)."""
    return Switch(mapping, True, where=caller())


def disable(mapping: Control | str) -> Switch:
    """Switch a mapping off (it sends nothing until enabled)."""
    return Switch(mapping, False, where=caller())


def every(n: int, action: Any) -> Counted:
    """``action`` at every ``n``-th firing of the cue."""
    return Counted(n, action, nth=False, where=caller())


def nth(k: int, action: Any) -> Counted:
    """``action`` at the ``k``-th firing of the cue only."""
    return Counted(k, action, nth=True, where=caller())


def call(f: Callable[..., Any]) -> Call:
    """The composer's own function, given the ``Moment`` of the firing."""
    return Call(f, where=caller())


def actions_in(items: Sequence[Any]) -> list[Any]:
    """Every action of ``items`` and inside them (``every``/``nth`` wrap one)."""
    out: list[Any] = []
    for a in items:
        out.append(a)
        if isinstance(a, Counted):
            out.extend(actions_in([a.action]))
    return out
