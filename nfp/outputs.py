"""All-or-nothing run outputs.

A task writes its files into a hidden staging folder inside the run directory; only
when it finishes are they moved (``os.replace``, atomic on one filesystem) to their
final names. A failing task leaves no partial outputs, and a run never replaces the
files of an earlier run in the same directory.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from types import TracebackType

from nfp.errors import NfpError


class StagedOutputs:
    """Context manager collecting a run's output files.

    Example::

        with StagedOutputs(out_dir) as out:
            write_exr(out.path("near.exr"), near)
        # near.exr appears in out_dir only here, and only if nothing raised
    """

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=self.out_dir))

    def path(self, relative: str | Path) -> Path:
        """Where to write ``relative`` now (its parent folders are created)."""
        p = self.staging / relative
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def files(self) -> list[Path]:
        return sorted(p.relative_to(self.staging) for p in self.staging.rglob("*") if p.is_file())

    def commit(self) -> list[Path]:
        """Move every staged file to its final place; refuse to replace existing files."""
        rels = self.files()
        clashes = [str(self.out_dir / r) for r in rels if (self.out_dir / r).exists()]
        if clashes:
            raise NfpError(
                f"{clashes[0]} already exists from an earlier run (and {len(clashes) - 1} more);"
                " nfp never overwrites a run: choose another hydra.run.dir"
            )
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
