"""Reading Kuatro's YAML files (installation, calibration) safely and within bounds.

A venue's files are edited by hand and copied around, so a reader must fail fast with one line
on anything that is not a small YAML document of plain data:

- at most ``MAX_YAML_BYTES``: a calibration or installation file is a few kilobytes;
- UTF-8 text, or ``FILE:LINE: not UTF-8 text``;
- no aliases (``*name``, and so no ``<<: *name`` merges): they are what makes a 429-byte
  "billion laughs" file expand to gigabytes (issue 11), and Kuatro's own files never use them;
- nesting no deeper than Python's recursion allows, as an error rather than a crash.

Errors are raised as the caller's error class (``ConfigError``, ``CalibrationError``) so that
the CLI prints them as one line with exit status 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

MAX_YAML_BYTES = 1 << 20


class _PlainLoader(yaml.SafeLoader):
    """``SafeLoader`` that refuses aliases (and so merge keys built from them)."""

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:  # type: ignore[override]
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None,
                None,
                f"YAML aliases (*{event.anchor}) are not accepted in Kuatro files: write the value out",
                event.start_mark,
            )
        return super().compose_node(parent, index)  # type: ignore[no-any-return]


def read_yaml_text(path: Path, what: str, error: type[Exception]) -> str:
    """The text of a YAML file, or ``error("PATH: cannot read WHAT: reason")``: unreadable,
    larger than ``MAX_YAML_BYTES``, or not UTF-8 (with the line of the first bad byte)."""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_YAML_BYTES + 1)
    except OSError as e:
        raise error(f"{path}: cannot read {what}: {e.strerror or e}") from e
    if len(raw) > MAX_YAML_BYTES:
        raise error(f"{path}: {what} is larger than {MAX_YAML_BYTES // 1024} KiB: not a Kuatro {what}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise error(f"{path}:{line}: {what} is not UTF-8 text (byte 0x{raw[e.start]:02x}); save it as UTF-8") from None


def yaml_error_message(path: Path, e: Exception) -> str:
    """``PATH:LINE: not valid YAML: problem`` for a PyYAML error."""
    mark = getattr(e, "problem_mark", None)
    line = f":{mark.line + 1}" if mark else ""
    problem = " ".join(str(getattr(e, "problem", None) or e).split())  # one line, always
    return f"{path}{line}: not valid YAML: {problem}"


def compose_yaml(path: Path, what: str, error: type[Exception]) -> yaml.Node | None:
    """The YAML node tree of a file (marks give lines), checked as the module docstring says."""
    text = read_yaml_text(path, what, error)
    loader: _PlainLoader | None = None
    try:
        loader = _PlainLoader(text)  # the reader checks the characters here
        return loader.get_single_node()
    except yaml.reader.ReaderError as e:
        line = text[: e.position].count("\n") + 1
        raise error(f"{path}:{line}: not valid YAML: character U+{e.character:04X} is not allowed in YAML text") from e
    except yaml.YAMLError as e:
        raise error(yaml_error_message(path, e)) from e
    except RecursionError:
        raise error(f"{path}: not valid YAML: nested too deeply for a {what}") from None
    finally:
        if loader is not None:
            loader.dispose()


def construct(node: yaml.Node | None) -> Any:
    """Plain Python data (dict, list, str, int, float, bool, None) for a composed node."""
    if node is None:
        return None
    loader = _PlainLoader("")
    try:
        return loader.construct_document(node)
    finally:
        loader.dispose()


def load_yaml(path: Path, what: str, error: type[Exception]) -> Any:
    """Plain data of a YAML file, read as ``compose_yaml`` does."""
    node = compose_yaml(path, what, error)
    try:
        return construct(node)
    except yaml.YAMLError as e:
        raise error(yaml_error_message(path, e)) from e


def line_of(node: yaml.Node) -> int:
    """The 1-based line where ``node`` starts."""
    return int(node.start_mark.line) + 1
