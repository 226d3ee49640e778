"""Checks of the values a user gives Kuatro: numbers, ports, hosts, output files and optional
dependencies, in one place for every command and the installation file (issue 11).

Each check raises ``ConfigError`` with one line that names the option and what is wrong, so
that a command checks everything before any work starts and the CLI exits with status 2. The
``*_arg`` functions are argparse ``type=`` converters (``argparse.ArgumentTypeError``), for
options whose value alone says whether it is right.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import shutil
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from kuatro.errors import ConfigError
from kuatro.support.atomic import check_writable

T = TypeVar("T")
MAX_SEED = 2**32 - 1  # numpy's legacy seeding (and many plugins) take 32-bit seeds


# ------------------------------------------------------------------------------- numbers


def positive_number(value: Any, what: str) -> float:
    """A finite number > 0 (seconds, rates, speeds)."""
    number = _number(value, what)
    if not (math.isfinite(number) and number > 0):
        raise ConfigError(f"{what} {value!r}: expected a number > 0")
    return number


def seed(value: Any, what: str = "--seed") -> int:
    """A whole number 0 … 2³²−1 (numpy refuses negative seeds)."""
    if isinstance(value, bool):
        raise ConfigError(f"{what} {value!r}: expected a whole number from 0 to {MAX_SEED}")
    try:
        number = int(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} {value!r}: expected a whole number from 0 to {MAX_SEED}") from None
    if isinstance(value, float) and value != number or not 0 <= number <= MAX_SEED:
        raise ConfigError(f"{what} {value!r}: expected a whole number from 0 to {MAX_SEED}")
    return number


def port(value: Any, what: str = "port", *, allow_zero: bool = False) -> int:
    """A UDP/TCP port 1 … 65535 (0, "any free port", only where ``allow_zero``: a listen address)."""
    low = 0 if allow_zero else 1
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise ConfigError(f"{what} {value!r}: expected a port from {low} to 65535")
    try:
        number = int(value)
    except ValueError:
        raise ConfigError(f"{what} {value!r}: expected a port from {low} to 65535") from None
    if not low <= number <= 65535:
        raise ConfigError(f"{what} {value!r}: expected a port from {low} to 65535")
    return number


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool):
        raise ConfigError(f"{what} {value!r}: expected a number")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(f"{what} {value!r}: expected a number") from None


def installation_key(value: Any, what: str = "--key") -> str | None:
    """An installation key (SPEC.md §9): None, or 1 to 256 characters that are not all blanks."""
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip() or len(value) > 256:
        raise ConfigError(f"{what}: expected a secret word (1 to 256 characters)")
    return value


# ------------------------------------------------------------------------ network addresses


def host_port(text: str, what: str, *, default_host: str = "127.0.0.1", listen: bool = False) -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT``, ``PORT``, ``[v6]:PORT``) → ``(host, port)``, the port in
    range (0 only for a ``listen`` address). The host is not resolved here (``resolvable``)."""
    if not isinstance(text, str):
        raise ConfigError(f"{what} {text!r}: expected HOST:PORT")
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "", text
    host = host.strip("[]") or default_host
    try:
        number = int(port_text.strip())
    except ValueError:
        raise ConfigError(f"{what} {text!r}: expected HOST:PORT") from None
    low = 0 if listen else 1
    if not low <= number <= 65535:
        raise ConfigError(f"{what} {text!r}: port {number} out of range (expected {low} to 65535)")
    return host, number


def resolvable(host: str, port_number: int, what: str) -> tuple[str, int]:
    """The first address ``host`` resolves to, or a ``ConfigError`` naming the host."""
    try:
        info = socket.getaddrinfo(host, port_number, 0, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as e:
        reason = getattr(e, "strerror", None) or str(e)
        raise ConfigError(f"{what}: cannot resolve host {host!r}: {reason}") from None
    address = info[0][4]
    return str(address[0]), int(address[1])


def destination(text: str, what: str) -> tuple[str, int]:
    """A ``HOST:PORT`` to send to: port 1 … 65535 and a host that resolves (the name is kept)."""
    host, number = host_port(text, what)
    resolvable(host, number, f"{what} {text}")
    return host, number


# ------------------------------------------------------------------------------ output files


def output_file(path: str | Path, what: str) -> Path:
    """Check before any work that ``path`` can be written (not a folder, its folder exists and
    is writable): a mistake here should cost a second, not a performance."""
    try:
        return check_writable(path)
    except OSError as e:
        raise ConfigError(f"{what} {path}: cannot write: {e.strerror or e}") from None


#: The PyPI package of an optional module, where its name differs.
PACKAGES = {"rtmidi": "python-rtmidi", "fluidsynth": "pyfluidsynth", "jack": "JACK-Client"}


def install_words(extra: str, module: str) -> str:
    """How to install an extra, in words right for a checkout and for an installed Kuatro
    alike: Kuatro is installed from its checkout (``pip install '.[midi]'``), no registry has it."""
    return f"pip install '.[{extra}]' in Kuatro's checkout (or pip install {PACKAGES.get(module, module)})"


def require_module(module: str, what: str, extra: str) -> None:
    """An optional Python dependency, or one line saying which extra installs it."""
    if importlib.util.find_spec(module) is None:
        raise ConfigError(f"{what} needs {module}, which is not installed: {install_words(extra, module)}")


def require_program(program: str, what: str, install: str) -> str:
    """An external program on PATH, or one line saying how to install it."""
    found = shutil.which(program)
    if found is None:
        raise ConfigError(f"{what} needs the {program} program, which is not on PATH: {install}")
    return found


# ------------------------------------------------------------------------------ argparse


def arg(check: Callable[[Any, str], T]) -> Callable[[str], T]:
    """An argparse ``type=`` from a check: ``type=arg(positive_number)``."""

    def convert(text: str) -> T:
        try:
            return check(text, "")
        except ConfigError as e:
            raise argparse.ArgumentTypeError(str(e).strip()) from None

    convert.__name__ = getattr(check, "__name__", "value")
    return convert


positive_arg = arg(positive_number)
seed_arg = arg(seed)
