"""A performance at a glance (``kuatro perform PIECE --fast --timeline timeline.png``): the
choreography's moves part by part, the planned and the actual section times, the triggers, and
the mappings' values, on one time axis.

``TimelineRecorder`` is a listener (``Performance.subscribe``) that keeps what the picture
needs; ``draw_timeline`` draws it with matplotlib (the ``plot`` extra) and writes the image
atomically. A late section or a renumbered dancer shows as bars that do not line up.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kuatro.errors import ConfigError
from kuatro.piece.score import Piece
from kuatro.support.atomic import write_atomic


@dataclass
class TimelineRecorder:
    """The events a timeline draws: sections entered, triggers, mapping values, the end."""

    sections: list[tuple[float, str]] = field(default_factory=list)
    triggers: list[tuple[float, str, str, Any]] = field(default_factory=list)  # (t, section, gesture, person)
    controls: dict[str, list[tuple[float, float]]] = field(default_factory=dict)  # name -> (t, level)
    end: float | None = None

    def __call__(self, t: float, event: str, fields: dict[str, Any]) -> None:
        if event == "section":
            self.sections.append((t, fields["section"]))
        elif event in ("trigger", "action"):  # what a cue did: a phrase, or a stop, fade, switch
            self.triggers.append((t, fields["section"], fields["gesture"], fields.get("person")))
        elif event == "control":
            self.controls.setdefault(fields["name"], []).append((t, float(fields["level"])))
        elif event == "end":
            self.end = t


def _moves(part: Any) -> list[tuple[float, float, str]]:
    """``(start, length, label)`` of a choreography part's moves (any object with ``moves``)."""
    out = []
    for m in getattr(part, "moves", ()):
        at = getattr(m, "at", None)
        if not isinstance(at, (int, float)):
            continue
        length = float(m.length_s()) if hasattr(m, "length_s") else 0.0
        label = type(m).__name__
        label = "".join(" " + c.lower() if c.isupper() else c for c in label).strip()
        out.append((float(at), max(length, 0.4), label))  # an instant move still shows
    return out


def _spans(starts: Sequence[tuple[float, str]], end: float) -> list[tuple[float, float, str]]:
    out = []
    for k, (t, name) in enumerate(starts):
        stop = starts[k + 1][0] if k + 1 < len(starts) else end
        out.append((t, max(stop - t, 0.0), name))
    return out


def draw_timeline(piece: Piece, record: TimelineRecorder, path: str | Path, *, offset_s: float = 0.0) -> Path:
    """Draw the timeline of ``record`` (one performance of ``piece``) into ``path`` (PNG, SVG,
    PDF: by its suffix). ``offset_s``: where in the plan the performance began
    (``--from-section``). :raises ConfigError: matplotlib missing, or the file not writable."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ConfigError(
            "--timeline needs matplotlib, which is not installed: pip install '.[plot]' (from a checkout)"
        ) from None
    path = Path(path)
    end = record.end if record.end is not None else max([t for t, _ in record.sections] + [0.0])
    parts = list(piece.choreographies)
    has_controls = bool(record.controls)
    rows = len(parts) + 3  # moves per part, planned, played, triggers
    fig, axes = plt.subplots(
        2 if has_controls else 1,
        1,
        sharex=True,
        squeeze=False,
        figsize=(12, 1.0 + 0.55 * rows + (2.2 if has_controls else 0)),
        gridspec_kw={"height_ratios": [rows, 3] if has_controls else [rows]},
    )
    ax = axes[0][0]
    colours = plt.get_cmap("tab10")
    names = [s.name for s in piece.sections]
    colour = {name: colours(k % 10) for k, name in enumerate(names)}
    labels: list[str] = []
    y = 0

    def row(label: str) -> int:
        nonlocal y
        labels.append(label)
        y += 1
        return y - 1

    # The sections: as played, and as planned.
    r = row("played")
    for t, length, name in _spans(record.sections, end):
        ax.broken_barh([(t, length)], (r - 0.4, 0.8), color=colour.get(name, "grey"), alpha=0.8)
        ax.text(t + 0.3, r, name, va="center", fontsize=8, clip_on=True)
    planned = sorted((t - offset_s, n) for n, t in piece.planned_starts.items() if t - offset_s >= 0)
    if planned:
        r = row("planned")
        plan_end = (piece.planned_end_s - offset_s) if piece.planned_end_s is not None else end
        for t, length, name in _spans(planned, max(plan_end, planned[-1][0])):
            ax.broken_barh(
                [(t, length)], (r - 0.4, 0.8), facecolor="none", edgecolor=colour.get(name, "grey"), hatch="//"
            )
            ax.text(t + 0.3, r, name, va="center", fontsize=8, clip_on=True)
    # The triggers, one colour per gesture (the legend names them).
    r = row("triggers")
    gestures = sorted({g for _, _, g, _ in record.triggers})
    marks = plt.get_cmap("Dark2")
    for k, g in enumerate(gestures):
        ts = [t for t, _, gesture, _ in record.triggers if gesture == g]
        ax.plot(ts, [r] * len(ts), linestyle="none", marker="|", markersize=14, mew=2, color=marks(k % 8), label=g)
    if gestures:
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7, title="triggers", title_fontsize=7)
    # The parts' moves, dancer by dancer.
    for k, part in enumerate(parts):
        r = row(f"dancer {k}")
        for at, length, label in _moves(part):
            at -= offset_s
            if at + length < 0:
                continue
            ax.broken_barh([(at, length)], (r - 0.35, 0.7), color="0.75")
            ax.text(at, r + 0.42, label, fontsize=6, rotation=20, clip_on=True)
    ax.set_yticks(range(len(labels)), labels)
    ax.set_ylim(-0.7, len(labels) - 0.3)
    ax.set_title(f"{piece.title}: the performance against its plan")
    ax.grid(axis="x", alpha=0.3)
    if has_controls:
        cx = axes[1][0]
        for name, values in sorted(record.controls.items()):
            ts, levels = zip(*values)
            cx.step(ts, levels, where="post", label=name)
        cx.set_ylim(-0.05, 1.05)
        cx.set_ylabel("mapping level")
        cx.legend(loc="upper right", fontsize=7)
        cx.grid(alpha=0.3)
    axes[-1][0].set_xlabel("performance time (s)")
    axes[-1][0].set_xlim(0, max(end, 1.0))
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format=path.suffix.lstrip(".").lower() or "png", dpi=110)
    plt.close(fig)
    try:
        write_atomic(path, buffer.getvalue())
    except OSError as e:
        raise ConfigError(f"--timeline {path}: cannot write: {e.strerror or e}") from e
    return path
