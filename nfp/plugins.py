"""Explicit, deterministic plugin discovery.

Three sources, loaded in this order (each file or entry point once per process):

1. the built-in folder ``plugins/<kind>/<name>.py`` (configs in ``conf/<kind>/``);
2. extra plugin folders, from ``plugin_dirs=[...]`` on the command line, the
   ``NFP_PLUGIN_DIRS`` environment variable (``os.pathsep``-separated) or the
   ``plugin_dirs`` config key. A folder mirrors the built-in layout: code in
   ``DIR/<kind>/<name>.py``, configs (optional) in ``DIR/conf/<kind>/<name>.yaml``;
3. pip-installed packages exposing the entry-point group ``nfp.plugins``.

Entry-point spec: the entry point names a module (which registers its plugins with
:func:`nfp.registry.register` when imported) or a zero-argument callable doing the same.
Either may define ``NFP_PLUGIN_API`` (must equal :data:`PLUGIN_API`) and
``NFP_CONFIG_DIR`` (a folder of config groups, added to Hydra's search path; by default
``conf/`` next to the module when it exists). An entry point that registers nothing, or
breaks the spec, is an error naming the distribution.

Plugin folders are Python packages: the built-in folder is ``nfp_plugins.builtin`` and
each extra folder ``nfp_plugins.dir_<hash of its path>`` (a package whose ``__path__`` is
the folder; each kind folder is a namespace subpackage). Every plugin file is imported by
the normal import system, so a plugin may import another one, in any order:
``from nfp_plugins.builtin.noise.handheld import HandheldNoise``. Files whose name starts
with ``_`` are not plugins but are importable the same way (shared helpers).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.machinery
import importlib.metadata as md
import importlib.util
import os
import sys
import types
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from nfp import registry
from nfp._resources import CONF_DIR, PLUGINS_DIR
from nfp.errors import PluginError

PLUGIN_API = 1
ENTRY_POINT_GROUP = "nfp.plugins"
ENV_VAR = "NFP_PLUGIN_DIRS"
PACKAGE = "nfp_plugins"  # parent package of every plugin folder


@dataclass
class _State:
    entry_points: set[str] = field(default_factory=set)
    config_dirs: list[Path] = field(default_factory=list)


_state = _State()


@contextmanager
def discovery_scope() -> Iterator[None]:
    """Forget, on leaving, the config folders and entry points discovered inside: a plugin
    folder tried in a test (or a notebook cell) does not stay on the search path of later
    runs. The plugins' registrations are the registry's and stay."""
    dirs, loaded = list(_state.config_dirs), set(_state.entry_points)
    try:
        yield
    finally:
        _state.config_dirs[:] = dirs
        _state.entry_points.clear()
        _state.entry_points.update(loaded)


def discover(plugin_dirs: Iterable[str | Path] = (), entry_points: bool = True) -> list[Path]:
    """Import every plugin of the three sources (idempotent).

    Args:
        plugin_dirs: extra plugin folders, in addition to ``NFP_PLUGIN_DIRS``.
        entry_points: also load the ``nfp.plugins`` entry points.

    Returns:
        Config folders to add to Hydra's search path, in discovery order (the
        built-in ``conf/`` is not included: it is the primary config path).
    """
    _load_folder(PLUGINS_DIR, "builtin")
    for d in [*env_plugin_dirs(), *plugin_dirs]:
        path = Path(d).expanduser().resolve()
        if not path.is_dir():
            raise PluginError(f"plugin folder {path} does not exist")
        _load_folder(path, f"dir:{path}")
        _add_config_dir(path / "conf")
    if entry_points:
        for ep in md.entry_points(group=ENTRY_POINT_GROUP):
            _load_entry_point(ep)
    return list(_state.config_dirs)


def env_plugin_dirs() -> list[str]:
    raw = os.environ.get(ENV_VAR, "")
    return [p for p in raw.split(os.pathsep) if p]


def search_path_override(config_dirs: Sequence[Path]) -> str | None:
    """A ``hydra.searchpath=[...]`` override adding ``config_dirs`` (``None`` if empty)."""
    if not config_dirs:
        return None
    items = ",".join(f"'file://{p}'" for p in config_dirs)
    return f"hydra.searchpath=[{items}]"


def override_plugin_dirs(overrides: Sequence[str]) -> list[str]:
    """``plugin_dirs`` given as an override (needed before Hydra composes)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    candidates = [a for a in overrides if a.lstrip("+~").startswith("plugin_dirs=")]
    if not candidates:
        return []
    parsed = OverridesParser.create().parse_overrides(candidates)[-1]
    value = parsed.value()
    return [str(v) for v in value] if isinstance(value, list) else [str(value)]


