"""Calibration: the rigid (or constrained) transforms that bring every sensor into one frame."""

from __future__ import annotations

from .base import Calibration, CalibrationResult, PointPairs

__all__ = ["Calibration", "CalibrationResult", "PointPairs"]
