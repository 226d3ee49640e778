"""Checks of a gesture's numeric options, so that a mistake names the script's line."""

from __future__ import annotations

import math

from kuatro.piece.where import Where


def unit_of(what: str) -> str:
    """The unit an option named ``what`` is in: ``*_s`` seconds, ``faster_than`` metres per
    second, the rest (heights, distances, hysteresis) metres."""
    if what.endswith("_s"):
        return "seconds"
    if what == "faster_than":
        return "metres per second"
    return "metres"


def number(value: object, what: str, where: Where, *, unit: str | None = None) -> float:
    """``value`` as a finite float; text (``"0.5"``, ``"high"``) and booleans are refused with a
    ``PieceError`` at ``where``: a number written as text is a mistake, not a number."""
    if isinstance(value, (str, bytes, bool)) or not isinstance(value, (int, float)):
        hint = ""
        if isinstance(value, str):
            try:
                hint = f" (write it without quotes: {float(value)!r})"
            except ValueError:
                hint = ""
        raise where.error(f"{what} must be a number of {unit or unit_of(what)}, got {value!r}{hint}")
    v = float(value)
    if not math.isfinite(v):
        raise where.error(f"{what} must be finite, got {value!r}")
    return v


def nonnegative(value: float, what: str, where: Where, *, unit: str | None = None) -> float:
    """``value`` as a float that is finite and at least zero; ``PieceError`` at ``where`` if not."""
    v = number(value, what, where, unit=unit)
    if v < 0:
        raise where.error(f"{what} must be zero or more, got {value!r}")
    return v
