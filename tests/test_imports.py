"""The direction of imports, read from the source with ``ast`` (nothing is imported).

Kuatro is layered, lowest first:

1. the core: ``kuatro`` (the public face), ``kuatro/*.py`` and the ``calibration``, ``music``,
   ``sim`` and ``testing`` packages (maths, the wire, fusion, the simulator, and the contract
   checks a third-party plugin's tests run, which must not lean on the built-ins);
2. ``kuatro.piece``: what a composer's script runs on;
3. the built-in plugins and pieces (``plugins/``, ``pieces/``, shipped as ``kuatro.plugins`` and
   ``kuatro.pieces``), reached through entry points like anyone else's;
4. the plugin host and the front door: ``kuatro.registry``, ``kuatro.commands``, ``kuatro.cli``.

A layer never imports one above it, even inside a function (a late import hides a dependency,
it does not remove it), and there are no import cycles: not at module level, not through an
import inside a function, not through an import for type checking only (each hides a cycle, it
does not remove it), and none among the packages (``kuatro.calibration`` → ``kuatro.sim`` →
``kuatro.calibration`` is a cycle even when no single module closes it).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# Where each package's source lives (pyproject's [tool.setuptools] package-dir).
SOURCES = {"kuatro": REPO / "kuatro", "kuatro.plugins": REPO / "plugins", "kuatro.pieces": REPO / "pieces"}

HOST = ("kuatro.registry", "kuatro.commands", "kuatro.cli", "kuatro.__main__")
BUILTIN = ("kuatro.plugins", "kuatro.pieces")
PIECE = ("kuatro.piece",)

# What each layer must not import (prefixes of module names).
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "core": PIECE + BUILTIN + HOST,
    "piece": BUILTIN + HOST,
    "builtin": HOST,
}

# Imports that reach up on purpose, each with its reason: (importer, imported) → why.
EXCEPTIONS: dict[tuple[str, str], str] = {
    ("kuatro.piece.loader", "kuatro.registry"): "for type checking only: load_piece is handed the registry by "
    "its caller (a command) to look pieces up by name, and never imports it",
}


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def layer(name: str) -> str:
    if _within(name, HOST):
        return "host"
    if _within(name, BUILTIN):
        return "builtin"
    if _within(name, PIECE):
        return "piece"
    return "core"


def modules(sources: dict[str, Path] = SOURCES) -> dict[str, Path]:
    """Every module of the package, by dotted name."""
    out: dict[str, Path] = {}
    for package, root in sources.items():
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if package == "kuatro" and parts[0] in ("plugins", "pieces"):
                continue  # not shipped from there (package-dir maps them to the top of the checkout)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join([package, *parts])] = path
    return out


def _type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports(name: str, path: Path, known: dict[str, Path]) -> list[tuple[str, bool, bool]]:
    """``(module, at_module_level, only_for_type_checking)`` for every kuatro import of a module.

    ``from a import b`` counts as importing ``a.b`` when ``a.b`` is a module. Module level means
    run on import: the top of the file, and inside top-level ``if``/``try``/``with`` blocks.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    roots = {n.split(".")[0] for n in known} | {"kuatro"}
    found: list[tuple[str, bool, bool]] = []

    def add(module: str, top: bool, typing_only: bool) -> None:
        if module.split(".")[0] in roots:
            found.append((module, top, typing_only))

    def visit(nodes: list[ast.stmt], top: bool, typing_only: bool) -> None:
        for node in nodes:
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(alias.name, top, typing_only)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package[: len(package) - node.level + 1]
                    module = ".".join(base + ([node.module] if node.module else []))
                else:
                    module = node.module or ""
                add(module, top, typing_only)
                for alias in node.names:
                    if f"{module}.{alias.name}" in known:
                        add(f"{module}.{alias.name}", top, typing_only)
            elif isinstance(node, ast.If) and _type_checking(node.test):
                visit(node.body, False, True)
                visit(node.orelse, top, typing_only)
            elif isinstance(node, (ast.If, ast.Try, ast.With)):
                for block in (node.body, getattr(node, "orelse", []), getattr(node, "finalbody", [])):
                    visit(block, top, typing_only)
                for handler in getattr(node, "handlers", []):
                    visit(handler.body, top, typing_only)
            else:
                # Functions, classes, loops: anything nested runs later (or only with the class).
                nested = top and isinstance(node, ast.ClassDef)
                for child in ast.iter_child_nodes(node):
                    if isinstance(child, ast.stmt):
                        visit([child], nested, typing_only)

    visit(tree.body, True, False)
    return found


