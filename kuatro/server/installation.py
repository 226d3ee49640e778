"""Installation files: one YAML file that describes a room (``--config FILE``).

```yaml
listen: 0.0.0.0:7000              # where clients and views reach the server
key: a-long-random-word            # registrations must carry it (SPEC.md §9)
allowed_networks: [192.168.1.0/24] # senders outside these are dropped (empty: everyone)
calibration: room.calibration.yaml # relative to this file
grace_s: 1.0                       # keep a person's id through this much loss of tracking
reenter_s: 10.0                    # lost for less than this and back: her id again (0: never)
one_instant: true                  # views brought to the step's instant before fusing (false: fused as they are)
max_output_hz: 1000                # at most this many frames a second (the server steps on the sensors' frames)
view_bundles: false                # true: each view gets one OSC bundle per step instead of bare messages
view_registration: same-host      # any (default) | same-host | off: who may /registerView
view_targets: ["192.168.1.20:9000"] # OSC destinations, like --view
sensors:                           # sensors run inside the server process
  - simulated: {sensors: 2, index: 0}
views:                             # view plugins and their options
  - osc: {host: 192.168.1.20, port: 9001}
smoothing: {min_cutoff: 1.0, beta: 10.0, d_cutoff: 1.0}  # One Euro filter on the output (off when absent)
mappings:                          # the dancers to MIDI, OSC and DMX, no piece needed (SPEC §12)
  - {source: "height(HandRight, who=0)", range: [0.8, 2.1], cc: 1, channel: 0}
  - {source: "quantity_of_motion(who=0)", range: [0.05, 0.8], dmx: 1, universe: 0}
```

Command-line options override the file. Errors name the file, the line, the key and what is
expected.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from kuatro.errors import ConfigError, KuatroError
from kuatro.fusion.smoothing import SmoothingSettings
from kuatro.support.options import _did_you_mean
from kuatro.support.validate import destination, host_port
from kuatro.support.yamlfile import compose_yaml, construct, yaml_error_message

KEYS = (
    "key",
    "listen",
    "allowed_networks",
    "view_registration",
    "calibration",
    "grace_s",
    "reenter_s",
    "one_instant",
    "max_output_hz",
    "view_bundles",
    "view_targets",
    "sensors",
    "views",
    "smoothing",
    "recalibrate",
    "mappings",
)


@dataclass
class PluginSpec:
    """One entry of ``sensors:`` or ``views:``."""

    name: str
    options: dict[str, Any]
    where: str  # "file:line" for messages
    #: the line of each option (``templates``) and of each item of a list (``templates[1]``)
    lines: dict[str, int] = field(default_factory=dict)

    def build(self, cls: type, **kwargs: Any) -> Any:
        """Instantiate ``cls`` with these options; errors point at the file and line — of the
        option (or the list item, e.g. one template) the message names, when it names one."""
        try:
            return cls(options=self.options, **kwargs)
        except KuatroError as e:
            raise ConfigError(f"{self.at(str(e))}: {e}") from e

    def at(self, message: str) -> str:
        """``file:line`` of the most precise option that ``message`` names, else the entry's."""
        for key in sorted(self.lines, key=len, reverse=True):
            if re.search(rf"(^|[\s.:]){re.escape(key)}($|[\s:])", message):
                return f"{self.where.rsplit(':', 1)[0]}:{self.lines[key]}"
        return self.where


@dataclass
class MappingEntry:
    """One item of ``mappings:`` as written (``kuatro.piece.mappings`` reads it): its values,
    the file, the item's line and each key's line."""

    values: dict[str, Any]
    file: str
    line: int
    lines: dict[str, int] = field(default_factory=dict)


@dataclass
class Installation:
    source: Path | None = None
    listen: str | None = None
    key: str | None = None
    allowed_networks: list[str] = field(default_factory=list)
    view_registration: str = "any"
    calibration: Path | None = None
    grace_s: float | None = None
    reenter_s: float | None = None
    one_instant: bool = True  # kuatro.fusion.instant; False: each sensor's newest frame fused as it is
    max_output_hz: float | None = None
    view_bundles: bool = False
    view_targets: list[str] = field(default_factory=list)
    sensors: list[PluginSpec] = field(default_factory=list)
    views: list[PluginSpec] = field(default_factory=list)
    smoothing: SmoothingSettings | None = None
    recalibrate: str = "propose"
    mappings: list[MappingEntry] = field(default_factory=list)  # checked by the commands (kuatro.piece.mappings)


def _plain(node: yaml.Node, path: Path) -> Any:
    try:
        return construct(node)
    except yaml.YAMLError as e:
        raise ConfigError(yaml_error_message(path, e)) from e


