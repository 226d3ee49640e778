"""``--watch`` in the middle of a section: the edited script's phrases, patterns, mappings and
cue actions take over the section that is playing, while its gestures keep their state.

A gesture is matched by its name: a cue of the new script whose gesture is named as one of the
section's keeps the running gesture object (its hysteresis, dwell and refractory time go on as
they were) with the new cue's actions; a gesture of a new name starts afresh, primed as a section
start would. The transition is matched the same way. Mappings are the new script's (they start
afresh; a mapping switched off stays off by name), loops running take the new loop of their name
at their next turn, held notes sound on. What changed is said in one line.
"""

from __future__ import annotations

from typing import Any

from kuatro.music.phrase import Phrase
from kuatro.piece.controls import Control, Follow
from kuatro.piece.gestures import Gesture, Motion
from kuatro.piece.material import Material
from kuatro.piece.play import PARAMETERS, Play
from kuatro.piece.score import Cue, Piece, Section


def graft(old: Section, new: Section, m: Motion) -> None:
    """Give ``new`` (a section of the edited script) ``old``'s gesture objects where their names
    match, so that what the dancer is doing keeps counting; gestures new to it are primed at ``m``."""
    pool: dict[str, list[Gesture]] = {}
    for g in old.gestures():
        pool.setdefault(g.name, []).append(g)

    def keep(g: Gesture) -> Gesture:
        same = pool.get(g.name)
        if same:
            return same[0]  # one object may serve several cues, as in the script
        g.prime(m)
        return g

    new.cues = tuple(Cue(keep(c.gesture), c.actions, c.where) for c in new.cues)
    if new.until is not None and new.until.gesture is not None:
        new.until.gesture = keep(new.until.gesture)
    for loop in new.loops:
        if loop.until is not None:
            loop.until = keep(loop.until)


def _fingerprint(value: Any) -> Any:
    """What tells two phrases (or two pieces of material) of one name apart."""
    if isinstance(value, Phrase):
        return ("phrase", tuple(value.notes), value.length_beats)
    if isinstance(value, Material):
        return (type(value).__name__, value.name, tuple(value.names()), str(value.where.line))
    return (type(value).__name__, getattr(value, "__name__", ""), repr(getattr(value, "where", "")))


def _following(f: Follow) -> Any:
    return (f.range, f.to, f.curve, f.smooth_s, f.source.describe())


def _mapping(c: Control) -> Any:
    return (c.name, c.kind, c.cc, c.bend, c.osc, c.channel, *_following(c.follow))


def _setting(value: Any) -> str:
    """A play parameter as the composer wrote it (a pattern by its repr, a follow by its source)."""
    return repr(_following(value)) if isinstance(value, Follow) else repr(value)


def _action(a: Any) -> tuple[str, dict[str, str]]:
    """An action as the watch line names it, and a play's parameters, which its name leaves out."""
    settings = {p: _setting(getattr(a, p)) for p in PARAMETERS} if isinstance(a, Play) else {}
    return a.describe(), settings


def _retuned(before: list[tuple[str, dict[str, str]]], after: list[tuple[str, dict[str, str]]]) -> list[str]:
    """The parameters that changed in actions that kept their names, as ``transpose 5 → 7``."""
    if [name for name, _ in before] != [name for name, _ in after]:
        return []
    return [
        f"{p} {old[p]} → {new[p]}" for (_, old), (_, new) in zip(before, after) for p in new if old.get(p) != new[p]
    ]


def changes(old_piece: Piece, new_piece: Piece, old: Section, new: Section) -> list[str]:
    """What the edit changed, for the section playing, in a few words each."""
    out: list[str] = []
    names = sorted(set(old_piece.phrases) | set(new_piece.phrases))
    edited = [
        n
        for n in names
        if n not in old_piece.phrases
        or n not in new_piece.phrases
        or _fingerprint(old_piece.phrases[n]) != _fingerprint(new_piece.phrases[n])
    ]
    if edited:
        out.append("phrases " + ", ".join(edited))
    olds = {c.gesture.name: [_action(a) for a in c.actions] for c in old.cues}
    for k, c in enumerate(new.cues):
        now = [_action(a) for a in c.actions]
        if olds.get(c.gesture.name) != now:
            retuned = _retuned(olds.get(c.gesture.name, []), now)
            said = f" ({', '.join(retuned)})" if retuned else ""
            out.append(f"cue {k + 1} ({c.gesture.name}) → {', '.join(name for name, _ in now)}{said}")
    gone = sorted(set(olds) - {c.gesture.name for c in new.cues})
    if gone:
        out.append("no more cue on " + ", ".join(gone))
    before = sorted(_mapping(c) for c in [*old_piece.controls, *old.controls])
    after = sorted(_mapping(c) for c in [*new_piece.controls, *new.controls])
    if before != after:
        out.append("mappings " + (", ".join(sorted({c.name for c in [*new_piece.controls, *new.controls]})) or "none"))
    if [lp.describe() for lp in old.loops] != [lp.describe() for lp in new.loops]:
        out.append("loops " + (", ".join(lp.voice for lp in new.loops) or "none"))
    return out
