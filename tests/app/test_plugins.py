"""Plugin discovery: built-in folder, extra folders, entry points (mocked and real)."""

from __future__ import annotations

import importlib.metadata as md
import sys
import textwrap
import types
from pathlib import Path

import pytest

from nfp import plugins, registry
from nfp.errors import PluginError


def test_builtin_plugins_are_registered_with_their_source():
    plugins.discover()
    for kind, name in [("relation", "paper"), ("relation", "reference"), ("relation", "exact"),
                       ("relation", "none"), ("noise", "handheld"), ("noise", "none"),
                       ("material", "procedural")]:
        entry = {e.name: e for e in registry.registry(kind).entries()}[name]
        assert entry.source == "builtin"


def test_every_builtin_plugin_has_its_config():
    """plugins/<kind>/<name>.py <-> conf/<kind>/<name>.yaml with name: <name>."""
    conf = plugins.builtin_config_dir()
    for py in sorted(plugins.PLUGINS_DIR.glob("*/*.py")):
        if py.name.startswith("_"):
            continue
        yaml = conf / py.parent.name / f"{py.stem}.yaml"
        assert yaml.is_file(), f"{py} has no config {yaml}"
        assert f"name: {py.stem}" in yaml.read_text()


def write_plugin_dir(root: Path, name: str) -> Path:
    """A plugin folder with a relation variant ``name`` that returns a constant map."""
    (root / "relation").mkdir(parents=True)
    (root / "conf" / "relation").mkdir(parents=True)
    (root / "relation" / f"{name}.py").write_text(textwrap.dedent(f"""
        import torch
        from nfp.registry import register
        from nfp.physics.relation import RelationExtractor

        @register("relation", "{name}")
        class Constant(RelationExtractor):
            def __init__(self, value: float = 0.25, **kw) -> None:
                super().__init__(**kw)
                self.value = value

            def relation_map(self, near, far, gain, cos_n, cos_f, cos_gap):
                r = torch.full_like(near[:, :1], self.value)
                return r, r.clone()
    """))
    (root / "conf" / "relation" / f"{name}.yaml").write_text(f"name: {name}\nvalue: 0.25\n")
    return root


def test_plugin_folder_is_loaded_once(tmp_path):
    root = write_plugin_dir(tmp_path / "p", "tmp_constant_a")
    try:
        conf_dirs = plugins.discover([root])
        assert (root / "conf").resolve() in conf_dirs
        plugins.discover([root])  # idempotent: no duplicate-registration error
        entry = {e.name: e for e in registry.registry("relation").entries()}["tmp_constant_a"]
        assert entry.source == f"dir:{root.resolve()}"
    finally:
        registry.registry("relation").unregister("tmp_constant_a")


def test_plugin_folder_errors(tmp_path):
    with pytest.raises(PluginError, match="does not exist"):
        plugins.discover([tmp_path / "missing"])
    (tmp_path / "gizmos").mkdir()
    with pytest.raises(PluginError, match="not a known plugin kind"):
        plugins.discover([tmp_path])
    broken = tmp_path / "b"
    (broken / "relation").mkdir(parents=True)
    (broken / "relation" / "oops.py").write_text("raise RuntimeError('boom')\n")
    with pytest.raises(PluginError, match=r"oops.py: plugin failed to import: RuntimeError: boom"):
        plugins.discover([broken])


def test_a_plugin_imports_a_sibling_that_sorts_after_it(tmp_path):
    """Plugin files are modules of a package: a_child.py imports z_base.py (loaded after
    it in name order) relatively, and the built-in noise 'none' imports 'handheld'."""
    root = tmp_path / "sib"
    (root / "noise").mkdir(parents=True)
    (root / "noise" / "a_child.py").write_text(textwrap.dedent("""
        from nfp.registry import register
        from .z_base import Base

        @register("noise", "tmp_child")
        class Child(Base):
            pass
    """))
    (root / "noise" / "z_base.py").write_text(textwrap.dedent("""
        from nfp.registry import register

        @register("noise", "tmp_base")
        class Base:
            level = 3
    """))
    try:
        plugins.discover([root])
        child, base = registry.get("noise", "tmp_child"), registry.get("noise", "tmp_base")
        assert issubclass(child, base) and child.level == 3
        assert {e.name: e.source for e in registry.registry("noise").entries()}[
            "tmp_child"] == f"dir:{root.resolve()}"
        from nfp_plugins.builtin.noise.handheld import HandheldNoise

        assert issubclass(registry.get("noise", "none"), HandheldNoise)
    finally:
        for name in ("tmp_child", "tmp_base"):
            registry.registry("noise").unregister(name)


