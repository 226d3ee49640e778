"""The pieces that ship with Kuatro (``pieces/``, the package ``kuatro.pieces``): every
``pieces/NAME.py`` not starting with ``_`` is the piece ``NAME`` (``kuatro perform liminal``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from kuatro import hookimpl


def builtin_piece_paths() -> dict[str, Path]:
    import kuatro.pieces

    directory = Path(kuatro.pieces.__file__).resolve().parent
    return {p.stem: p for p in sorted(directory.glob("*.py")) if not p.stem.startswith("_")}


@hookimpl
def register_pieces(register: Callable[[str, Any], None]) -> None:
    for name, path in builtin_piece_paths().items():
        register(name, path)
