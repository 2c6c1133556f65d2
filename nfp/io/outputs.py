"""All-or-nothing run outputs.

A task writes its files into a hidden staging folder; only when it finishes are they
moved (``os.replace``, atomic on one filesystem) to their final names, or, for an output
that is a folder of its own (``whole=True``: one pair of a batch), the staging folder is
renamed to that folder in one step. A failing task leaves no partial outputs, and a run
never replaces the files of an earlier run in the same directory.

Staging folders are named ``.staging-<pid>@<host>-<random>``: one left behind by a
killed run (its process is gone) is removed by the next run that stages in the same
folder, and nothing ever reads from one.
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from nfp.errors import NfpError

STAGING_PREFIX = ".staging-"


def _owner(name: str) -> tuple[int, str] | None:
    """``(pid, host)`` of a staging folder's name, ``None`` for a name of another form."""
    head = name[len(STAGING_PREFIX):].rsplit("-", 1)[0]
    pid, _, host = head.partition("@")
    return (int(pid), host) if pid.isdigit() and host else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def clean_stale_staging(folder: str | Path) -> list[Path]:
    """Remove the staging folders in ``folder`` whose run has ended (killed mid-run).

    A folder staged by a live process of this host, or by another host (whose processes
    cannot be seen from here), is kept. Returns the folders removed.
    """
    folder, host = Path(folder), socket.gethostname()
    removed = []
    for p in folder.glob(f"{STAGING_PREFIX}*") if folder.is_dir() else ():
        owner = _owner(p.name)
        if owner is not None and (owner[1] != host or _alive(owner[0])):
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed


def overwrite_error(first: str | Path, more: int = 0) -> NfpError:
    """The refusal to replace an earlier run's output ``first`` (and ``more`` others)."""
    also = f" (and {more} more)" if more else ""
    return NfpError(f"{first} already exists from an earlier run{also}; nfp never overwrites "
                    "a run: choose another hydra.run.dir")


def refuse_existing(out_dir: str | Path, names: Sequence[str]) -> None:
    """Raise :func:`overwrite_error` when ``out_dir`` already holds any of ``names`` (a
    task's preflight: refusing there, before the run writes anything, leaves an earlier
    run's folder as it was)."""
    earlier = [Path(out_dir) / n for n in names if (Path(out_dir) / n).exists()]
    if earlier:
        raise overwrite_error(earlier[0], len(earlier) - 1)


class StagedOutputs:
    """Context manager collecting a run's output files.

    Args:
        out_dir: where the outputs go.
        whole: ``out_dir`` is itself the output (it must not exist yet): it is staged
            beside it and appears by one rename, with every file or none.
        last: file names committed after all others (a completion marker such as
            ``report.json``) when ``out_dir`` is shared with other files.

    Example::

        with StagedOutputs(out_dir) as out:
            write_exr(out.path("near.exr"), near)
        # near.exr appears in out_dir only here, and only if nothing raised
    """

    def __init__(self, out_dir: str | Path, whole: bool = False,
                 last: Sequence[str] = ()) -> None:
        self.out_dir, self.whole, self.last = Path(out_dir), whole, tuple(last)
        parent = self.out_dir.parent if whole else self.out_dir
        parent.mkdir(parents=True, exist_ok=True)
        clean_stale_staging(parent)
        prefix = f"{STAGING_PREFIX}{os.getpid()}@{socket.gethostname()}-"
        self.staging = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))

    def path(self, relative: str | Path) -> Path:
        """Where to write ``relative`` now (its parent folders are created)."""
        p = self.staging / relative
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def files(self) -> list[Path]:
        return sorted((p.relative_to(self.staging) for p in self.staging.rglob("*")
                       if p.is_file()), key=lambda r: (str(r) in self.last, r))

    def commit(self) -> list[Path]:
        """Move every staged file to its final place; refuse to replace existing files."""
        rels = self.files()
        if self.whole:
            if self.out_dir.exists():
                raise overwrite_error(self.out_dir)
            os.rename(self.staging, self.out_dir)  # atomic: the folder appears whole
            return [self.out_dir / r for r in rels]
        clashes = [str(self.out_dir / r) for r in rels if (self.out_dir / r).exists()]
        if clashes:
            raise overwrite_error(clashes[0], len(clashes) - 1)
        final = []
        for rel in rels:
            dest = self.out_dir / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(self.staging / rel, dest)
            final.append(dest)
        shutil.rmtree(self.staging, ignore_errors=True)
        return final

    def __enter__(self) -> StagedOutputs:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if exc_type is None:
                self.commit()
        finally:
            shutil.rmtree(self.staging, ignore_errors=True)