def builtin_config_dir() -> Path:
    return CONF_DIR


# ---- internals --------------------------------------------------------------------
def _add_config_dir(path: Path) -> None:
    path = path.resolve()
    if path.is_dir() and path not in _state.config_dirs and path != CONF_DIR:
        _state.config_dirs.append(path)


def _package(name: str, path: list[str]) -> types.ModuleType:
    """The package ``name`` (created and put in ``sys.modules`` on first use) whose
    submodules are looked up in ``path``."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.machinery.ModuleSpec(name, None, is_package=True)
    spec.submodule_search_locations = path
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    parent, _, child = name.rpartition(".")
    if parent:
        setattr(sys.modules[parent], child, module)
    return module


def _load_folder(root: Path, source: str) -> None:
    # A stable package name per folder (hash() is salted per process).
    tag = "builtin" if source == "builtin" else \
        f"dir_{hashlib.sha1(str(root).encode()).hexdigest()[:10]}"
    _package(PACKAGE, [])
    package = _package(f"{PACKAGE}.{tag}", [str(root)]).__name__
    importlib.invalidate_caches()  # a folder written since the last import is seen
    for kind_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        if kind_dir.name.startswith(("_", ".")) or kind_dir.name == "conf":
            continue
        if kind_dir.name not in registry.KINDS:
            raise PluginError(
                f"plugin folder {kind_dir} is not a known plugin kind; "
                f"known kinds: {', '.join(registry.KINDS)}"
            )
        for file in sorted(kind_dir.glob("*.py")):
            if not file.name.startswith("_"):
                _import(f"{package}.{kind_dir.name}.{file.stem}", file, root, source)


def _import(module_name: str, file: Path, root: Path, source: str) -> None:
    """Import one plugin file (once per process: the import system caches it)."""
    if module_name in sys.modules:
        return
    try:
        with registry.plugin_source(source):
            importlib.import_module(module_name)
    except registry.DuplicatePluginError:
        raise
    except Exception as exc:
        culprit = _failing_file(exc, root) or file
        raise PluginError(
            f"{culprit}: plugin failed to import: {type(exc).__name__}: {exc}"
        ) from exc


def _failing_file(exc: BaseException, root: Path) -> Path | None:
    """The file of ``root`` where ``exc`` arose (a plugin may have imported a sibling)."""
    if isinstance(exc, SyntaxError) and exc.filename:
        return Path(exc.filename)
    tb, found = exc.__traceback__, None
    while tb is not None:
        path = Path(tb.tb_frame.f_code.co_filename)
        if path.is_relative_to(root):
            found = path
        tb = tb.tb_next
    return found


def _load_entry_point(ep: md.EntryPoint) -> None:
    dist = getattr(ep, "dist", None)
    label = f"{dist.name if dist else '?'}:{ep.name}"
    if label in _state.entry_points:
        return
    before = sum(len(r) for r in registry.REGISTRIES.values())
    source = f"entrypoint:{label}"
    try:
        with registry.plugin_source(source):
            obj = ep.load()
            if not isinstance(obj, types.ModuleType):
                if not callable(obj):
                    raise PluginError(
                        f"entry point {label} ({ep.value}) is neither a module nor a callable"
                    )
                obj()
    except PluginError:
        raise
    except registry.DuplicatePluginError:
        raise
    except Exception as exc:
        raise PluginError(
            f"entry point {label} ({ep.value}) failed to load: {type(exc).__name__}: {exc}"
        ) from exc
    api = getattr(obj, "NFP_PLUGIN_API", PLUGIN_API)
    if api != PLUGIN_API:
        raise PluginError(
            f"entry point {label} targets nfp plugin API {api}; this nfp supports {PLUGIN_API}"
        )
    if sum(len(r) for r in registry.REGISTRIES.values()) == before:
        raise PluginError(f"entry point {label} ({ep.value}) registered no plugins")
    conf = getattr(obj, "NFP_CONFIG_DIR", None)
    if conf is None and isinstance(obj, types.ModuleType) and getattr(obj, "__file__", None):
        conf = Path(obj.__file__).parent / "conf"
        conf = conf if conf.is_dir() else None
    if conf is not None:
        conf = Path(conf)
        if not conf.is_dir():
            raise PluginError(f"entry point {label}: NFP_CONFIG_DIR {conf} is not a folder")
        _add_config_dir(conf)
    _state.entry_points.add(label)
