"""Sound in space: speaker layouts and the panning laws (DBAP, VBAP), plain numpy, vectorised
over sources. The ``spatial`` view plugin and the N-channel render use them."""

from __future__ import annotations

from kuatro.spatial.dbap import dbap_gains, rolloff_exponent
from kuatro.spatial.layouts import PRESETS, SpeakerLayout, load_layout, read_layout_file, ring
from kuatro.spatial.vbap import VBAP

__all__ = [
    "PRESETS",
    "SpeakerLayout",
    "VBAP",
    "dbap_gains",
    "load_layout",
    "read_layout_file",
    "ring",
    "rolloff_exponent",
]
