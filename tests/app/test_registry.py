"""The registry: register, duplicates, unknown names, building from config."""

from __future__ import annotations

from collections.abc import Mapping

import pytest

from nfp import plugins, registry
from nfp.errors import ConfigError
from nfp.plugins import discover
from nfp.registry import DuplicatePluginError, Registry, UnknownPluginError


def test_register_get_and_source():
    reg = Registry("widget")

    @reg.register("a")
    class A:
        def __init__(self, size: int = 1) -> None:
            self.size = size

    assert reg.get("a") is A
    assert "a" in reg and len(reg) == 1
    assert reg.entries()[0].source == "nfp"
    with registry.plugin_source("dir:/somewhere"):
        reg.register("b")(A)
    assert {e.name: e.source for e in reg.entries()} == {"a": "nfp", "b": "dir:/somewhere"}


def test_duplicate_name_fails():
    reg = Registry("widget")
    reg.register("a")(object)
    with pytest.raises(DuplicatePluginError, match="widget 'a' is already registered"):
        reg.register("a")(dict)


def test_unknown_name_lists_known():
    reg = Registry("widget")
    reg.register("beta")(object)
    reg.register("alpha")(object)
    with pytest.raises(UnknownPluginError) as info:
        reg.get("gamma")
    assert str(info.value) == "unknown widget 'gamma'; known widget plugins: alpha, beta"
    assert isinstance(info.value, KeyError)
    with pytest.raises(UnknownPluginError, match="known kinds: task, registration"):
        registry.registry("gizmo")


def test_build_checks_parameters():
    reg = Registry("widget")

    @reg.register("a")
    class A:
        def __init__(self, size: int = 1, colour: str = "red") -> None:
            self.size, self.colour = size, colour

    assert reg.build({"name": "a", "size": 3}).size == 3
    with pytest.raises(ConfigError, match=r"widget=a: .*'sise'.*parameters are: size, colour"):
        reg.build({"name": "a", "sise": 3})
    with pytest.raises(ConfigError, match="no 'name' key"):
        reg.build({"size": 3})


def test_every_config_group_option_names_a_registered_plugin():
    """Each option file of a plugin kind's config group builds an existing registry entry,
    and each built-in plugin folder is a known kind with entries: a renamed plugin or a
    stray YAML fails here."""
    from omegaconf import OmegaConf

    from nfp._resources import CONF_DIR, PLUGINS_DIR
    from nfp.app import tasks  # noqa: F401  (registers the built-in tasks)

    discover()
    checked = 0
    for kind in registry.KINDS:
        group = CONF_DIR / kind
        for option in sorted(group.glob("*.yaml")) if group.is_dir() else []:
            name = OmegaConf.load(option).get("name")
            assert name in registry.registry(kind), f"{option}: '{name}' is not a {kind}"
            checked += 1
    assert checked >= 20
    for folder in sorted(p for p in PLUGINS_DIR.iterdir() if p.is_dir()
                         and not p.name.startswith(("_", "."))):
        assert folder.name in registry.KINDS, folder
        assert registry.registry(folder.name).names(), f"{folder}: nothing registered"


def test_plugin_configs_and_constructors_agree_on_every_default() -> None:
    """One value per plugin parameter: where a constructor has a default (``None``
    standing for the class's ``default_<name>`` when it has one), the parameter's
    ``conf/<kind>/<name>.yaml`` value is that default, so Python and the CLI agree."""
    import inspect

    import yaml

    from nfp._resources import CONF_DIR

    plugins.discover()
    checked, disagree = 0, []
    for kind in registry.KINDS:
        for file in sorted((CONF_DIR / kind).glob("*.yaml")) if (CONF_DIR / kind).is_dir() else []:
            node = yaml.safe_load(file.read_text()) or {}
            if node.get("name") not in registry.registry(kind):
                continue
            obj = registry.get(kind, node["name"])
            params = inspect.signature(obj).parameters
            for key, value in node.items():
                default = params[key].default if key in params else inspect.Parameter.empty
                if default is None:
                    default = getattr(obj, f"default_{key}", inspect.Parameter.empty)
                if default is inspect.Parameter.empty or (isinstance(value, str) and "${" in value):
                    continue  # required, given by the config only, or an interpolation
                default = dict(default) if isinstance(default, Mapping) else default
                default = list(default) if isinstance(default, tuple) else default
                checked += 1
                if default != value:
                    disagree.append(f"{kind}/{file.name}: {key}: {value!r} vs {default!r}")
    assert checked > 50 and disagree == []
