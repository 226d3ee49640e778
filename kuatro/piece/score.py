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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from kuatro.errors import PieceError
from kuatro.music.phrase import Phrase
from kuatro.piece.actions import Action, Loop, actions_in, as_action
from kuatro.piece.controls import Control, Follow
from kuatro.piece.gestures import Gesture
from kuatro.piece.material import Material
from kuatro.piece.people import unknown_people
from kuatro.piece.play import Play, _check_grid, endless, endless_error
from kuatro.piece.rehearsal import check_reach, plan
from kuatro.piece.where import Where, caller, did_you_mean

# What `from ... import *` gives: the names a composer uses, not this module's imports.
__all__ = ["Cue", "Piece", "Play", "Section", "Transition", "play", "score_warnings", "when"]


@dataclass(frozen=True, eq=False)
class Cue:
    """When ``gesture`` fires, do ``actions`` (each a ``Play`` or an ``actions.Action``)."""

    gesture: Gesture
    actions: tuple[Play | Action, ...]
    where: Where


class Transition:
    """How a section ends: when the dancer makes ``gesture`` (not before ``after_s`` seconds in
    the section), or at ``timeout_s`` whatever happens. ``to`` names the next section (default:
    the one that follows; after the last, the end of the piece). ``play`` sounds a phrase as the
    transition happens: given by name it plays as written (``dynamics=1.0``: a timeout or a
    stillness has no speed to take loudness from); ``play("name", dynamics=...)`` chooses."""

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
        if isinstance(after_s, bool) or not (isinstance(after_s, (int, float)) and after_s >= 0):
            raise self.where.error(f"after_s is seconds, zero or more, got {after_s!r}")
        if timeout_s is not None and not (
            not isinstance(timeout_s, bool)
            and isinstance(timeout_s, (int, float))
            and timeout_s > 0
            and timeout_s >= after_s
        ):
            raise self.where.error(f"timeout_s is seconds, more than zero and not before after_s, got {timeout_s!r}")
        self.gesture = gesture
        self.after_s = float(after_s)
        self.timeout_s = None if timeout_s is None else float(timeout_s)
        self.to = to
        if play is not None and not isinstance(play, (str, Play)):
            raise self.where.error(f"Transition(play=...) takes a phrase name or play(...), got {play!r}")
        self.play = Play(play, dynamics=1.0, where=self.where) if isinstance(play, str) else play


class Section:
    """One section of a piece: a name, its cues, and how it ends (``until``: a ``Transition``,
    or a gesture as shorthand for ``Transition(gesture)``; ``None``: the piece's last section
    ends when the choreography or ``--duration`` does). ``tempo`` (beats per minute) overrides
    the piece's. ``controls``: continuous mappings (``control(...)``) active in this section
    only. A ``loop(...)`` given among the cues runs from the section's start."""

    def __init__(
        self,
        name: str,
        *cues: Cue | Loop,
        until: Transition | Gesture | None = None,
        tempo: float | None = None,
        controls: Sequence[Control] = (),
        notes: str = "",
        where: Where | None = None,
    ) -> None:
        self.where = where or caller()
        self.controls = _controls(controls, self.where)
        if not isinstance(name, str) or not name:
            raise self.where.error(f"a section's name is non-empty text, got {name!r}")
        for c in cues:
            if not isinstance(c, (Cue, Loop)):
                raise self.where.error(
                    f"section {name!r}: expected cues made with when(gesture, play(...)) or a loop(...), got {c!r}"
                )
        self.name = name
        self.cues = tuple(c for c in cues if isinstance(c, Cue))
        #: Loops that run from the section's start.
        self.loops = tuple(c for c in cues if isinstance(c, Loop))
        if isinstance(until, Gesture):
            until = Transition(until, where=self.where)
        if until is not None and not isinstance(until, Transition):
            raise self.where.error(f"section {name!r}: until= takes a Transition or a gesture, got {until!r}")
        self.until = until
        if tempo is not None and (
            isinstance(tempo, bool) or not (isinstance(tempo, (int, float)) and 10 <= tempo <= 400)
        ):
            raise self.where.error(f"section {name!r}: tempo is beats per minute (10..400), got {tempo!r}")
        self.tempo = None if tempo is None else float(tempo)
        self.notes = notes

    def gestures(self) -> list[Gesture]:
        """The top-level gestures of this section: its cues', its transition's and those its
        actions watch (``loop(until=...)``), once each."""
        out: list[Gesture] = []
        watched = [g for a in self.actions() for g in a.gestures()]
        for g in (
            [c.gesture for c in self.cues]
            + ([self.until.gesture] if self.until and self.until.gesture else [])
            + watched
        ):
            if all(g is not o for o in out):
                out.append(g)
        return out

    def actions(self) -> list[Play | Action]:
        """Every action of the section: its loops, its cues' (and those inside ``every``/``nth``)."""
        return actions_in([*self.loops, *(a for c in self.cues for a in c.actions)])

    def plays(self) -> list[Play]:
        out: list[Play] = []
        for a in self.actions():
            out += [p for p in a.plays() if all(p is not o for o in out)]
        if self.until is not None and self.until.play is not None:
            out.append(self.until.play)
        return out

    def __repr__(self) -> str:
        return f"<Section {self.name!r}: {len(self.cues)} cues>"


