"""Loading piece scripts: by name from the registry (``register_pieces``) or by path.

A piece script is ordinary Python that defines a module-level ``piece = Piece(...)``. Whatever
goes wrong while loading it — a syntax error, an unknown joint, phrase or section, a bad zone, any
exception — becomes a ``PieceError`` "file:line: what is wrong".
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import inspect
import logging
import re
import sys
import types
from pathlib import Path
from typing import TYPE_CHECKING

from kuatro.errors import KuatroError, PieceError
from kuatro.piece.score import Piece
from kuatro.piece.where import did_you_mean, in_words, script_line

if TYPE_CHECKING:
    from kuatro.registry import Plugins

log = logging.getLogger("kuatro.piece")


def looks_like_path(spec: str) -> bool:
    return spec.endswith(".py") or "/" in spec or "\\" in spec


def piece_path(spec: str, plugins: Plugins | None) -> Path:
    """The script that ``spec`` (a registered name, or a path) names.

    :raises PieceError: an unknown name, or a path that is not a readable file.
    """
    if looks_like_path(spec) or (plugins is None):
        path = Path(spec)
        if not path.is_file():
            raise PieceError(f"{spec}: no such piece script")
        return path
    pieces = plugins.pieces
    if spec in pieces:
        return pieces[spec]
    if Path(spec).is_file():
        return Path(spec)
    known = ", ".join(sorted(pieces)) or "none"
    raise PieceError(
        f"unknown piece {spec!r}{did_you_mean(spec, list(pieces))} (known: {known}; or give a path to a script)"
    )


def load_piece(spec: str | Path, plugins: Plugins | None = None) -> Piece:
    """Load and check a piece by name or path.

    :raises PieceError: "file:line: message" for anything wrong in the script.
    """
    path = piece_path(str(spec), plugins)
    return load_piece_file(path)


def load_piece_file(path: Path) -> Piece:
    path = Path(path)
    try:
        source = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise PieceError(f"{path}: cannot read the piece script: {e}") from e
    filename = str(path)
    try:
        code = compile(source, filename, "exec")
    except SyntaxError as e:
        raise PieceError(f"{filename}:{e.lineno or 0}: syntax error: {e.msg}") from e
    # A module of its own (named after the file's contents, so that a reload is a new module),
    # registered while it runs so that dataclasses and pickling inside the script work.
    digest = hashlib.sha1(source.encode()).hexdigest()[:10]
    name = f"kuatro_piece_{path.stem}_{digest}"
    module = types.ModuleType(name)
    module.__file__ = filename
    module.__loader__ = importlib.machinery.SourceFileLoader(name, filename)
    sys.modules[name] = module
    try:
        exec(code, module.__dict__)
    except KuatroError as e:
        if isinstance(e, PieceError) and str(e).startswith(filename):
            raise
        raise PieceError(f"{script_line(e, filename)}: {e}") from e
    except TypeError as e:
        hint = _keyword_hint(e, module.__dict__)
        raise PieceError(f"{script_line(e, filename)}: {hint or in_words(e, module.__dict__)}") from e
    except Exception as e:
        raise PieceError(f"{script_line(e, filename)}: {in_words(e, module.__dict__)}") from e
    finally:
        sys.modules.pop(name, None)
    piece = module.__dict__.get("piece")
    if not isinstance(piece, Piece):
        what = "defines no `piece`" if piece is None else f"`piece` is {type(piece).__name__}, not a Piece"
        raise PieceError(f"{filename}: {what} (a piece script ends with `piece = Piece(title=..., sections=[...])`)")
    piece.path = filename
    for warning in piece.warnings:
        log.warning("%s", warning)
    return piece


_UNEXPECTED = re.compile(r"^([\w.]+)\(\) got an unexpected keyword argument '(\w+)'")


def _keyword_hint(error: TypeError, namespace: dict[str, object]) -> str:
    """For "f() got an unexpected keyword argument 'x'": the same in a composer's words, with
    the keywords ``f`` takes and a did-you-mean; "" for any other TypeError."""
    match = _UNEXPECTED.match(str(error))
    if not match:
        return ""
    qualname, word = match.groups()
    owner = qualname.split(".")[0]
    from kuatro.piece import api

    candidates: list[str] = []
    # A gesture passes its common options on to Gesture.__init__: the object being built
    # (the innermost frame's self) says which gesture the composer wrote.
    tb = error.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    built = tb.tb_frame.f_locals.get("self") if tb is not None else None
    if built is not None and owner in {c.__name__ for c in type(built).__mro__}:
        owner = type(built).__name__
    found = namespace.get(owner, getattr(api, owner, None))
    if found is None:  # a class under its builder's name (Above for above)
        found = next((v for v in vars(api).values() if getattr(v, "__name__", None) == owner), None)
    targets: list[object] = []
    if isinstance(found, type):
        targets = [c.__init__ for c in found.__mro__ if "__init__" in vars(c) and c is not object]
    elif callable(found):
        targets = [found]
    for target in targets:
        try:
            params = inspect.signature(target).parameters.values()  # type: ignore[arg-type]
        except (TypeError, ValueError):
            continue
        candidates += [
            p.name
            for p in params
            if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD) and p.name not in ("self", "where")
        ]
    builder = next((n for n in getattr(api, "__all__", ()) if getattr(api, n, None) is found and n != owner), None)
    what = builder or owner
    known = ", ".join(dict.fromkeys(candidates))
    return f"{what}() has no keyword {word}={did_you_mean(word, candidates)}" + (f"; it takes {known}" if known else "")
