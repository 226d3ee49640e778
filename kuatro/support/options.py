"""Per-plugin options: a dataclass built from that plugin's YAML block (or ``key=value`` text),
rejecting unknown keys by name."""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from kuatro.errors import ConfigError

T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class NoOptions:
    """For plugins that take no options."""


def _did_you_mean(word: str, choices: typing.Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    """Check ``value`` against a simple annotation (str, int, float, bool, list, dict, Optional)."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(annotation)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: expected {annotation}, got {value!r}")
    if annotation is Any:
        return value
    if annotation is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "yes", "on", "1", "false", "no", "off", "0"):
            return value.lower() in ("true", "yes", "on", "1")
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    if annotation is int:
        if isinstance(value, bool):
            raise ConfigError(f"{where}: expected a whole number, got {value!r}")
        if isinstance(value, int):
            return value
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
        raise ConfigError(f"{where}: expected a whole number, got {value!r}")
    if annotation is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    if annotation is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{where}: expected text, got {value!r}")
    if origin in (list, tuple) or annotation in (list, tuple):
        if isinstance(value, (list, tuple)):
            item = typing.get_args(annotation)
            if item and origin is list:
                return [_coerce(v, item[0], f"{where}[{i}]") for i, v in enumerate(value)]
            return list(value) if origin is list or annotation is list else tuple(value)
        raise ConfigError(f"{where}: expected a list, got {value!r}")
    if origin is dict or annotation is dict:
        if isinstance(value, Mapping):
            return dict(value)
        raise ConfigError(f"{where}: expected a mapping, got {value!r}")
    return value


def build_options(cls: type[T], values: Mapping[str, Any] | None, where: str) -> T:
    """Build the options dataclass ``cls`` from ``values``.

    :param where: names the block in messages, e.g. ``views.midi``.
    :raises ConfigError: ``views.midi: unknown option 'chanel' (did you mean 'channel'?)``, or a
        value of the wrong type, or a missing required option.
    """
    values = dict(values or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    hints = typing.get_type_hints(cls)
    for key in values:
        if key not in fields:
            raise ConfigError(f"{where}: unknown option {key!r}{_did_you_mean(key, fields)}")
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}") for k, v in values.items()}
    try:
        return cls(**kwargs)
    except TypeError as e:
        missing = [
            n
            for n, f in fields.items()
            if n not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        ]
        raise ConfigError(f"{where}: missing option {', '.join(map(repr, missing))}") from e
    except (ValueError, ConfigError) as e:  # __post_init__ validation in the options class
        raise ConfigError(f"{where}: {e}") from e


def parse_argument_options(argument: str | None) -> dict[str, str]:
    """``"sensors=2,index=1"`` → ``{"sensors": "2", "index": "1"}`` (the ``name:argument`` of a
    sensor or view SPEC). Values stay text; ``build_options`` converts them."""
    if not argument:
        return {}
    out: dict[str, str] = {}
    for part in argument.split(","):
        key, sep, value = part.partition("=")
        if not sep or not key.strip():
            if ":" in part or part.replace(".", "").isdigit():
                raise ConfigError(
                    f"{part!r} is not an option: this takes key=value options (e.g. target={part}), not a bare "
                    "HOST:PORT"
                )
            raise ConfigError(
                f"{part!r} is not an option: expected key=value, as in {argument.replace(part, part + '=VALUE', 1)!r}"
            )
        out[key.strip()] = value.strip()
    return out


# The YAML readers live in kuatro.support.yamlfile; these names stay importable from here.
from kuatro.support.yamlfile import read_yaml_text, yaml_error_message  # noqa: E402,F401
