"""docs/plugin-hooks.md stays in step with kuatro/hookspecs.py: one heading per hook, with the
hook's arguments in order, and one bullet per argument; an argument typed with a face of
kuatro/faces.py is documented as that face, and the page names every face a hook hands out."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

import kuatro
from kuatro import faces, hookspecs

DOC = Path(__file__).resolve().parents[2] / "docs" / "plugin-hooks.md"
HOOKS = {
    name: list(inspect.signature(fn).parameters)
    for name, fn in inspect.getmembers(hookspecs, inspect.isfunction)
    if hasattr(fn, "kuatro_spec")
}
#: hook -> argument -> the face it is typed with (annotations are strings: ``from __future__``)
FACES = {
    name: {
        argument: p.annotation
        for argument, p in inspect.signature(getattr(hookspecs, name)).parameters.items()
        if p.annotation in faces.__all__
    }
    for name in HOOKS
}


def sections() -> dict[str, tuple[list[str], str]]:
    """heading name → (arguments in the heading, the section's text)."""
    out = {}
    parts = re.split(r"^## ", DOC.read_text(), flags=re.M)[1:]
    for part in parts:
        heading, _, body = part.partition("\n")
        m = re.fullmatch(r"(\w+)\(([\w, ]*)\)", heading.strip())
        assert m, f"docs/plugin-hooks.md: heading {heading!r} is not NAME(ARGUMENTS)"
        out[m[1]] = ([a.strip() for a in m[2].split(",") if a.strip()], body)
    return out


def test_every_hook_has_a_section_and_nothing_else_does():
    assert HOOKS, "no hookspecs found"
    assert sorted(sections()) == sorted(HOOKS)


@pytest.mark.parametrize("hook", sorted(HOOKS))
def test_each_section_names_the_hooks_arguments(hook):
    arguments, body = sections()[hook]
    assert arguments == HOOKS[hook]
    for argument in arguments:
        assert re.search(rf"^- `{argument}`:", body, flags=re.M), f"{hook}: no bullet for {argument}"


def test_the_lifecycle_hooks_are_typed_with_faces():
    assert FACES["server_started"] == {"server": "ServerFace"} and FACES["server_stopped"] == {"server": "ServerFace"}


@pytest.mark.parametrize("hook", sorted(h for h in HOOKS if FACES[h]))
def test_an_argument_typed_with_a_face_is_documented_as_it(hook):
    _, body = sections()[hook]
    for argument, face in FACES[hook].items():
        bullet = re.search(rf"^- `{argument}`:(.*?)(?=^- |\Z)", body, flags=re.M | re.S)
        assert bullet and f"`kuatro.{face}`" in bullet[1], f"{hook}: {argument} is not documented as kuatro.{face}"
        assert getattr(kuatro, face) is getattr(faces, face)  # and plugins can name it


def test_the_page_names_the_faces_and_where_they_are_defined():
    text = DOC.read_text()
    assert "kuatro/faces.py" in text
    for face in ("ServerFace", "CoreFace", "PerformanceFace"):
        assert f"`kuatro.{face}`" in text
