"""The one host of view plugins, for ``kuatro server``, ``kuatro perform`` and the in-process
pipeline alike.

The contract a view can rely on, whichever command hosts it:

1. ``view.show`` is set (a ``kuatro.view.Show``: what the view may read of the run, through the
   typed faces of ``kuatro.faces``) before anything else;
2. ``open()`` once, before any other call;
3. then, in any interleaving: ``update(frame)`` for scene frames (views with
   ``accepts_scene``), ``play(event)`` for the piece's sound events (views with
   ``accepts_sound``, only where there is a piece), ``tick(t)`` once per step of the host;
4. ``close()`` exactly once, also after a failure or Ctrl-C.

Every time a view is handed (``frame.t``, ``tick(t)``, ``event.t``) is show time, starting at 0:
the host subtracts ``show.t0`` (the clock's reading at show time 0, set by whoever feeds the host
clock times, such as the network server) from the times it is given.

Every call is guarded: a view that raises is logged, closed and disabled, and the show goes on
(``strict`` re-raises instead, so that tests fail loudly). A ``KuatroError`` from ``open`` is the
user's to fix (a port or file that cannot be had) and propagates, after the views already open
are closed.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
from collections.abc import Callable, Iterable
from typing import Any

from kuatro.errors import KuatroError
from kuatro.scene import SceneFrame
from kuatro.sound import SoundEvent
from kuatro.view import Show, View

log = logging.getLogger("kuatro.view")


class ViewHost:
    """Hosts views through their whole life; see the module docstring for the contract."""

    def __init__(self, views: Iterable[View] = (), *, strict: bool = False, show: Show | None = None) -> None:
        self.views: list[View] = list(views)
        self.strict = strict
        self.show = show if show is not None else Show()
        self.failed: list[View] = []
        #: one line per disabled view, "NAME in WHAT: Error: message", for the end-of-run summary
        self.failures: list[str] = []
        self._opened = False
        self._closed = False
        self._open_views: list[View] = []

    # ------------------------------------------------------------------ lifecycle

    def add(self, view: View) -> None:
        """Add a view; after ``open`` it is opened at once."""
        self.views.append(view)
        if self._opened and not self._closed:
            self._open_one(view)

    def open(self) -> None:
        """Open every view, in order. Idempotent."""
        if self._opened:
            return
        self._opened = True
        self.show.views = self.views
        for view in list(self.views):
            self._open_one(view)

    def _open_one(self, view: View) -> None:
        view.show = self.show
        try:
            view.open()
        except KuatroError:
            self.close()
            raise
        except Exception:
            self._failed(view, "open")
            return
        self._open_views.append(view)

    def close(self) -> None:
        """Close every opened view exactly once. Idempotent; never raises unless ``strict``."""
        if self._closed:
            return
        self._closed = True
        for view in self._open_views:
            try:
                view.close()
            except Exception:
                if self.strict:
                    raise
                log.exception("view %s failed to close", view.name)

    def __enter__(self) -> ViewHost:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the calls

    @property
    def active(self) -> list[View]:
        """The views that were opened and not disabled (until ``close``, the ones called)."""
        return list(self._open_views)

    def update(self, frame: SceneFrame) -> None:
        """``frame`` (clock time) to every scene view, at show time."""
        t0 = self.show.t0
        if t0:
            frame = dataclasses.replace(frame, t=frame.t - t0)
        for view in self._live():
            if view.accepts_scene:
                self._call(view, "update", view.update, frame)

    def play(self, event: SoundEvent) -> None:
        """``event`` (clock time) to every sound view, at show time."""
        t0 = self.show.t0
        if t0:
            event = dataclasses.replace(event, t=event.t - t0)
        for view in self._live():
            if view.accepts_sound:
                self._call(view, "play", view.play, event)

    def tick(self, t: float) -> None:
        """Show time moves on to that of clock time ``t``."""
        t -= self.show.t0 or 0.0
        for view in self._live():
            self._call(view, "tick", view.tick, t)

    def _live(self) -> list[View]:
        # A copy: a view that fails is removed while the others are still being called.
        return [] if self._closed else list(self._open_views)

    # ------------------------------------------------------------------ guarding

    def _call(self, view: View, what: str, method: Callable[[Any], None], arg: Any) -> None:
        try:
            method(arg)
        except Exception:
            if self.strict:
                raise
            self._failed(view, what)

    def _failed(self, view: View, what: str) -> None:
        if self.strict:
            raise
        error = sys.exc_info()[1]
        reason = f"{type(error).__name__}: {error}" if error is not None else "failed"
        # One line where it happened (the traceback with --debug's logging); the commands list
        # the failures again at the end, where they are seen.
        log.error("view %s failed in %s and is disabled for the rest of the run: %s", view.name, what, reason)
        log.debug("view %s failed in %s", view.name, what, exc_info=True)
        self.failed.append(view)
        self.failures.append(f"{view.name} in {what}: {reason}")
        if view in self._open_views:
            self._open_views.remove(view)
        try:
            view.close()  # once: a disabled view is never called again
        except Exception:  # already failed and reported once; its cleanup may fail too
            log.debug("view %s also failed to close", view.name, exc_info=True)


__all__ = ["Show", "ViewHost"]