def _controls(controls: Any, where: Where) -> tuple[Control, ...]:
    if isinstance(controls, Control):
        controls = (controls,)
    if not isinstance(controls, (list, tuple)):
        raise where.error(f"controls= takes a list of control(...) mappings, got {controls!r}")
    for c in controls:
        if not isinstance(c, Control):
            raise where.error(f"controls= takes control(...) mappings, got {c!r}")
    return tuple(controls)


def when(gesture: Gesture, *actions: Any) -> Cue:
    """A cue: when ``gesture`` fires, do each action in order: ``play``, ``hold``, ``loop``,
    ``stop``, ``fade``, ``enable``/``disable``, ``every``/``nth``, ``call`` (``actions``), a
    phrase name, a phrase, a note pattern or material (``play(...)`` of it) or the composer's
    own function (``call(f)``)."""
    where = caller()
    if not isinstance(gesture, Gesture):
        raise where.error(f"when() takes a gesture first, got {gesture!r}")
    if not actions:
        raise where.error(f"when({gesture.name!r}) has nothing to do")
    return Cue(gesture, tuple(as_action(a, where, f"when({gesture.name!r})") for a in actions), where)


def play(phrase: Any, **kw: Any) -> Play:
    """``Play(phrase, ...)``, as a verb in a cue; a note pattern that never ends is refused here
    (a cue plays its phrase to its end: ``events=``, ``loop`` or ``hold``)."""
    where = caller()
    if endless(phrase):
        raise endless_error(phrase, phrase, where)
    return Play(phrase, where=where, **kw)


