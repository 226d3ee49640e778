"""A piece's events as OSC (SPEC.md §7, ``events=1``), for SuperCollider, Max or Pd patches that
make the sound and the spatialisation themselves:

- ``/kuatro/section [s name]`` when a section begins;
- ``/kuatro/trigger [s section, s gesture, s phrase, i person, f x, f y, f z]`` when a gesture
  triggers a phrase (person −1 and position 0, 0, 0 when the gesture has no person or place);
- ``/kuatro/note [i pitch, i velocity, f duration_s, i channel, f x, f y, f z]`` when a note
  starts (channel 0…15; position 0, 0, 0 when the note has none);
- ``/kuatro/transition [s section, s to, s gesture]`` when a transition fires (``to`` and
  ``gesture`` empty when the piece ends there or nothing moved);
- ``/kuatro/end [s reason, s section, i notes]`` once, when the performance ends (``reason``:
  ``completed``, ``duration``, ``interrupted``, …), so that a patch can release what sounds;
- ``/kuatro/control [s name, f value]``: a piece's continuous mapping (``control(...)`` in
  docs/pieces.md) sends its name and its level (0…1 for a control, bend or aftertouch, bpm for
  a tempo); any other control change is ``ccN`` (control change N), ``program``, ``bend``,
  ``aftertouch`` or ``tempo``, with ``/C`` appended for a channel C other than 0 (``cc7/2``),
  and its MIDI value. The MIDI file's markers and metre are not sent.

Positions are in the output frame (SPEC.md §4), metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from kuatro import encode_typed
from kuatro.sound import ControlEvent, NoteEvent, SoundEvent


def _xyz(position: Sequence[float] | None) -> list[float]:
    if position is None:
        return [0.0, 0.0, 0.0]
    return [float(v) if math.isfinite(float(v)) else 0.0 for v in position]


def section_message(name: str) -> bytes:
    return encode_typed("/kuatro/section", "s", [str(name)])


def trigger_message(
    section: str, gesture: str, phrase: str, person: int | None, position: Sequence[float] | None
) -> bytes:
    who = -1 if person is None else int(person)
    return encode_typed("/kuatro/trigger", "sssifff", [str(section), str(gesture), str(phrase), who, *_xyz(position)])


def sound_message(event: SoundEvent) -> bytes | None:
    """The message for a note or control; None for what is not sound (the MIDI file's section
    markers and metre: ``/kuatro/section`` says the first)."""
    if isinstance(event, NoteEvent):
        args = [event.pitch, event.velocity, float(event.duration_s), event.channel, *_xyz(event.position)]
        return encode_typed("/kuatro/note", "iififff", args)
    if isinstance(event, ControlEvent):
        if event.kind in ("marker", "metre"):
            return None
        if event.kind == "release":  # a held note let go, a loop stopped: that note ends now
            return encode_typed("/kuatro/release", "ii", [int(event.value), int(event.channel)])
        if event.continuous:  # a piece's mapping: its name and its level (docs/pieces.md)
            return encode_typed("/kuatro/control", "sf", [event.name, float(event.level)])
        if event.is_program:
            name = "program"
        elif event.kind == "midi":
            name = f"cc{event.control}"
        else:
            name = event.kind  # bend, aftertouch, tempo without a mapping's name
        if event.channel:
            name += f"/{event.channel}"
        return encode_typed("/kuatro/control", "sf", [name, float(event.value)])
    raise TypeError(f"not a sound event: {event!r}")


def performance_message(event: str, fields: dict[str, Any]) -> bytes | None:
    """The message for one event a performance's subscribers get (``section``, ``trigger``,
    ``transition`` and ``end``; None for the others, whose sound reaches the view through ``play``)."""
    if event == "section":
        return section_message(fields.get("section", ""))
    if event == "trigger":
        return trigger_message(
            fields.get("section", ""),
            fields.get("gesture", ""),
            fields.get("phrase", ""),
            fields.get("person"),
            fields.get("position"),
        )
    if event == "transition":
        return encode_typed(
            "/kuatro/transition",
            "sss",
            [
                str(fields.get("section") or ""),
                str(fields.get("to") or ""),
                str(fields.get("gesture") or fields.get("trigger") or ""),
            ],
        )
    if event == "end":
        return encode_typed(
            "/kuatro/end",
            "ssi",
            [str(fields.get("reason") or ""), str(fields.get("section") or ""), int(fields.get("notes") or 0)],
        )
    return None
