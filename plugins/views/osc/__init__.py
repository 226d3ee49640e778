"""View ``osc``: the fused scene, and a piece's events, as OSC for other tools (SPEC.md §2, §7).

``view`` (``OscView``), ``presets`` (SPEC §7's formats for the tools people own), ``templates``
(the user's own address templates), ``events`` (a piece's sections, triggers, notes and controls)
and ``table`` (``MessageTable``: a fixed set of messages encoded once, numbers scattered in)."""

from __future__ import annotations

from typing import Any

from kuatro import hookimpl
from kuatro.plugins.views.osc.view import OscOptions, OscView

__all__ = ["OscOptions", "OscView"]


@hookimpl
def register_views(register: Any) -> None:
    register(OscView)
