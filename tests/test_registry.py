"""The plugin core: registries, duplicates, misspelled hooks, documented hooks."""

from __future__ import annotations

import inspect

import pytest

from kuatro import hookimpl, hookspecs
from kuatro.errors import PluginError
from kuatro.registry import load_plugins
from kuatro.view import View


class EchoView(View):
    name = "osc"  # clashes with the built-in
    description = "test"


class Duplicate:
    @hookimpl
    def register_views(self, register):
        register(EchoView)


class Misspelled:
    @hookimpl
    def register_veiws(self, register):
        pass


def test_builtins_are_registered():
    plugins = load_plugins(entry_points=False)
    assert {"simulated", "replay", "kinect2"} <= set(plugins.sensors)
    assert {"osc"} <= set(plugins.views)


def test_a_duplicate_name_names_both_plugins():
    with pytest.raises(PluginError, match=r"view 'osc' is registered twice: by kuatro\.plugins\.views\.osc and by"):
        load_plugins(entry_points=False, extra=(Duplicate(),))


def test_a_misspelled_hook_is_a_start_up_error():
    with pytest.raises(PluginError, match="register_veiws"):
        load_plugins(entry_points=False, extra=(Misspelled(),))


def test_plugins_dir_loads_one_off_modules(tmp_path):
    (tmp_path / "my_view.py").write_text(
        "import kuatro\nfrom kuatro.view import View\n"
        "class Blink(View):\n    name = 'blink'\n    description = 'blinks'\n"
        "@kuatro.hookimpl\ndef register_views(register):\n    register(Blink)\n"
    )
    assert "blink" in load_plugins([tmp_path], entry_points=False).views


def test_an_unknown_plugin_lists_the_known_ones():
    plugins = load_plugins(entry_points=False)
    with pytest.raises(PluginError, match=r"unknown sensor 'kinect3' \(known: .*kinect2"):
        plugins.make_sensor("kinect3")


def test_every_hook_is_documented_with_its_parameters():
    for name, spec in inspect.getmembers(hookspecs, inspect.isfunction):
        if not hasattr(spec, "kuatro_spec"):
            continue
        doc = inspect.getdoc(spec) or ""
        assert doc, f"hook {name} has no docstring"
        for param in inspect.signature(spec).parameters:
            assert f":param {param}:" in doc, f"hook {name} does not document {param}"


def test_every_registration_hook_is_implemented_by_a_builtin():
    plugins = load_plugins(entry_points=False)
    for hook in ("register_sensors", "register_views", "register_commands"):
        assert getattr(plugins.pm.hook, hook).get_hookimpls(), hook
