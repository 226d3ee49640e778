"""What the performer sees in the terminal: a live rich display (piece, section, time, people,
sensors and their rates, the last triggers), or plain log lines when not on a terminal."""

from __future__ import annotations

import logging
import sys
from typing import IO, Any

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from kuatro.piece.keys import HELP as KEYS_HELP
from kuatro.piece.performance import Performance
from kuatro.piece.stageview import stage_view, zones_of

log = logging.getLogger("kuatro.perform")


def _clock(t: float) -> str:
    m, s = divmod(max(0.0, t), 60)
    return f"{int(m)}:{s:04.1f}"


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

    def __rich__(self) -> Group:
        s = self.performance.status
        head = Table.grid(padding=(0, 2))
        head.add_column(style="bold")
        head.add_column()
        head.add_row("piece", s.title)
        where = f"{s.section_index + 1}/{s.sections}  {s.section}" if s.section else "—"
        head.add_row("section", where + (f"  ({_clock(s.section_t)})" if s.section else ""))
        head.add_row("time", _clock(s.t) + (f"  ended: {s.ended}" if s.ended else ""))
        head.add_row("people", str(s.people))
        head.add_row("notes", str(s.notes))
        parts: list[Any] = [head]
        clients = getattr(self.core, "clients", None)
        if clients:
            sensors = Table("sensor", "type", "frames", "rate", title="sensors", title_justify="left", expand=False)
            for cid, c in sorted(clients.items()):
                sensors.add_row(cid, c.sensor_type, str(c.frames), f"{c.rate_hz:.1f} Hz")
            parts.append(sensors)
        triggers = Table("t", "section", "gesture", "phrase", "person", title="last triggers", title_justify="left")
        for tr in list(s.triggers):
            triggers.add_row(_clock(tr.t), tr.section, tr.gesture, tr.phrase, "all" if tr.user_id is None else str(tr.user_id))
        parts.append(triggers if s.triggers else Text("no triggers yet", style="dim"))
        m = getattr(self.performance, "_last_motion", None)
        section = self.performance.section
        if m is not None:
            zones = zones_of(section.gestures()) if section is not None else []
            parts.append(Text("\n".join(stage_view(m.positions, m.order, zones)), style="cyan"))
        if self.debug and s.near:
            near = Table("gesture", "level / threshold", title="how close each gesture is (--debug)", title_justify="left")
            for name, c in sorted(s.near.items()):
                bar = "█" * int(round(10 * min(c, 1.0))) + "·" * (10 - int(round(10 * min(c, 1.0))))
                near.add_row(name, f"{bar} {100 * c:.0f}%" + ("  held" if c >= 1 else ""))
            parts.append(near)
        if self.performance.keys is not None:
            parts.append(Text(KEYS_HELP, style="dim"))
        return Group(*parts)

    def __enter__(self) -> LiveDisplay:
        self._live = Live(self, console=self.console, refresh_per_second=4, transient=False)
        self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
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
            log.info("%s  %s: %s → %s (%s)", _clock(t), fields["section"], fields["gesture"], fields["phrase"], who)
        elif event == "transition":
            log.info("%s  transition %s → %s (%s)", _clock(t), fields["section"], fields["to"] or "end", fields["gesture"])


def display_for(
    performance: Performance, core: Any = None, *, live: bool | None = None, debug: bool = False
) -> LiveDisplay | LogDisplay:
    """The live display on a terminal, log lines elsewhere (``live`` forces either); ``debug``
    adds each gesture's level against its threshold."""
    if live is None:
        live = sys.stderr.isatty()
    return LiveDisplay(performance, core, debug=debug) if live else LogDisplay()
