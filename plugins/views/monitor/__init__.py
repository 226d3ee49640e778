"""View ``monitor`` (SPEC.md §8): the server's live web page; ``--monitor [HOST:]PORT`` on
``kuatro server`` and ``kuatro perform`` hosts it.

``state`` builds the snapshot, ``http`` serves it (and the page in ``static/``), ``recent`` keeps
the raw tracks that live calibration uses, ``calibrate`` runs that calibration in the
background, ``view`` ties them to the view host."""

from __future__ import annotations

from typing import Any

from kuatro import hookimpl
from kuatro.plugins.views.monitor.view import MonitorOptions, MonitorView

__all__ = ["MonitorOptions", "MonitorView"]


@hookimpl
def register_views(register: Any) -> None:
    register(MonitorView)
