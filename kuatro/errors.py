"""The errors Kuatro raises. Library code raises these with precise messages; only the CLI
turns them into one friendly line and exit status 2."""

from __future__ import annotations


class KuatroError(Exception):
    """Base of every error that a user can fix (bad input, bad file, missing hardware)."""


class ConfigError(KuatroError):
    """An installation file, option or command-line value is invalid."""


class PluginError(KuatroError):
    """A plugin is missing, duplicated, misspelled or failed to load."""


class CalibrationError(KuatroError):
    """A calibration file is invalid, or a calibration could not be computed."""


class TakeError(KuatroError):
    """A take (recording) is unreadable or invalid."""


class SensorUnavailable(KuatroError):
    """A sensor cannot start here (missing hardware, driver, OS or optional dependency)."""


class PieceError(KuatroError):
    """A piece script is broken: the message names the file, the line and what is wrong."""


class BadInput(KuatroError):
    """One message from the network is invalid. ``kind`` groups them for counting and logging."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail
