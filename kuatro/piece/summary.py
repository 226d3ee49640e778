"""The end of a performance in words: why it ended, which sections played (and how each ended,
against the choreography's plan where it has one), and which never did.

Why, for every way a performance ends (issue 18): ``piece`` (its last section ended),
``duration`` (``--duration`` was reached), ``frames`` (what fed it ended: the choreography of
the simulated dancers, a take, the sensors; the command says which), ``interrupted`` (Ctrl-C,
or a signal: ``Stopped`` says which), ``error`` (and which error)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from kuatro.errors import KuatroError

REASONS = {
    "piece": "the last section ended",
    "duration": "--duration was reached",
    "frames": "the choreography (or the sensors) ended",
    "interrupted": "it was interrupted (Ctrl-C)",
    "error": "of an error",
}


class Stopped(KeyboardInterrupt):
    """A stop asked for by a signal (``kuatro perform`` raises it on SIGTERM): the performance
    ends as after Ctrl-C, and its summary names the signal."""

    def __init__(self, signal_name: str) -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name


def stop_words(stop: BaseException) -> str:
    """Why, for an interrupted performance: Ctrl-C, or the signal of a ``Stopped``."""
    name = getattr(stop, "signal_name", None)
    return f"it was stopped by {name}" if name else REASONS["interrupted"]


def error_words(error: BaseException) -> str:
    """Why, for a performance that an error ended: the error's first line (a ``KuatroError``
    names its problem; anything else is named by its type too)."""
    text = str(error).strip().splitlines()[0] if str(error).strip() else ""
    if isinstance(error, KuatroError) and text:
        return f"of an error: {text}"
    return f"of an error: {type(error).__name__}" + (f": {text}" if text else "")


def summarise(
    title: str,
    reason: str,
    t: float,
    notes: int,
    played: Sequence[tuple[str, float, str]],
    sections: Sequence[str],
    *,
    planned: Mapping[str, float] | None = None,
    from_section: str | None = None,
    why: str | None = None,
    outages: Sequence[str] = (),
) -> str:
    """The summary: ``played`` is ``(section, entered at, how it ended)`` in order, ``sections``
    every section's name, ``planned`` the planned starts (only when the choreography plans
    sections), ``from_section`` where a rehearsal began (the plan is shifted to it), ``why`` the
    words for ``reason`` when the run knows better than ``REASONS`` (which source ended, which
    signal, which error), ``outages`` the lines of ``kuatro.piece.outages``."""
    lines = [f"{title}: ended at {t:.1f} s because {why or REASONS.get(reason, reason)}; {notes} notes."]
    planned = planned or {}
    offset = planned.get(from_section, 0.0) if from_section else 0.0
    for name, entered, how in played:
        # The choreography's plan, where it has one: how far the dancers drifted from it.
        plan = f" (planned {planned[name] - offset:.1f} s)" if name in planned else ""
        lines.append(f"  played {name!r} from {entered:.1f} s{plan}, {how or 'still playing at the end'}")
    seen = {name for name, _, _ in played}
    missing = [n for n in sections if n not in seen]
    if missing:
        lines.append("  never played: " + ", ".join(repr(n) for n in missing))
    else:
        lines.append("  every section played")
    lines.extend(outages)
    return "\n".join(lines)
