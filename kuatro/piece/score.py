"""The shape of a piece: sections in order, each with its cues (gesture → phrase), and the
transitions that the dancer drives.

```python
piece = Piece(
    title="Study",
    phrases={"call": phrase("G3 B3 D4")},
    sections=[
        Section("one", when(left_hand_rises, play("call")), until=Transition(both_hands_up, after_s=10)),
        Section("two", when(head_bows, play("call", transpose=7)), until=Transition(timeout_s=30)),
    ],
)
```
Everything is checked when the script is loaded; a mistake is a ``PieceError`` naming the line
of the script where it was written.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .gestures import Gesture
from .where import Where, caller, did_you_mean

#: Dynamics from movement: a gesture's speed (m/s) from ``slow`` to ``fast`` maps to MIDI
#: velocity from ``soft`` to ``loud`` (clamped).
DEFAULT_DYNAMICS = (0.2, 2.5, 40, 110)


class Play:
    """Play a phrase when a cue fires: by name (from ``Piece.phrases``) or a phrase object.

    ``velocity``: a number fixes the loudness; ``None`` takes it from the movement (the speed
    of the gesture's joint, through ``dynamics``). ``quantise`` (beats) starts the phrase on
    the musical grid (None: the piece's default). ``channel`` and ``transpose`` as in MIDI.
    """

    def __init__(
        self,
        phrase: Any,
        *,
        velocity: int | None = None,
        dynamics: tuple[float, float, int, int] = DEFAULT_DYNAMICS,
        channel: int | None = None,
        transpose: int = 0,
        quantise: float | None = None,
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        if phrase is None or (isinstance(phrase, str) and not phrase):
            raise self.where.error("play() needs a phrase (a name from the piece's phrases, or a phrase)")
        self.phrase = phrase
        if velocity is not None and not (isinstance(velocity, int) and 1 <= velocity <= 127):
            raise self.where.error(f"velocity is a whole number 1..127, got {velocity!r}")
        self.velocity = velocity
        try:
            slow, fast, soft, loud = (float(dynamics[0]), float(dynamics[1]), int(dynamics[2]), int(dynamics[3]))
        except (TypeError, ValueError, IndexError):
            raise self.where.error(f"dynamics is (slow_m_s, fast_m_s, soft, loud), got {dynamics!r}") from None
        if not (0 <= slow < fast and 1 <= soft <= loud <= 127):
            raise self.where.error(f"dynamics needs 0 <= slow < fast and 1 <= soft <= loud <= 127, got {dynamics!r}")
        self.dynamics = (slow, fast, soft, loud)
        if channel is not None and not (isinstance(channel, int) and 0 <= channel <= 15):
            raise self.where.error(f"channel is 0..15, got {channel!r}")
        self.channel = channel
        if not isinstance(transpose, int) or abs(transpose) > 48:
            raise self.where.error(f"transpose is a whole number of semitones (within ±48), got {transpose!r}")
        self.transpose = transpose
        if quantise is not None and not (isinstance(quantise, (int, float)) and quantise >= 0):
            raise self.where.error(f"quantise is a number of beats (0 for none), got {quantise!r}")
        self.quantise = None if quantise is None else float(quantise)

    @property
    def phrase_name(self) -> str:
        if isinstance(self.phrase, str):
            return self.phrase
        return str(getattr(self.phrase, "name", "") or type(self.phrase).__name__)

    def velocity_for(self, speed_m_s: float) -> int:
        """The MIDI velocity for a gesture of this speed."""
        if self.velocity is not None:
            return self.velocity
        slow, fast, soft, loud = self.dynamics
        x = 0.0 if not math.isfinite(speed_m_s) else min(1.0, max(0.0, (speed_m_s - slow) / (fast - slow)))
        return int(round(soft + x * (loud - soft)))


@dataclass(frozen=True, eq=False)
class Cue:
    """When ``gesture`` fires, do ``actions`` (each a ``Play``)."""

    gesture: Gesture
    actions: tuple[Play, ...]
    where: Where


class Transition:
    """How a section ends: when the dancer makes ``gesture`` (not before ``after_s`` seconds in
    the section), or at ``timeout_s`` whatever happens. ``to`` names the next section (default:
    the one that follows; after the last, the end of the piece). ``play`` sounds a phrase as the
    transition happens."""

    def __init__(
        self,
        gesture: Gesture | None = None,
        *,
        after_s: float = 0.0,
        timeout_s: float | None = None,
        to: str | None = None,
        play: Play | str | None = None,
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        if gesture is not None and not isinstance(gesture, Gesture):
            raise self.where.error(f"a transition is driven by a gesture, got {gesture!r}")
        if gesture is None and timeout_s is None:
            raise self.where.error("a transition needs a gesture or a timeout_s (or both)")
        if not (isinstance(after_s, (int, float)) and after_s >= 0):
            raise self.where.error(f"after_s is seconds, zero or more, got {after_s!r}")
        if timeout_s is not None and not (isinstance(timeout_s, (int, float)) and timeout_s > 0 and timeout_s >= after_s):
            raise self.where.error(f"timeout_s is seconds, more than zero and not before after_s, got {timeout_s!r}")
        self.gesture = gesture
        self.after_s = float(after_s)
        self.timeout_s = None if timeout_s is None else float(timeout_s)
        self.to = to
        self.play = Play(play, where=self.where) if isinstance(play, str) else play


class Section:
    """One section of a piece: a name, its cues, and how it ends (``until``: a ``Transition``,
    or a gesture as shorthand for ``Transition(gesture)``; ``None``: the piece's last section
    ends when the choreography or ``--duration`` does). ``tempo`` (beats per minute) overrides
    the piece's."""

    def __init__(
        self,
        name: str,
        *cues: Cue,
        until: Transition | Gesture | None = None,
        tempo: float | None = None,
        notes: str = "",
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        if not isinstance(name, str) or not name:
            raise self.where.error(f"a section's name is non-empty text, got {name!r}")
        for c in cues:
            if not isinstance(c, Cue):
                raise self.where.error(f"section {name!r}: expected cues made with when(gesture, play(...)), got {c!r}")
        self.name = name
        self.cues = tuple(cues)
        if isinstance(until, Gesture):
            until = Transition(until, where=self.where)
        if until is not None and not isinstance(until, Transition):
            raise self.where.error(f"section {name!r}: until= takes a Transition or a gesture, got {until!r}")
        self.until = until
        if tempo is not None and not (isinstance(tempo, (int, float)) and 10 <= tempo <= 400):
            raise self.where.error(f"section {name!r}: tempo is beats per minute (10..400), got {tempo!r}")
        self.tempo = None if tempo is None else float(tempo)
        self.notes = notes

    def gestures(self) -> list[Gesture]:
        """The top-level gestures of this section: its cues' and its transition's, once each."""
        out: list[Gesture] = []
        for g in [c.gesture for c in self.cues] + ([self.until.gesture] if self.until and self.until.gesture else []):
            if all(g is not o for o in out):
                out.append(g)
        return out

    def plays(self) -> list[Play]:
        out = [a for c in self.cues for a in c.actions]
        if self.until is not None and self.until.play is not None:
            out.append(self.until.play)
        return out

    def __repr__(self) -> str:
        return f"<Section {self.name!r}: {len(self.cues)} cues>"


def when(gesture: Gesture, *actions: Play | str) -> Cue:
    """A cue: when ``gesture`` fires, play each action (a ``Play``, or a phrase name)."""
    where = caller()
    if not isinstance(gesture, Gesture):
        raise where.error(f"when() takes a gesture first, got {gesture!r}")
    if not actions:
        raise where.error(f"when({gesture.name!r}) has nothing to play")
    plays = []
    for a in actions:
        if isinstance(a, str):
            a = Play(a, where=where)
        if not isinstance(a, Play):
            raise where.error(f"when({gesture.name!r}): expected play(...) or a phrase name, got {a!r}")
        plays.append(a)
    return Cue(gesture, tuple(plays), where)


def play(phrase: Any, **kw: Any) -> Play:
    """``Play(phrase, ...)``, as a verb in a cue."""
    return Play(phrase, where=caller(), **kw)


class Piece:
    """A piece: its title, its phrases by name, its sections in order, the tempo (beats per
    minute), the default quantisation of phrase starts (beats), the MIDI ``program`` (General
    MIDI, 0-based; None sends none), and the choreography that the simulated dancer performs."""

    def __init__(
        self,
        title: str,
        sections: Sequence[Section],
        *,
        phrases: Mapping[str, Any] | None = None,
        choreography: Any = None,
        tempo: float = 60.0,
        quantise: float = 0.0,
        program: int | None = None,
        composer: str = "",
        description: str = "",
        tail_s: float = 4.0,
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        if not isinstance(title, str) or not title:
            raise self.where.error(f"a piece needs a title, got {title!r}")
        sections = list(sections)
        if not sections:
            raise self.where.error("a piece needs at least one section")
        for s in sections:
            if not isinstance(s, Section):
                raise self.where.error(f"sections= takes Section(...) objects, got {s!r}")
        names = [s.name for s in sections]
        for i, s in enumerate(sections):
            if s.name in names[:i]:
                raise s.where.error(f"section {s.name!r} appears twice")
        for s in sections:
            if s.until is not None and s.until.to is not None and s.until.to not in names:
                raise s.until.where.error(f"unknown section {s.until.to!r}{did_you_mean(s.until.to, names)}")
        self.phrases: dict[str, Any] = dict(phrases or {})
        for name in self.phrases:
            if not isinstance(name, str) or not name:
                raise self.where.error(f"phrase names are non-empty text, got {name!r}")
        for s in sections:
            for p in s.plays():
                if isinstance(p.phrase, str) and p.phrase not in self.phrases:
                    known = ", ".join(sorted(self.phrases)) or "none"
                    raise p.where.error(f"unknown phrase {p.phrase!r}{did_you_mean(p.phrase, list(self.phrases))} (phrases: {known})")
        if not (isinstance(tempo, (int, float)) and 10 <= tempo <= 400):
            raise self.where.error(f"tempo is beats per minute (10..400), got {tempo!r}")
        if not (isinstance(quantise, (int, float)) and quantise >= 0):
            raise self.where.error(f"quantise is a number of beats (0 for none), got {quantise!r}")
        if program is not None and not (isinstance(program, int) and 0 <= program <= 127):
            raise self.where.error(f"program is a General MIDI program number 0..127, got {program!r}")
        self.title = title
        self.sections = sections
        self.choreography = choreography
        self.tempo = float(tempo)
        self.quantise = float(quantise)
        self.program = program
        self.composer = composer
        self.description = description
        self.tail_s = float(tail_s)
        self.path: str | None = None  # set by the loader

    def section(self, name: str) -> Section:
        for s in self.sections:
            if s.name == name:
                return s
        raise KeyError(name)

    def next_section(self, current: Section) -> Section | None:
        """Where ``current``'s transition leads: its ``to``, else the following section, else
        None (the end)."""
        if current.until is not None and current.until.to is not None:
            return self.section(current.until.to)
        i = self.sections.index(current)
        return self.sections[i + 1] if i + 1 < len(self.sections) else None

    def resolve(self, p: Play) -> Any:
        """The phrase object a ``Play`` refers to."""
        return self.phrases[p.phrase] if isinstance(p.phrase, str) else p.phrase

    def __repr__(self) -> str:
        return f"<Piece {self.title!r}: {', '.join(s.name for s in self.sections)}>"
