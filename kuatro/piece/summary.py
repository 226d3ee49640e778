"""The end of a performance in words: why it ended, which sections played (and how each ended,
against the choreography's plan where it has one), and which never did."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

REASONS = {
    "piece": "the last section ended",
    "duration": "--duration was reached",
    "frames": "the choreography (or the sensors) ended",
    "interrupted": "it was interrupted",
    "error": "of an error",
}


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
) -> str:
    """The summary: ``played`` is ``(section, entered at, how it ended)`` in order, ``sections``
    every section's name, ``planned`` the planned starts (only when the choreography plans
    sections), ``from_section`` where a rehearsal began (the plan is shifted to it)."""
    lines = [f"{title}: ended at {t:.1f} s because {REASONS.get(reason, reason)}; {notes} notes."]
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
    return "\n".join(lines)
