"""Calibration: the rigid (or constrained) transforms that bring every sensor into one frame.

- ``base``: the method interface (``Calibration``, ``PointPairs``, ``CalibrationResult``).
- ``file``: calibration files (SPEC.md §4).
- ``rigid``, ``robust``, ``regression``, ``ga``, ``selection``: the maths of the methods.
- ``pairing``, ``graph``, ``stage``, ``session``: from takes to a calibration file
  (``calibrate_takes``).
- ``live``: re-calibration while the show runs (``DriftMonitor``).
"""

from __future__ import annotations

from typing import Any

from kuatro.calibration.base import Calibration, CalibrationResult, PointPairs

__all__ = ["Calibration", "CalibrationResult", "PointPairs", "DriftMonitor", "Recalibration", "calibrate_takes"]


def __getattr__(name: str) -> Any:
    # The heavier parts load on first use, so importing the method interface stays cheap.
    if name in ("DriftMonitor", "Recalibration"):
        from kuatro.calibration import live

        return getattr(live, name)
    if name == "calibrate_takes":
        from kuatro.calibration.session import calibrate_takes

        return calibrate_takes
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
