"""docs/pieces.md, the composer's reference, stays in step with ``kuatro.piece.api``: every
public name has a section that shows its signature with the defaults the code really has, every
phrase transformation has one too, and every python example in it runs (a whole piece script is
loaded as one)."""

from __future__ import annotations

import inspect
import re
import types
from pathlib import Path
from typing import Any

import pytest

import kuatro.piece.api as api
from kuatro.music import Phrase
from kuatro.piece.loader import load_piece

DOC = Path(__file__).resolve().parents[2] / "docs" / "pieces.md"
TEXT = DOC.read_text(encoding="utf-8")
PRELUDE = "from kuatro.piece.api import *  # noqa: F403\n"

# Names whose constructor a composer never calls: the doc says what they hold instead.
NO_SIGNATURE = {
    "Motion": "made by the performance for every frame; its fields are documented",
    "NotePattern": "made by notes() and mini(); its methods are documented",
    "Pattern": "the base class of every pattern",
    "Stage": "a protocol the simulated scene provides",
    "Zone": "the base class of Box and Cylinder",
    "Moment": "made by the performance for call(f) at each firing; its fields are documented",
}


def signature(name: str, obj: Any) -> str:
    """How the doc writes a callable: ``above(joint, ref, *, by=0.0, hysteresis=0.05, **common)``
    (no annotations; the internal ``where`` left out)."""
    parts, star = [], False
    for p in inspect.signature(obj).parameters.values():
        if p.name == "where":
            continue
        if p.kind is p.VAR_POSITIONAL:
            parts.append(f"*{p.name}")
            star = True
        elif p.kind is p.VAR_KEYWORD:
            parts.append(f"**{p.name}")
        else:
            if p.kind is p.KEYWORD_ONLY and not star:
                parts.append("*")
                star = True
            parts.append(p.name if p.default is p.empty else f"{p.name}={p.default!r}")
    return f"{name}({', '.join(parts)})"


def sections() -> dict[str, str]:
    """Each heading's name (the first ``code`` in it) → its text up to the next heading."""
    out: dict[str, str] = {}
    matches = list(re.finditer(r"^#{2,4} .*$", TEXT, flags=re.M))
    for i, m in enumerate(matches):
        code = re.search(r"`([^`]+)`", m.group(0))
        if code:
            end = matches[i + 1].start() if i + 1 < len(matches) else len(TEXT)
            out[code.group(1)] = TEXT[m.end() : end]
    return out


SECTIONS = sections()
PHRASE_METHODS = [n for n in dir(Phrase) if not n.startswith("_")]


@pytest.mark.parametrize("name", api.__all__)
def test_every_public_name_of_the_api_has_a_section_with_its_signature(name: str) -> None:
    assert name in SECTIONS, f"docs/pieces.md has no heading for `{name}`"
    obj = getattr(api, name)
    if isinstance(obj, types.ModuleType) or name in NO_SIGNATURE:
        return
    sig = signature(name, obj)
    assert sig in SECTIONS[name], f"the section `{name}` does not show its signature `{sig}`"


@pytest.mark.parametrize("method", PHRASE_METHODS)
def test_every_phrase_transformation_has_a_section(method: str) -> None:
    name = f"Phrase.{method}"
    assert name in SECTIONS, f"docs/pieces.md has no heading for `{name}`"
    obj = getattr(Phrase, method)
    if callable(obj):
        sig = signature(name, obj).replace("(self, ", "(").replace("(self)", "()")
        assert sig in SECTIONS[name], f"the section `{name}` does not show its signature `{sig}`"


def examples() -> list[tuple[int, str]]:
    """``(line, code)`` of every python block."""
    return [
        (TEXT[: m.start()].count("\n") + 2, m.group(1))
        for m in re.finditer(r"^```python\n(.*?)^```", TEXT, flags=re.M | re.S)
    ]


EXAMPLES = examples()


def test_the_reference_has_examples() -> None:
    assert len(EXAMPLES) >= 20


@pytest.mark.parametrize(("line", "code"), EXAMPLES, ids=[f"line{line}" for line, _ in EXAMPLES])
def test_every_example_runs(line: int, code: str, tmp_path: Path) -> None:
    """A block that defines ``piece`` is a piece script: it loads as one. Any other block runs
    after ``from kuatro.piece.api import *``, as the doc says."""
    prelude = "" if code.startswith("from kuatro.piece.api import") else PRELUDE
    script = prelude + code
    if re.search(r"^piece\s*=", code, flags=re.M):
        path = tmp_path / f"pieces_md_line{line}.py"
        path.write_text(script, encoding="utf-8")
        piece = load_piece(str(path))
        assert piece.sections
    else:
        # Padding keeps tracebacks on the doc's own line numbers.
        padding = "\n" * (line - 1 - prelude.count("\n"))
        exec(compile(padding + script, str(DOC), "exec"), {"__name__": f"pieces_md_{line}"})


@pytest.mark.parametrize("option", ["--watch", "--timeline", "--from-section", "--debug", "--events", "--fast"])
def test_every_rehearsal_option_of_perform_is_described(option: str) -> None:
    """The options a composer rehearses with are in the Rehearsal chapter, as `kuatro perform
    --help` has them."""
    from kuatro.cli import build_parser
    from kuatro.registry import load_plugins

    rehearsal = TEXT[TEXT.index("## Rehearsal") : TEXT.index("## Units")]
    assert f"`{option}" in rehearsal, f"docs/pieces.md's Rehearsal says nothing of {option}"
    parser = build_parser(load_plugins(entry_points=False))
    assert option in parser.format_help() or option in _perform_help(parser)


def _perform_help(parser: Any) -> str:
    for action in parser._actions:
        choices = getattr(action, "choices", None)
        if isinstance(choices, dict) and "perform" in choices:
            return choices["perform"].format_help()
    return ""


def test_every_kind_of_event_is_described() -> None:
    """Every ``"event"`` a performance writes to its events file is named in the docs."""
    flat = " ".join(TEXT.split())  # a mention may break across lines
    for kind in ("control", "release", "edit", "action", "near-miss", "enter", "leave", "return"):
        assert f"`{kind}`" in flat or f'"event": "{kind}"' in flat, kind
