"""What the performer sees in the terminal: a live rich display, or plain log lines when not on
a terminal.

The live display, top to bottom: the piece, the section (``k/n``) and how long it has played,
the time against the piece's planned length with a progress bar, the people, notes and tempo,
the sensors and their rates, the section's cues numbered as the keys that fire them (``1`` fires
cue 1; ``n`` its transition), what lasts (held notes, loops, mappings switched off), the
mappings' values, the last triggers (oldest first, as on the
monitor page), the stage seen from above and from the front, and under ``--debug`` how close
each gesture is to holding. It fits the terminal: when rows run short the stick figures drop out
first, then the oldest triggers and gestures. Log lines print above it and are never
overwritten (``LiveDisplay`` routes the log's terminal handlers through the live console).
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterator
from typing import IO, Any

from rich.console import Console, ConsoleOptions, Group, RenderableType
from rich.file_proxy import FileProxy
from rich.live import Live
from rich.table import Table
from rich.text import Text

from kuatro.piece.keys import HELP as KEYS_HELP
from kuatro.piece.performance import Performance
from kuatro.piece.stageview import stage_view, zones_of

log = logging.getLogger("kuatro.perform")

BAR = 10  # cells of a progress or closeness bar
TRIGGERS_SHOWN = 5  # the last triggers listed, at most


def _clock(t: float) -> str:
    m, s = divmod(max(0.0, t), 60)
    return f"{int(m)}:{s:04.1f}"


def bar(fraction: float, cells: int = BAR) -> str:
    """A bar of ``cells`` characters for ``fraction`` clamped to 0..1: it never leaves its row."""
    fraction = 0.0 if fraction != fraction else min(1.0, max(0.0, fraction))
    full = int(round(cells * fraction))
    return "█" * full + "·" * (cells - full)


def percent(fraction: float) -> str:
    """``fraction`` as a percentage clamped to 0..100 %, so a level far below its release
    reads 0 %, not -1907 %."""
    fraction = 0.0 if fraction != fraction else min(1.0, max(0.0, fraction))
    return f"{100 * fraction:.0f}%"


def _value(v: float | None) -> str:
    if v is None:
        return "—"
    return f"{v:.0f}" if float(v).is_integer() or abs(v) >= 10 else f"{v:.2f}"


class LiveDisplay:
    """A rich ``Live`` view of a performance, redrawn a few times a second from its status.

    :param core: the fusion core, for the sensors and their frame rates (optional).
    """

    def __init__(
        self, performance: Performance, core: Any = None, *, stream: IO[str] | None = None, debug: bool = False
    ) -> None:
        self.performance = performance
        self.core = core
        self.debug = debug
        self.console = Console(file=stream or sys.stderr)
        self._live: Live | None = None
        self._handlers: list[tuple[logging.StreamHandler[Any], Any]] = []

    # ------------------------------------------------------------------ the parts

    def _head(self) -> Table:
        s = self.performance.status
        head = Table.grid(padding=(0, 2))
        head.add_column(style="bold", no_wrap=True)
        head.add_column()
        head.add_row("piece", s.title)
        where = f"{s.section_index + 1}/{s.sections}  {s.section}" if s.section else "—"
        head.add_row("section", where + (f"  ({_clock(s.section_t)})" if s.section else ""))
        if s.planned_s:
            share = s.t / s.planned_s
            time = f"{_clock(s.t)} of ≈{_clock(s.planned_s)} planned  {bar(share)} {percent(share)}"
        else:
            time = _clock(s.t)
        head.add_row("time", time + (f"  ended: {s.ended}" if s.ended else ""))
        tempo = f"  tempo {s.tempo:.0f} bpm" if s.tempo else ""
        # Left to right as the audience sees them: the order people who enter together are numbered in.
        order = f" (left to right: {' '.join(map(str, s.left_to_right))})" if s.left_to_right else ""
        head.add_row("people", f"{s.people}{order}  notes {s.notes}{tempo}")
        clients = getattr(self.core, "clients", None)
        if clients:
            rates = "  ".join(f"{cid} {c.rate_hz:.0f} Hz" for cid, c in sorted(clients.items()))
            head.add_row("sensors", rates)
        if s.section:
            cues = "  ".join(f"[{c.key}] {c.gesture} → {c.actions}" for c in s.cues) or "none"
            head.add_row("cues", Text(cues + f"  [n] {s.until}"))
        if s.voices:
            head.add_row("lasting", Text("  ".join(s.voices)))
        if s.mappings:
            maps = "  ".join(f"{name} {bar(level, 5)} {_value(v)}" for name, (level, v) in s.mappings.items())
            head.add_row("mappings", maps)
        return head

    def _triggers(self, rows: int) -> RenderableType:
        s = self.performance.status
        if not s.triggers:
            return Text("no triggers yet", style="dim")
        table = Table(
            "t",
            "section",
            "gesture",
            "phrase",
            "person",
            box=None,
            title="last triggers (oldest first)",
            title_justify="left",
            padding=(0, 1),
            pad_edge=False,
        )
        for tr in list(reversed(s.triggers))[-rows:]:  # the status keeps the newest first
            who = "all" if tr.user_id is None else str(tr.user_id)
            table.add_row(_clock(tr.t), tr.section, tr.gesture + (" (key)" if tr.by_hand else ""), tr.phrase, who)
        return table

    def _stage(self) -> Text | None:
        m = self.performance.last_motion
        if m is None:
            return None
        section = self.performance.section
        zones = zones_of(section.gestures()) if section is not None else []
        return Text("\n".join(stage_view(m.positions, m.order, zones)), style="cyan")

    def _near(self, rows: int) -> RenderableType | None:
        s = self.performance.status
        if not (self.debug and s.near):
            return None
        near = Table(
            "gesture",
            "level / threshold",
            box=None,
            title="how close each gesture is (--debug)",
            title_justify="left",
            padding=(0, 1),
            pad_edge=False,
        )
        near.columns[1].no_wrap = True
        for name, c in sorted(s.near.items())[:rows]:
            near.add_row(name, f"{bar(c)} {percent(c)}" + ("  held" if c >= 1 else ""))
        return near

    def parts(self, height: int | None = None, width: int = 80, console: Console | None = None) -> list[RenderableType]:
        """The display's parts, fitted to ``height`` rows (None: everything): the stick figures
        drop out first, then the oldest triggers and the gestures of ``--debug``."""
        keys = Text(KEYS_HELP, style="dim") if self.performance.keys is not None else None
        n_near = len(self.performance.status.near) if self.debug else 0

        def build(stage: bool, triggers: int, near: int) -> list[RenderableType]:
            out: list[RenderableType] = [self._head(), self._triggers(triggers)]
            figure = self._stage() if stage else None
            if figure is not None:
                out.append(figure)
            close = self._near(near) if near else None
            if close is not None:
                out.append(close)
            if keys is not None:
                out.append(keys)
            return out

        if height is None:
            return build(True, TRIGGERS_SHOWN, n_near)
        console = console or self.console
        options = console.options.update(width=width, height=None)

        def rows(parts: list[RenderableType]) -> int:
            return sum(len(console.render_lines(p, options, pad=False)) for p in parts)

        for stage, triggers, near in [
            (True, TRIGGERS_SHOWN, n_near),
            (False, TRIGGERS_SHOWN, n_near),
            (False, 3, n_near),
            (False, 3, min(n_near, 3)),
            (False, 1, min(n_near, 1)),
            (False, 1, 0),
        ]:
            parts = build(stage, triggers, near)
            if rows(parts) <= height:
                return parts
        return parts

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> Iterator[RenderableType]:
        yield Group(*self.parts(options.height or console.height, options.max_width, console))

    # ------------------------------------------------------------------ live

    def __enter__(self) -> LiveDisplay:
        self._live = Live(self, console=self.console, refresh_per_second=4, transient=False, redirect_stderr=True)
        self._live.__enter__()
        self._route_log()
        return self

    def _route_log(self) -> None:
        """Send the log's terminal handlers through the live console: each line prints above
        the display instead of being drawn over by it."""
        assert self._live is not None
        target = self.console.file
        proxy = FileProxy(self._live.console, target)
        for handler in logging.getLogger().handlers:
            stream = getattr(handler, "stream", None)
            if isinstance(handler, logging.StreamHandler) and stream in (target, sys.__stderr__, sys.stderr):
                self._handlers.append((handler, handler.setStream(proxy)))

    def __exit__(self, *exc: object) -> None:
        for handler, stream in self._handlers:
            handler.setStream(stream)
        self._handlers.clear()
        if self._live is not None:
            self._live.refresh()
            self._live.__exit__(None, None, None)
            self._live = None

    def __call__(self, t: float, event: str, fields: dict[str, Any]) -> None:
        """Events need no action: the display reads the status when it redraws."""


class LogDisplay:
    """Plain log lines: sections (logged by the performance), triggers and the end."""

    def __enter__(self) -> LogDisplay:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def __call__(self, t: float, event: str, fields: dict[str, Any]) -> None:
        if event == "trigger":
            who = "all" if fields.get("person") is None else f"person {fields['person']}"
            by = ", by key" if fields.get("by_hand") else ""
            log.info(
                "%s  %s: %s → %s (%s%s)", _clock(t), fields["section"], fields["gesture"], fields["phrase"], who, by
            )
        elif event == "transition":
            log.info(
                "%s  transition %s → %s (%s)", _clock(t), fields["section"], fields["to"] or "end", fields["gesture"]
            )


def display_for(
    performance: Performance, core: Any = None, *, live: bool | None = None, debug: bool = False
) -> LiveDisplay | LogDisplay:
    """The live display on a terminal, log lines elsewhere (``live`` forces either); ``debug``
    adds each gesture's level against its threshold."""
    if live is None:
        live = sys.stderr.isatty()
    return LiveDisplay(performance, core, debug=debug) if live else LogDisplay()
