"""Kuatro: interactive music installations driven by full-body motion capture."""

from __future__ import annotations

import pluggy

__version__ = "0.1.0"

hookimpl = pluggy.HookimplMarker("kuatro")
"""Decorate a plugin's hook implementations with this (``@kuatro.hookimpl``)."""

__all__ = ["hookimpl", "__version__"]
