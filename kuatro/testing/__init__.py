"""Testing Kuatro plugins: what a plugin's own tests need, and a pytest plugin.

- ``check_view``, ``check_sensor``, ``check_calibration``: drive a plugin the way Kuatro does
  and fail with the promise it broke;
- ``RecordingView``: a view that remembers every call of its host;
- ``FrameBuilder``, ``standing_at``: scene frames and skeletons built by hand;
- ``VirtualClock``: time that moves only when the code under test sleeps.

With Kuatro installed, pytest loads ``kuatro.testing.plugin`` (entry point ``pytest11``), which
gives the fixtures ``virtual_clock``, ``recording_view`` and ``frame_builder``.
"""

from __future__ import annotations

from kuatro.clock import VirtualClock
from kuatro.testing.contracts import check_calibration, check_sensor, check_view
from kuatro.testing.frames import STANDING, FrameBuilder, standing_at
from kuatro.testing.views import RecordingView

__all__ = [
    "STANDING",
    "FrameBuilder",
    "RecordingView",
    "VirtualClock",
    "check_calibration",
    "check_sensor",
    "check_view",
    "standing_at",
]