def load_installation(path: str | Path) -> Installation:
    """Read and check an installation file. Raises ``ConfigError`` with file:line."""
    path = Path(path)
    root = compose_yaml(path, "installation file", ConfigError)
    inst = Installation(source=path)
    if root is None:
        return inst
    if not isinstance(root, yaml.MappingNode):
        raise ConfigError(f"{path}:{root.start_mark.line + 1}: expected a mapping of settings")

    def at(node: yaml.Node) -> str:
        return f"{path}:{node.start_mark.line + 1}"

    for key_node, value_node in root.value:
        key = key_node.value
        where = at(value_node)
        if key not in KEYS:
            raise ConfigError(f"{at(key_node)}: unknown key {key!r}{_did_you_mean(key, KEYS)}")
        value = _plain(value_node, path)
        if key == "key":
            if not isinstance(value, str) or not value.strip() or len(value) > 256:
                raise ConfigError(f"{where}: key: expected a secret word (1 to 256 characters)")
            inst.key = value
        elif key == "listen":
            if not isinstance(value, (str, int)):
                raise ConfigError(f"{where}: listen: expected HOST:PORT, got {value!r}")
            try:
                host_port(str(value), "listen", listen=True)
            except ConfigError as e:
                raise ConfigError(f"{where}: {e}") from None
            inst.listen = str(value)
        elif key == "allowed_networks":
            if not isinstance(value, list):
                raise ConfigError(f"{where}: allowed_networks: expected a list of networks like 192.168.1.0/24")
            for net in value:
                try:
                    ipaddress.ip_network(str(net), strict=False)
                except ValueError:
                    raise ConfigError(
                        f"{where}: allowed_networks: {net!r} is not a network like 192.168.1.0/24"
                    ) from None
            inst.allowed_networks = [str(n) for n in value]
        elif key == "one_instant":
            if not isinstance(value, bool):
                raise ConfigError(f"{where}: one_instant: expected true or false, got {value!r}")
            inst.one_instant = value
        elif key == "view_bundles":
            if not isinstance(value, bool):
                raise ConfigError(f"{where}: view_bundles: expected true or false, got {value!r}")
            inst.view_bundles = value
        elif key == "recalibrate":
            # YAML 1.1 (PyYAML) reads a bare off/on as false/true.
            value = "off" if value is False else "on" if value is True else value
            if value not in ("off", "propose", "on"):
                raise ConfigError(f"{where}: recalibrate: expected off, propose or on, got {value!r}")
            inst.recalibrate = value
        elif key == "view_registration":
            if value not in ("any", "same-host", "off"):
                raise ConfigError(f"{where}: view_registration: expected any, same-host or off, got {value!r}")
            inst.view_registration = value
        elif key == "calibration":
            if not isinstance(value, str):
                raise ConfigError(f"{where}: calibration: expected a file path, got {value!r}")
            inst.calibration = (path.parent / value) if not Path(value).is_absolute() else Path(value)
        elif key in ("grace_s", "max_output_hz"):
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0 < value < float("inf"):
                raise ConfigError(f"{where}: {key}: expected a positive number, got {value!r}")
            setattr(inst, key, float(value))
        elif key == "reenter_s":
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0 <= value < float("inf"):
                raise ConfigError(f"{where}: reenter_s: expected a number of seconds ≥ 0 (0: never), got {value!r}")
            inst.reenter_s = float(value)
        elif key == "view_targets":
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{where}: view_targets: expected a list of HOST:PORT")
            for target in value:
                try:
                    destination(target, "view_targets:")
                except ConfigError as e:
                    raise ConfigError(f"{where}: {e}") from None
            inst.view_targets = value
        elif key == "smoothing":
            if value is None:
                value = {}
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: smoothing: expected a mapping of min_cutoff, beta, d_cutoff")
            try:
                inst.smoothing = SmoothingSettings.from_mapping(value)
            except (ConfigError, TypeError) as e:
                raise ConfigError(f"{where}: {e}") from e
        elif key == "mappings":
            inst.mappings = _mapping_specs(value_node, at, path)
        else:  # sensors, views
            setattr(inst, key, _plugin_specs(value_node, key, at, path))
    return inst


def _mapping_specs(node: yaml.Node, at: Any, path: Path) -> list[MappingEntry]:
    """``mappings:``: a list of mappings, kept with the line of each (and of each key). The
    commands check them (``kuatro.piece.mappings``) before anything starts."""
    if not isinstance(node, yaml.SequenceNode):
        raise ConfigError(f"{at(node)}: mappings: expected a list of `- {{source: ..., cc: N}}`")
    entries = []
    for item in node.value:
        if not isinstance(item, yaml.MappingNode):
            raise ConfigError(
                f'{at(item)}: mappings: each item is a mapping like {{source: "height(HandRight)", cc: 1}}'
            )
        lines = {str(k.value): k.start_mark.line + 1 for k, _ in item.value}
        entries.append(MappingEntry(_plain(item, path), str(path), item.start_mark.line + 1, lines))
    return entries


def _plugin_specs(node: yaml.Node, key: str, at: Any, path: Path) -> list[PluginSpec]:
    """``- name: {options}`` items (or one mapping ``name: {options}``)."""
    if isinstance(node, yaml.MappingNode):
        items = [(k, v) for k, v in node.value]
    elif isinstance(node, yaml.SequenceNode):
        items = []
        for item in node.value:
            if isinstance(item, yaml.ScalarNode):
                items.append((item, None))
            elif isinstance(item, yaml.MappingNode) and len(item.value) == 1:
                items.append(item.value[0])
            else:
                raise ConfigError(f"{at(item)}: {key}: each item is `- NAME: {{options}}`")
    else:
        raise ConfigError(f"{at(node)}: {key}: expected a list of `- NAME: {{options}}`")
    specs = []
    for name_node, opts_node in items:
        opts = {} if opts_node is None else _plain(opts_node, path)
        if opts is None:
            opts = {}
        if not isinstance(opts, dict):
            raise ConfigError(f"{at(opts_node)}: {key}.{name_node.value}: options must be a mapping")
        lines: dict[str, int] = {}
        if isinstance(opts_node, yaml.MappingNode):
            for k, v in opts_node.value:
                lines[str(k.value)] = k.start_mark.line + 1
                if isinstance(v, yaml.SequenceNode):
                    for i, item in enumerate(v.value):
                        lines[f"{k.value}[{i}]"] = item.start_mark.line + 1
        specs.append(PluginSpec(str(name_node.value), opts, at(name_node), lines))
    return specs
