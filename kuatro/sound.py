"""Sound events: what pieces produce and sound-capable views (MIDI, spatialisation) play."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class NoteEvent:
    """One note. Times are performance seconds (virtual under ``--fast``).

    ``position`` is where the gesture that caused it happened (output frame, metres), so a
    spatialisation view can place the sound; None when the note has no place.
    """

    t: float
    pitch: int  # MIDI note number 0..127
    velocity: int  # 1..127
    duration_s: float
    channel: int = 0  # 0..15
    position: tuple[float, float, float] | None = None
    source: str = ""  # e.g. "intro/left-hand-rises/opening-chord"


#: What a ``ControlEvent`` is. ``"midi"``: a control change (``control`` 0..127) or, with
#: ``control=None``, a program change — the meaning the fields have always had. The others carry
#: a ``name`` and a float ``level``: ``"bend"`` (pitch bend, ``value`` −8192..8191),
#: ``"aftertouch"`` (channel pressure, ``value`` 0..127), ``"tempo"`` (``level`` beats per
#: minute: the MIDI file's tempo map), ``"marker"`` (``name`` is a section's name: the file's
#: markers), ``"metre"`` (``value``/``control``: the time signature's numerator/denominator) and
#: ``"osc"`` (no MIDI at all: only ``/kuatro/control [s name, f level]``, SPEC §7), ``"dmx"``
#: (a light: ``control`` the DMX channel 1…512, ``channel`` the universe, ``value`` 0…255; the
#: lights views of SPEC §12 play it).
#: ``"release"`` ends a note early (a held note, a stopped loop): ``value`` is its pitch,
#: ``channel`` its channel; a view that sounds notes ends the one sounding on that key at ``t``
#: (``released`` gives the notes as they really sounded).
CONTROL_KINDS = ("midi", "bend", "aftertouch", "tempo", "marker", "metre", "osc", "dmx", "release")
RELEASE = "release"


@dataclass(frozen=True, slots=True)
class ControlEvent:
    """A MIDI control or program change at time ``t`` (``control=None`` → program change), or
    one of the other ``kind``s of ``CONTROL_KINDS``.

    A continuous mapping of a piece (``kuatro.piece.controls``) sends its changes as
    ControlEvents with its ``name`` and ``level``, the mapped value as a float (0..1 for a
    control, pitch bend and aftertouch; beats per minute for tempo), which is what the OSC view
    sends as ``/kuatro/control [s name, f level]``; ``value`` stays the MIDI data byte(s).
    """

    t: float
    value: int
    control: int | None = None
    channel: int = 0
    name: str = ""
    kind: str = "midi"
    level: float = 0.0

    @property
    def is_program(self) -> bool:
        """A program change (the other kinds leave ``control`` None too)."""
        return self.kind == "midi" and self.control is None

    @property
    def continuous(self) -> bool:
        """True for the changes of a continuous mapping (they have a name)."""
        return bool(self.name) and self.kind not in ("marker", "metre")


SoundEvent = NoteEvent | ControlEvent


def release_of(note: NoteEvent, t: float) -> ControlEvent:
    """The event that ends ``note`` at ``t``."""
    return ControlEvent(t=t, value=note.pitch, channel=note.channel, kind=RELEASE, name=note.source)


def released(events: list[SoundEvent]) -> list[SoundEvent]:
    """``events`` with each ``release`` applied: the note sounding on its key (channel, pitch)
    when it comes ends there, and the release itself is left out. Events in the order played."""
    out: list[SoundEvent] = []
    sounding: dict[tuple[int, int], int] = {}  # key -> index in out of the note struck last
    for e in events:
        if isinstance(e, NoteEvent):
            sounding[(e.channel, e.pitch)] = len(out)
            out.append(e)
        elif e.kind == RELEASE:
            k = sounding.pop((e.channel, e.value), None)
            if k is not None:
                note = out[k]
                assert isinstance(note, NoteEvent)
                if note.t <= e.t < note.t + note.duration_s:
                    out[k] = NoteEvent(
                        note.t, note.pitch, note.velocity, e.t - note.t, note.channel, note.position, note.source
                    )
        else:
            out.append(e)
    return out