def graph(
    *, module_level_only: bool, type_checking: bool = True, sources: dict[str, Path] = SOURCES
) -> dict[str, set[str]]:
    """Import edges among the modules: all of them, or only those run on import
    (``module_level_only``, which also leaves out imports for type checking); ``type_checking``
    False leaves out only the imports for type checking."""
    known = modules(sources)
    edges: dict[str, set[str]] = {}
    for name, path in known.items():
        edges[name] = {
            target
            for target, top, typing_only in imports(name, path, known)
            if target in known
            and target != name
            and (top or not module_level_only)
            and not (typing_only and (module_level_only or not type_checking))
        }
    return edges


def package_of(name: str) -> str:
    """The package a module belongs to for the package graph: ``kuatro.X`` for every module of
    ``kuatro/X/`` (and for ``kuatro/X.py``), ``kuatro.plugins.views.X`` for a view's package."""
    parts = name.split(".")
    depth = 4 if parts[:3] == ["kuatro", "plugins", "views"] else 3 if parts[:2] == ["kuatro", "plugins"] else 2
    return ".".join(parts[:depth])


def package_graph(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """The edges between packages that the module edges make."""
    out: dict[str, set[str]] = {package_of(name): set() for name in edges}
    for name, targets in edges.items():
        out[package_of(name)] |= {package_of(t) for t in targets} - {package_of(name)}
    return out


def _in_piece(cycle: frozenset[str]) -> bool:
    return all(_within(name, PIECE) for name in cycle)


def cycles(edges: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(frozenset(component))

    for v in sorted(edges):
        if v not in index:
            connect(v)
    return found


def test_the_scan_sees_the_package() -> None:
    known = modules()
    assert {
        "kuatro",
        "kuatro.fusion.core",
        "kuatro.calibration.session",
        "kuatro.music.phrase",
        "kuatro.registry",
        "kuatro.commands.calibrate",
        "kuatro.plugins.views.midi",
        "kuatro.pieces.liminal",
    } <= set(known)
    edges = graph(module_level_only=False)
    # Relative, absolute, late and package imports are all seen.
    assert "kuatro.music.notation" in edges["kuatro.music.phrase"]
    assert "kuatro.registry" in edges["kuatro.cli"]
    assert "kuatro.calibration.session" in edges["kuatro.commands.calibrate"]  # a late import in run()


def test_the_public_face_exports_only_the_core() -> None:
    """``kuatro/__init__.py`` loads its names on first use (``_EXPORTS``: name → module), which
    an import statement would not show."""
    tree = ast.parse((SOURCES["kuatro"] / "__init__.py").read_text(encoding="utf-8"))
    exports = next(
        ast.literal_eval(node.value)
        for node in ast.walk(tree)
        if isinstance(node, (ast.Assign, ast.AnnAssign))
        and any(
            isinstance(t, ast.Name) and t.id == "_EXPORTS"
            for t in getattr(node, "targets", [getattr(node, "target", None)])
        )
    )
    known = modules()
    assert set(exports.values()) <= set(known), set(exports.values()) - set(known)
    assert {name: module for name, module in exports.items() if layer(module) != "core"} == {}


@pytest.mark.parametrize("lower", sorted(FORBIDDEN))
def test_no_layer_imports_one_above_it(lower: str) -> None:
    known = modules()
    wrong = [
        f"{name} imports {target}"
        + (" (inside a function)" if not top else "")
        + (" (for type checking)" if typing_only else "")
        for name, path in known.items()
        if layer(name) == lower
        for target, top, typing_only in imports(name, path, known)
        if _within(target, FORBIDDEN[lower]) and (name, target) not in EXCEPTIONS
    ]
    assert not wrong, f"the {lower} layer reaches up:\n" + "\n".join(wrong)


def test_every_exception_is_still_needed() -> None:
    known = modules()
    still = {(name, target) for name, path in known.items() for target, _, _ in imports(name, path, known)}
    assert not set(EXCEPTIONS) - still, f"no longer imported: remove from EXCEPTIONS: {set(EXCEPTIONS) - still}"


def test_the_scan_sees_every_kind_of_cycle(tmp_path: Path) -> None:
    """A cycle closed at module level, one closed by a late import, and one closed by an import
    for type checking are all found; a package cycle that no module closes is found too."""
    root = tmp_path / "toy"
    (root / "low").mkdir(parents=True)
    (root / "high").mkdir()
    files = {
        "__init__.py": "",
        "a.py": "from toy import b\n",
        "b.py": "import toy.a\n",
        "c.py": "def f():\n    from toy.d import x\n",
        "d.py": "from toy import c\n",
        "e.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from toy.f import F\n",
        "f.py": "from toy.e import E\n",
        "low/__init__.py": "",
        "low/one.py": "from toy.high.two import y\n",
        "high/__init__.py": "",
        "high/two.py": "from toy.low import three\n",
        "low/three.py": "",
    }
    for name, text in files.items():
        (root / name).write_text(text)
    sources = {"toy": root}
    every = graph(module_level_only=False, sources=sources)
    assert sorted(sorted(c) for c in cycles(every)) == [["toy.a", "toy.b"], ["toy.c", "toy.d"], ["toy.e", "toy.f"]]
    assert cycles(graph(module_level_only=True, sources=sources)) == [frozenset({"toy.a", "toy.b"})]
    assert sorted(sorted(c) for c in cycles(graph(module_level_only=False, type_checking=False, sources=sources))) == [
        ["toy.a", "toy.b"],
        ["toy.c", "toy.d"],
    ]
    assert frozenset({"toy.low", "toy.high"}) in cycles(package_graph(every))


def test_no_import_cycles_at_module_level() -> None:
    assert cycles(graph(module_level_only=True)) == []


def test_no_import_cycles_counting_late_and_type_checking_imports() -> None:
    """Outside ``kuatro.piece`` (whose own cycles the next test follows)."""
    found = [sorted(c) for c in cycles(graph(module_level_only=False)) if not _in_piece(c)]
    assert not found, f"import cycles (counting imports inside functions and for type checking): {found}"


def test_no_import_cycles_in_the_piece_package() -> None:
    found = [sorted(c) for c in cycles(graph(module_level_only=False)) if _in_piece(c)]
    assert not found, f"import cycles in kuatro.piece: {found}"


def test_no_cycles_among_packages() -> None:
    found = [sorted(c) for c in cycles(package_graph(graph(module_level_only=False)))]
    assert not found, f"packages that import each other: {found}"


def test_the_piece_package_imports_nothing_from_the_simulator() -> None:
    """What a composer's runtime runs on does not depend on the simulator (the piece defines what
    it needs of a dancer, e.g. a protocol for ``in_section``)."""
    known = modules()
    wrong = [
        f"{name} imports {target}"
        for name, path in known.items()
        if _within(name, PIECE)
        for target, _, _ in imports(name, path, known)
        if _within(target, ("kuatro.sim",))
    ]
    assert not wrong, "\n".join(wrong)


def test_the_core_layer_imports_no_plugin() -> None:
    """Not even inside a function or for type checking: the built-ins are plugins like anyone
    else's, found through the registry."""
    known = modules()
    wrong = [
        f"{name} imports {target}"
        for name, path in known.items()
        if layer(name) == "core"
        for target, _, _ in imports(name, path, known)
        if _within(target, ("kuatro.plugins",))
    ]
    assert not wrong, "\n".join(wrong)
