"""Named registries of swappable components.

Each kind of component (``relation``, ``denoiser``, ...) has one :class:`Registry`.
Plugins add themselves with the :func:`register` decorator::

    from nfp.registry import register

    @register("relation", "mine")
    class MyRelation: ...

and configs select them by name (``relation=mine`` picks ``conf/relation/mine.yaml``,
whose ``name: mine`` is the registry key). Registering a name twice is an error, and
asking for an unknown name lists the known ones. Which plugin modules get imported is
decided by :mod:`nfp.plugins`, never by import side effects scattered through nfp.
"""

from __future__ import annotations

import contextlib
import inspect
from collections.abc import Callable, Iterator, Mapping
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any, TypeVar

from nfp.errors import ConfigError, NfpError

KINDS: tuple[str, ...] = (
    "task",
    "registration",
    "denoiser",
    "relation",
    "predictor",
    "baseline",
    "material",
    "noise",
    "metric",
    "exporter",
    "refiner",
)

T = TypeVar("T")

# Where the plugin being imported comes from ("builtin", "dir:/path", "entrypoint:pkg");
# set by nfp.plugins while it imports a plugin module, so entries know their origin.
_SOURCE: ContextVar[str] = ContextVar("nfp_plugin_source", default="nfp")


class UnknownPluginError(NfpError, KeyError):
    """An unknown registry name; the message lists the known names."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class DuplicatePluginError(NfpError, ValueError):
    """A name registered twice in the same registry."""


@dataclass(frozen=True)
class Entry:
    """One registered component."""

    kind: str
    name: str
    obj: Any
    source: str


class Registry:
    """A name -> component table for one kind of component."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Entry] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator registering a class or function under ``name``."""

        def deco(obj: T) -> T:
            if name in self._entries:
                prev = self._entries[name]
                raise DuplicatePluginError(
                    f"{self.kind} '{name}' is already registered (from {prev.source}); "
                    f"refusing to replace it with {_qualname(obj)} from {_SOURCE.get()}"
                )
            self._entries[name] = Entry(self.kind, name, obj, _SOURCE.get())
            return obj

        return deco

    def get(self, name: str) -> Any:
        """The component registered as ``name``."""
        try:
            return self._entries[name].obj
        except KeyError:
            known = ", ".join(sorted(self._entries)) or "(none registered)"
            raise UnknownPluginError(
                f"unknown {self.kind} '{name}'; known {self.kind} plugins: {known}"
            ) from None

    def build(self, cfg: Mapping[str, Any] | None, **extra: Any) -> Any:
        """Instantiate the component a config node selects.

        Args:
            cfg: mapping with ``name`` (the registry key) and the constructor's keyword
                parameters.
            extra: run-time arguments that are not configuration (shapes, devices).

        Raises:
            ConfigError: when ``name`` is missing or a parameter is unknown or missing,
                naming the parameter and listing the valid ones.
        """
        params = dict(cfg or {})
        if "name" not in params:
            raise ConfigError(f"{self.kind} config has no 'name' key: {params}")
        name = params.pop("name")
        factory = self.get(name)
        params.update(extra)
        try:
            inspect.signature(factory).bind(**params)
        except TypeError as exc:
            sig = inspect.signature(factory)
            valid = ", ".join(p for p in sig.parameters if p not in extra) or "(none)"
            raise ConfigError(
                f"{self.kind}={name}: {exc}; its parameters are: {valid}"
            ) from None
        return factory(**params)

    def names(self) -> list[str]:
        return sorted(self._entries)

    def entries(self) -> list[Entry]:
        return [self._entries[n] for n in self.names()]

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __len__(self) -> int:
        return len(self._entries)

    def unregister(self, name: str) -> None:
        """Remove an entry (used by tests that register throw-away plugins)."""
        self._entries.pop(name, None)


REGISTRIES: dict[str, Registry] = {kind: Registry(kind) for kind in KINDS}


def registry(kind: str) -> Registry:
    """The registry of ``kind``; unknown kinds list the known ones."""
    try:
        return REGISTRIES[kind]
    except KeyError:
        raise UnknownPluginError(
            f"unknown plugin kind '{kind}'; known kinds: {', '.join(KINDS)}"
        ) from None


def register(kind: str, name: str) -> Callable[[T], T]:
    """Decorator: register the decorated object as ``kind`` plugin ``name``."""
    return registry(kind).register(name)


def get(kind: str, name: str) -> Any:
    return registry(kind).get(name)


def build(kind: str, cfg: Mapping[str, Any] | None, **extra: Any) -> Any:
    return registry(kind).build(cfg, **extra)


def all_entries() -> Iterator[Entry]:
    for kind in KINDS:
        yield from REGISTRIES[kind].entries()


@contextlib.contextmanager
def plugin_source(source: str) -> Iterator[None]:
    """Attribute registrations made inside the block to ``source``."""
    token = _SOURCE.set(source)
    try:
        yield
    finally:
        _SOURCE.reset(token)


def _qualname(obj: object) -> str:
    mod = getattr(obj, "__module__", "?")
    return f"{mod}.{getattr(obj, '__qualname__', repr(obj))}"