def test_a_broken_sibling_is_named_in_the_error(tmp_path):
    root = tmp_path / "bad"
    (root / "noise").mkdir(parents=True)
    (root / "noise" / "a_user.py").write_text("from .b_broken import X\n")
    (root / "noise" / "b_broken.py").write_text("X = 1 / 0\n")
    with pytest.raises(PluginError, match=r"b_broken.py: plugin failed to import: "
                                          r"ZeroDivisionError"):
        plugins.discover([root])
    (root / "noise" / "b_broken.py").write_text("def broken(:\n")
    with pytest.raises(PluginError, match=r"b_broken.py: plugin failed to import: SyntaxError"):
        plugins.discover([root])


class FakeEntryPoint:
    def __init__(self, name: str, target: object, value: str = "fake.module:obj") -> None:
        self.name, self.value, self._target = name, value, target
        self.dist = types.SimpleNamespace(name="fake-dist")

    def load(self) -> object:
        return self._target


def mock_entry_points(monkeypatch, eps: list[FakeEntryPoint]) -> None:
    monkeypatch.setattr(plugins.md, "entry_points",
                        lambda group: eps if group == plugins.ENTRY_POINT_GROUP else [])


def test_mocked_entry_point_registers_and_adds_config(monkeypatch, tmp_path):
    conf = tmp_path / "epconf"
    (conf / "noise").mkdir(parents=True)
    (conf / "noise" / "ep_noise.yaml").write_text("name: ep_noise\n")

    def register_all() -> None:
        registry.register("noise", "ep_noise")(type("EpNoise", (), {}))

    register_all.NFP_CONFIG_DIR = conf
    mock_entry_points(monkeypatch, [FakeEntryPoint("ep", register_all)])
    try:
        dirs = plugins.discover()
        entry = {e.name: e for e in registry.registry("noise").entries()}["ep_noise"]
        assert entry.source == "entrypoint:fake-dist:ep"
        assert conf.resolve() in dirs
    finally:
        registry.registry("noise").unregister("ep_noise")


def test_discovery_scope_forgets_the_folders_found_inside(tmp_path):
    root = tmp_path / "scoped"
    (root / "conf" / "noise").mkdir(parents=True)
    before = plugins.discover()
    with plugins.discovery_scope():
        assert (root / "conf").resolve() in plugins.discover([root])
    assert plugins.discover() == before


def test_entry_point_spec_violations(monkeypatch):
    def nothing() -> None:
        pass

    mock_entry_points(monkeypatch, [FakeEntryPoint("empty", nothing)])
    with pytest.raises(PluginError, match=r"entry point fake-dist:empty .* registered no plugins"):
        plugins.discover()

    future = types.ModuleType("future_plugin")
    future.NFP_PLUGIN_API = 99
    mock_entry_points(monkeypatch, [FakeEntryPoint("future", future)])
    with pytest.raises(PluginError, match="plugin API 99"):
        plugins.discover()

    mock_entry_points(monkeypatch, [FakeEntryPoint("num", 42)])
    with pytest.raises(PluginError, match="neither a module nor a callable"):
        plugins.discover()


def test_real_entry_point_metadata_is_found(tmp_path, monkeypatch):
    """A dist-info on sys.path is seen by importlib.metadata (what pip install creates)."""
    write_fake_distribution(tmp_path, "nfp_fake_ep")
    monkeypatch.syspath_prepend(str(tmp_path))
    eps = [ep for ep in md.entry_points(group="nfp.plugins") if ep.name == "fake"]
    assert eps and eps[0].value == "nfp_fake_ep"
    sys.modules.pop("nfp_fake_ep", None)


def write_fake_distribution(site: Path, module: str) -> None:
    """A pip-installed-looking package ``module`` exposing a noise plugin and its config."""
    pkg = site / module
    (pkg / "conf" / "noise").mkdir(parents=True)
    (pkg / "__init__.py").write_text(textwrap.dedent("""
        from nfp.registry import register
        NFP_PLUGIN_API = 1

        @register("noise", "ep_shift")
        class Shift:
            '''Ideal captures plus a constant offset.'''
            def __init__(self, offset: float = 0.1) -> None:
                self.offset = offset

            def __call__(self, svbrdf, near, far, lamp_intensity, generator):
                raise NotImplementedError('only selected, never run, in the tests')
    """))
    (pkg / "conf" / "noise" / "ep_shift.yaml").write_text("name: ep_shift\noffset: 0.1\n")
    dist = site / f"{module}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[nfp.plugins]\nfake = {module}\n")
