"""The composer's namespace: ``from kuatro.piece.api import *`` and ``dir(api)`` hold the
composer's names, not the module's helpers (issue 22: ``annotations`` and ``caller`` leaked)."""

from __future__ import annotations

import inspect

import kuatro.piece.api as api
from kuatro.piece.gestures import Gesture
from kuatro.piece.material import Material


def test_star_import_gives_exactly_the_public_names():
    namespace: dict[str, object] = {}
    exec("from kuatro.piece.api import *", namespace)
    assert set(namespace) - {"__builtins__"} == set(api.__all__)
    assert len(api.__all__) == len(set(api.__all__))


def test_the_module_shows_no_helper_names():
    public = {n for n in vars(api) if n.isidentifier() and not n.startswith("_")}
    assert not public & {"annotations", "caller", "Any", "TYPE_CHECKING"}
    # Beyond __all__, only the classes behind the builders (``above`` is ``Above``).
    for name in public - set(api.__all__):
        obj = getattr(api, name)
        assert inspect.isclass(obj) and issubclass(obj, (Gesture, Material)), name


def test_the_music_language_is_exported():
    for name in ("scale", "chord", "notes", "mini", "seq", "choose", "walk", "white", "series", "euclid", "snap"):
        assert name in api.__all__
