"""Who hears a performance's events: ``Performance.subscribe`` and the one place they are sent.

A listener is called as ``listener(t, event, fields)``: performance seconds, the event's kind
(``start``, ``section``, ``trigger``, ``transition``, ``note``, ``near-miss``, ``end``, ...) and
its fields, the same dictionary the events file writes (``kuatro.piece.events``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

Listener = Callable[[float, str, dict[str, Any]], None]
"""Called with (performance time, event kind, fields) for every event of the performance."""


class Listeners:
    """The listeners of one performance, in the order they subscribed."""

    def __init__(self, listeners: Iterable[Listener] = ()) -> None:
        self.entries: list[Listener] = list(listeners)

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener`` for every event from now on; returns the call that unsubscribes it
        (idempotent: a second call does nothing)."""
        if not callable(listener):
            raise TypeError(f"a listener is called as listener(t, event, fields), got {listener!r}")
        self.entries.append(listener)
        done = False

        def unsubscribe() -> None:
            nonlocal done
            if done:
                return
            done = True
            for k, entry in enumerate(self.entries):
                if entry is listener:
                    del self.entries[k]
                    return

        return unsubscribe

    def emit(self, t: float, event: str, **fields: Any) -> None:
        """Send one event to every listener (a listener that unsubscribes meanwhile still gets
        this one: the list is copied first)."""
        for listener in list(self.entries):
            listener(t, event, fields)
