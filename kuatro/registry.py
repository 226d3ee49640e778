"""Loading plugins and building the registries of sensors, calibrations, views and pieces."""

from __future__ import annotations

import importlib
import importlib.util
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pluggy

from kuatro import hookspecs
from kuatro.calibration.base import Calibration
from kuatro.errors import PluginError
from kuatro.sensor import Sensor
from kuatro.view import View

log = logging.getLogger(__name__)

DEFAULT_PLUGINS: tuple[str, ...] = (
    # Each built-in is an ordinary plugin module, in the order of the data path.
    "kuatro.plugins.sensors.simulated",
    "kuatro.plugins.sensors.replay",
    "kuatro.plugins.sensors.kinect2",
    "kuatro.plugins.sensors.webcam",
    "kuatro.plugins.sensors.osc_in",
    "kuatro.plugins.calibrations.kabsch",
    "kuatro.plugins.calibrations.regression",
    "kuatro.plugins.calibrations.ga",
    "kuatro.plugins.views.osc",
    "kuatro.plugins.views.midi",
    "kuatro.plugins.views.spatial",
    "kuatro.plugins.views.sound",
    "kuatro.plugins.views.monitor",
    "kuatro.plugins.views.lights.artnet",
    "kuatro.plugins.views.lights.sacn",
    "kuatro.plugins.builtin_pieces",
    "kuatro.commands.server",
    "kuatro.commands.client",
    "kuatro.commands.takes",
    "kuatro.commands.calibrate",
    "kuatro.commands.perform",
    "kuatro.commands.plugins",
)

ENTRY_POINT_GROUP = "kuatro"


@dataclass
class Plugins:
    """The registries, built once at start-up. ``owner`` maps ``(kind, name)`` to the plugin
    that registered it."""

    pm: pluggy.PluginManager
    sensors: dict[str, type[Sensor]] = field(default_factory=dict)
    calibrations: dict[str, type[Calibration]] = field(default_factory=dict)
    views: dict[str, type[View]] = field(default_factory=dict)
    pieces: dict[str, Path] = field(default_factory=dict)
    owner: dict[tuple[str, str], str] = field(default_factory=dict)

    def sensor(self, name: str) -> type[Sensor]:
        return self._lookup("sensor", self.sensors, name)

    def calibration(self, name: str) -> type[Calibration]:
        return self._lookup("calibration", self.calibrations, name)

    def view(self, name: str) -> type[View]:
        return self._lookup("view", self.views, name)

    def make_sensor(
        self, spec: str, *, client_id: str | None = None, seed: int = 0, options: dict[str, Any] | None = None
    ) -> Sensor:
        """A sensor from a SPEC (``simulated``, ``replay:PATH``, ``NAME:ARGUMENT``, SPEC.md §5)."""
        name, _, argument = spec.partition(":")
        cls = self.sensor(name)
        return cls(argument or None, options, client_id=client_id, seed=seed)

    def _lookup(self, kind: str, table: dict[str, Any], name: str) -> Any:
        try:
            return table[name]
        except KeyError:
            known = ", ".join(sorted(table)) or "none"
            raise PluginError(f"unknown {kind} {name!r} (known: {known})") from None


def _plugin_name(pm: pluggy.PluginManager, plugin: object) -> str:
    return pm.get_name(plugin) or getattr(plugin, "__name__", repr(plugin))


def _load_dir(directory: Path) -> list[tuple[str, object]]:
    """Import every ``*.py`` in ``directory`` as a one-off plugin module (datasette style)."""
    if not directory.is_dir():
        raise PluginError(f"--plugins-dir {directory}: not a directory")
    modules: list[tuple[str, object]] = []
    for path in sorted(directory.glob("*.py")):
        name = f"kuatro_local_plugin_{path.stem}"
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec and spec.loader
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except Exception as e:
            raise PluginError(f"{path}: failed to load plugin: {e}") from e
        modules.append((str(path), module))
    return modules


def load_plugins(
    plugins_dirs: tuple[Path, ...] | list[Path] = (),
    *,
    entry_points: bool = True,
    extra: tuple[object, ...] = (),
) -> Plugins:
    """Load the built-in plugins, the ``kuatro`` entry points, ``plugins_dirs`` and ``extra``
    (plugin objects, for tests), and build the registries.

    :raises PluginError: a plugin fails to import, implements a hook that does not exist, or
        registers a name that another plugin already registered.
    """
    pm = pluggy.PluginManager("kuatro")
    pm.add_hookspecs(hookspecs)
    for module_name in DEFAULT_PLUGINS:
        try:
            module = importlib.import_module(module_name)
        except ImportError as e:
            raise PluginError(f"built-in plugin {module_name} failed to import: {e}") from e
        pm.register(module, name=module_name)
    if entry_points:
        try:
            pm.load_setuptools_entrypoints(ENTRY_POINT_GROUP)
        except Exception as e:
            raise PluginError(f"a plugin from the {ENTRY_POINT_GROUP!r} entry point failed to load: {e}") from e
    for directory in plugins_dirs:
        for name, local in _load_dir(Path(directory)):
            pm.register(local, name=name)
    for plugin in extra:
        pm.register(plugin)
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as e:
        raise PluginError(f"{e} (misspelled hook name?)") from e
    return build_registries(pm)


def build_registries(pm: pluggy.PluginManager) -> Plugins:
    """Run the registration hooks one plugin at a time, so that a duplicate names both owners."""
    plugins = Plugins(pm=pm)
    tables: dict[str, tuple[dict[str, Any], type]] = {
        "sensor": (plugins.sensors, Sensor),
        "calibration": (plugins.calibrations, Calibration),
        "view": (plugins.views, View),
    }
    hooks = {
        "sensor": pm.hook.register_sensors,
        "calibration": pm.hook.register_calibrations,
        "view": pm.hook.register_views,
    }
    for kind, hook in hooks.items():
        table, base = tables[kind]
        for impl in hook.get_hookimpls():
            owner = impl.plugin_name

            def register(cls: type, kind: str = kind, owner: str = owner) -> None:
                table, base = tables[kind]
                if not (isinstance(cls, type) and issubclass(cls, base)) or not getattr(cls, "name", ""):
                    raise PluginError(f"plugin {owner}: registered {cls!r}, not a named {base.__name__} subclass")
                _claim(plugins, kind, cls.name, owner)
                table[cls.name] = cls

            impl.function(register=register)
    for impl in pm.hook.register_pieces.get_hookimpls():
        owner = impl.plugin_name

        def register_piece(name: str, path: str | Path, owner: str = owner) -> None:
            _claim(plugins, "piece", name, owner)
            plugins.pieces[name] = Path(path)

        impl.function(register=register_piece)
    return plugins


def _claim(plugins: Plugins, kind: str, name: str, owner: str) -> None:
    previous = plugins.owner.get((kind, name))
    if previous is not None:
        raise PluginError(f"{kind} {name!r} is registered twice: by {previous} and by {owner}")
    plugins.owner[(kind, name)] = owner
