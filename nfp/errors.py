"""User-facing errors.

Everything the user can cause (a bad file, a bad option, an unusable capture) raises an
:class:`NfpError`. The command line prints its message as one line and exits non-zero;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable
from pathlib import Path


class NfpError(Exception):
    """Base class of errors caused by input or configuration, not by a bug."""


class InputError(NfpError):
    """A file (or in-memory input) that cannot be used, with the reason.

    Args:
        path: the offending file, or ``None`` for in-memory data.
        problem: what is wrong, as a short phrase.
    """

    def __init__(self, path: str | Path | None, problem: str) -> None:
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path is not None else problem)


class ConfigError(NfpError):
    """An option that does not exist or has an unusable value."""


class PluginError(NfpError):
    """A plugin that cannot be loaded or does not follow the plugin spec."""


def check_choice(key: str, value: object, options: Iterable[object]) -> None:
    """Refuse a config value that is not one of ``options``, in one line naming ``key``."""
    options = list(options)
    if value not in options:
        raise ConfigError(f"{key} must be one of {', '.join(map(str, options))}, got '{value}'")


def exit_on_error(program: str, main: Callable[[], object]) -> None:
    """Run a script's ``main``: an :class:`NfpError` becomes one line ``PROGRAM: error:
    MESSAGE`` on stderr and exit status 2, without a traceback (the ``benchmarks/``
    scripts)."""
    try:
        main()
    except NfpError as exc:
        print(f"{program}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