class Piece:
    """A piece: its title, its phrases by name, its sections in order, the tempo (beats per
    minute) and metre (``beats_per_bar``), the default grid that phrases start on (``quantise``:
    ``"beat"``, ``"bar"``, beats, or None), the MIDI ``program`` (General MIDI, 0-based; None
    sends none) and ``programs`` per channel (``{1: 40}``: channel 1 is a violin), ``controls``
    active in every section, and the ``choreography`` the simulated dancers perform: one part,
    or a list of parts, one per dancer (dancer k is ``person(k)``, ``who=k``).

    When it is made the score is checked for sections that can never end or never be reached:
    ``warnings`` holds each as one line (the loader logs them)."""

    def __init__(
        self,
        title: str,
        sections: Sequence[Section],
        *,
        phrases: Mapping[str, Any] | None = None,
        choreography: Any = None,
        tempo: float = 60.0,
        beats_per_bar: float = 4.0,
        quantise: Any = None,
        program: int | None = None,
        programs: Mapping[int, int] | None = None,
        controls: Sequence[Control] = (),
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
        known = ", ".join(sorted(self.phrases)) or "none"

        def check_name(name: str, where: Where) -> None:
            if name not in self.phrases:
                raise where.error(f"unknown phrase {name!r}{did_you_mean(name, list(self.phrases))} (phrases: {known})")

        for value in self.phrases.values():
            if isinstance(value, Material):
                for name in value.names():
                    check_name(name, value.where)
            elif not (isinstance(value, Phrase) or callable(value)):
                raise self.where.error(f"phrases= maps names to phrases or material, got {value!r}")
        for s in sections:
            for p in s.plays():
                if isinstance(p.phrase, str):
                    check_name(p.phrase, p.where)
                elif isinstance(p.phrase, Material):
                    for name in p.phrase.names():
                        check_name(name, p.where)
                elif not (isinstance(p.phrase, Phrase) or callable(p.phrase)):
                    raise p.where.error(f"play() takes a phrase, a phrase name or material, got {p.phrase!r}")
                material = self.resolve(p)
                if isinstance(p.transpose, int):
                    shifts = [p.transpose]
                elif isinstance(p.transpose, Follow):
                    shifts = [round(v) for v in p.transpose.to]
                else:  # a pattern: the values it is known to give (one with chance: checked as drawn)
                    shifts = list(dict.fromkeys(p.known.get("transpose", [])))
                for shift in [x for x in shifts if x] if isinstance(material, Phrase) else []:
                    try:
                        material.transpose(shift)
                    except PieceError as e:
                        raise p.where.error(str(e)) from None
        _check_bounded(sections, self.resolve)
        if not (isinstance(tempo, (int, float)) and 10 <= tempo <= 400):
            raise self.where.error(f"tempo is beats per minute (10..400), got {tempo!r}")
        _check_grid(quantise, self.where)
        if not (isinstance(beats_per_bar, (int, float)) and beats_per_bar > 0):
            raise self.where.error(f"beats_per_bar is a positive number, got {beats_per_bar!r}")
        if program is not None and (
            isinstance(program, bool) or not (isinstance(program, int) and 0 <= program <= 127)
        ):
            raise self.where.error(f"program is a General MIDI program number 0..127, got {program!r}")
        self.programs: dict[int, int] = {}
        for ch, prog in dict(programs or {}).items():
            if not (isinstance(ch, int) and 0 <= ch <= 15 and isinstance(prog, int) and 0 <= prog <= 127):
                raise self.where.error(f"programs= maps a channel 0..15 to a program 0..127, got {ch!r}: {prog!r}")
            self.programs[ch] = prog
        self.controls = _controls(controls, self.where)
        _check_actions(sections, self.controls)
        self.choreographies = _parts(choreography, self.where)
        #: The parts as written, moves still timed ``in_section``: the simulation places them
        #: when the performance really reaches their section (``kuatro.sim.follow``), while
        #: ``choreographies`` holds them placed at the planned starts.
        self.written_choreographies = list(self.choreographies)
        check_reach(self.choreographies, self.where)
        self.title = title
        self.sections = sections
        self.choreography = self.choreographies[0] if len(self.choreographies) == 1 else (self.choreographies or None)
        self.warnings = score_warnings(sections, self.next_section)
        #: True when some move is timed ``in_section``: the performance then compares its plan.
        self.plans_sections = any(getattr(c, "pending", ()) for c in self.choreographies)
        #: When the last section is planned to end (seconds; None when the plan cannot say).
        self.planned_end_s: float | None = None
        if self.choreographies:
            the_plan = plan(sections, self.next_section, self.choreographies, self.where)
            self.planned_starts = the_plan.starts
            self.planned_end_s = the_plan.end_s
            self.choreographies = [
                c.resolved(self.planned_starts) if hasattr(c, "resolved") else c for c in self.choreographies
            ]
            if len(self.choreographies) == 1:
                self.choreography = self.choreographies[0]
            else:
                self.choreography = list(self.choreographies)
            self.warnings += unknown_people([sections, self.controls], len(self.choreographies))
        else:
            self.planned_starts = {}
            self.planned_end_s = plan(sections, self.next_section, [], self.where).end_s
        self.tempo = float(tempo)
        self.quantise = quantise
        self.beats_per_bar = float(beats_per_bar)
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

    def find_section(self, spec: str, what: str = "--from-section") -> Section:
        """The section ``spec`` names: its full name, its number from 1 (``"2"``), or the
        numeral its name begins with (``"II"`` for ``"II. Memory"``), case aside.

        :raises PieceError: no section, or more than one, answers to ``spec``.
        """
        names = [s.name for s in self.sections]
        text = str(spec).strip()
        if text in names:
            return self.section(text)
        if text.isdigit() and 1 <= int(text) <= len(self.sections):
            return self.sections[int(text) - 1]
        lead = [s for s in self.sections if _leading_word(s.name).lower() == text.lower().rstrip(".")]
        if len(lead) == 1:
            return lead[0]
        listed = ", ".join(f"{k + 1}: {n}" for k, n in enumerate(names))
        raise PieceError(f"{what} {spec!r}: no such section{did_you_mean(text, names)} (sections: {listed})")

    def next_section(self, current: Section) -> Section | None:
        """Where ``current``'s transition leads: its ``to``, else the following section, else
        None (the end)."""
        if current.until is not None and current.until.to is not None:
            return self.section(current.until.to)
        i = self.sections.index(current)
        return self.sections[i + 1] if i + 1 < len(self.sections) else None

    def all_controls(self) -> list[Control]:
        """Every continuous mapping of the piece, once each."""
        out = list(self.controls)
        for s in self.sections:
            out += [c for c in s.controls if all(c is not o for o in out)]
        return out

    def followers(self) -> list[Follow]:
        """Every ``follow`` a play reads, once each."""
        out: list[Follow] = []
        for s in self.sections:
            for p in s.plays():
                out += [f for f in p.followers() if all(f is not o for o in out)]
        return out

    @property
    def planned_length_s(self) -> float | None:
        """How long the piece is planned to last: the end of its sections' plan when moves are
        timed in its sections, else the end of its choreography (what the dancers do), else the
        sections' own timeouts; None when none says (the sections loop, or wait for a gesture)."""
        if self.plans_sections and self.planned_end_s is not None:
            return self.planned_end_s
        if self.choreographies and self.end_s > 0:
            return self.end_s
        return self.planned_end_s or None

    @property
    def end_s(self) -> float:
        """When the last part of the choreography ends (0 without one)."""
        return max((c.end_s for c in self.choreographies), default=0.0)

    def gestures(self) -> list[Gesture]:
        """Every top-level gesture of every section, once each."""
        out: list[Gesture] = []
        for s in self.sections:
            out.extend(g for g in s.gestures() if all(g is not o for o in out))
        return out

    def materials(self) -> list[Material]:
        out = [v for v in self.phrases.values() if isinstance(v, Material)]
        out += [p.phrase for s in self.sections for p in s.plays() if isinstance(p.phrase, Material)]
        return out

    def reset(self) -> None:
        """Forget the state of every gesture and every chance operation: a new performance."""
        for g in self.gestures():
            g.clear()
        for m in self.materials():
            m.reset()
        for c in self.all_controls():
            c.reset()
        for f in self.followers():
            f.reset()
        for s in self.sections:
            for a in s.actions():
                a.reset()

    def resolve(self, p: Play) -> Any:
        """The phrase object a ``Play`` refers to."""
        return self.phrases[p.phrase] if isinstance(p.phrase, str) else p.phrase

    def __repr__(self) -> str:
        return f"<Piece {self.title!r}: {', '.join(s.name for s in self.sections)}>"


def _leading_word(name: str) -> str:
    """The first word of a section's name without its full stop (``"II"`` of ``"II. Memory"``)."""
    first = name.split()[0] if name.split() else name
    return first.rstrip(".")


def _check_bounded(sections: Sequence[Section], resolve: Any) -> None:
    """A play that sounds its phrase once (a cue's, a transition's) cannot play a note pattern
    that never ends; a ``loop`` or a ``hold`` can (it plays on until stopped or released)."""
    for s in sections:
        once = [a for a in s.actions() if isinstance(a, Play)]
        if s.until is not None and s.until.play is not None:
            once.append(s.until.play)
        for p in once:
            if endless(resolve(p)):
                raise endless_error(p.phrase, resolve(p), p.where)


def _check_actions(sections: Sequence[Section], piece_controls: Sequence[Control]) -> None:
    """What ``stop``/``fade`` name must be a voice of the piece (a loop's, a hold's or a play's
    name), and what ``enable``/``disable`` switch must be one of its mappings."""
    voices = sorted({str(getattr(a, "voice", "")) for s in sections for a in s.actions()} - {""})
    controls = list(piece_controls) + [c for s in sections for c in s.controls]
    names = sorted({c.name for c in controls})
    for s in sections:
        for a in s.actions():
            if not isinstance(a, Action):
                continue
            for name in a.names():
                if name not in voices:
                    raise a.where.error(
                        f"no loop, hold or play is called {name!r}{did_you_mean(name, voices)} (names: "
                        f"{', '.join(voices) or 'none'})"
                    )
            for m in a.mappings():
                if isinstance(m, str) and m not in names:
                    raise a.where.error(
                        f"no mapping is called {m!r}{did_you_mean(m, names)} (mappings: {', '.join(names) or 'none'})"
                    )
                if isinstance(m, Control) and all(m is not c for c in controls):
                    raise a.where.error(
                        f"{m.name!r} is not one of the piece's mappings: give it to Piece(controls=...) or a "
                        "Section's controls="
                    )


def _parts(choreography: Any, where: Where) -> list[Any]:
    """The choreography as a list of parts, one per dancer; each part must be a choreography
    (anything with ``compile``), and an uncalled move maker is named."""
    if choreography is None:
        return []
    parts = list(choreography) if isinstance(choreography, (list, tuple)) else [choreography]
    if not parts:
        raise where.error("choreography=[] holds no part; leave it out, or give one Choreography per dancer")
    for k, c in enumerate(parts):
        if not hasattr(c, "compile"):
            what = f"part {k} of choreography=" if len(parts) > 1 else "choreography="
            raise where.error(f"{what} is a Choreography([...moves...]), got {c!r}")
    return parts


def score_warnings(sections: Sequence[Section], following: Any) -> list[str]:
    """One line per section that can never end or never be reached: a section without
    ``until`` that is not the last ends the piece there, and every section that no path from
    the first leads to never plays."""
    out: list[str] = []
    reached: list[Section] = []
    current: Section | None = sections[0]
    while current is not None and current not in reached:
        reached.append(current)
        if current.until is None:
            break
        current = following(current)
    for s in reached:
        if s.until is None and s is not sections[-1]:
            out.append(f"{s.where}: section {s.name!r} can never end (no until=): the piece stops there")
    for s in sections:
        if s not in reached:
            out.append(f"{s.where}: section {s.name!r} can never be reached: no transition leads to it")
    if reached and reached[-1].until is not None and following(reached[-1]) in reached:
        loop = reached[-1]
        if loop.until is not None and loop.until.timeout_s is None and loop.until.gesture is None:
            out.append(f"{loop.where}: the sections loop back to {following(loop).name!r} and the piece never ends")
    return out
