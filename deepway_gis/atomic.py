"""Safe outputs: write to a temporary file beside the target, rename into place when complete.

An interrupted or failing run never leaves a truncated file and never destroys an existing
one; an existing output is kept unless ``overwrite`` is given (the rio / ogr2ogr convention).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

from .errors import OutputError

# Files that make up one Shapefile "dataset"; all are moved together.
SHAPEFILE_PARTS = (".shp", ".shx", ".dbf", ".prj", ".cpg", ".qml")

# Inside ``all_or_nothing``: the (temporary folder, temporary path, target, overwrite) of
# each output written, renamed into place when the block ends.
_PENDING: ContextVar[list | None] = ContextVar("deepway_atomic_pending", default=None)


def sidecars(path: Path) -> list[Path]:
    """The files that one output name stands for (a Shapefile is several files)."""
    path = Path(path)
    if path.suffix.lower() == ".shp":
        return [path.with_suffix(ext) for ext in SHAPEFILE_PARTS]
    return [path]


def check_writable(paths: Sequence[Path | str], overwrite: bool) -> None:
    """Fail early, before any work, when an output exists or its folder cannot take it."""
    for p in paths:
        p = Path(p)
        if p.exists() and p.is_dir():
            raise OutputError(f"output {p} is a directory")
        if p.exists() and not overwrite:
            raise OutputError(f"output {p} exists; pass --overwrite to replace it")
        for part in sidecars(p)[1:]:  # a Shapefile's .qml may be a user's own style
            if part.exists() and not overwrite:
                raise OutputError(f"{part}, a file of the Shapefile output {p.name}, exists; pass --overwrite "
                                  "to replace it")
        check_folder(p.parent if str(p.parent) else Path("."))


def check_folder(folder: Path) -> None:
    """OutputError unless ``folder`` is an existing folder this process can write into."""
    if not folder.is_dir():
        raise OutputError(f"output folder {folder} {'is a file' if folder.exists() else 'does not exist'}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {folder} is not writable")


@contextmanager
def atomic_path(target: Path | str, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path with the target's suffix, in the target's folder.

    Write the whole output to it; on normal exit it replaces ``target`` (and, for a
    Shapefile, its sidecar files), or, inside ``all_or_nothing``, when that block ends; on
    any exception, including KeyboardInterrupt, the temporary files are removed and
    ``target`` is untouched.
    """
    target = Path(target)
    check_writable([target], overwrite)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    tmp = tmpdir / target.name
    pending = _PENDING.get()
    deferred = False
    try:
        yield tmp
        if not tmp.exists():
            raise OutputError(f"nothing was written for {target}")
        if pending is None:
            _replace(tmp, target, overwrite)
        else:
            pending.append((tmpdir, tmp, target, overwrite))
            deferred = True
    finally:
        if not deferred:
            shutil.rmtree(tmpdir, ignore_errors=True)


def _replace(tmp: Path, target: Path, overwrite: bool) -> None:
    if not overwrite and target.exists():
        raise OutputError(f"output {target} exists; pass --overwrite to replace it")
    for part in sidecars(tmp):
        dest = target.parent / part.name
        if part.exists():
            os.replace(part, dest)
        elif dest.exists() and dest != target:
            dest.unlink()  # a stale sidecar of the replaced Shapefile


@contextmanager
def all_or_nothing() -> Iterator[None]:
    """Outputs written through ``atomic_path`` inside this block are renamed into place
    together when it ends; if it raises (Ctrl-C included), none is and every temporary file
    is removed. For the several files of one run: an interrupted run leaves none of them."""
    pending: list = []
    token = _PENDING.set(pending)
    try:
        try:
            yield
        finally:
            _PENDING.reset(token)
        for _, _, target, overwrite in pending:
            check_writable([target], overwrite)
        for _, tmp, target, overwrite in pending:
            _replace(tmp, target, overwrite)
    finally:
        for tmpdir, *_ in pending:
            shutil.rmtree(tmpdir, ignore_errors=True)


def write_bytes(target: Path | str, data: bytes, overwrite: bool = False) -> None:
    with atomic_path(target, overwrite) as tmp:
        tmp.write_bytes(data)


def write_text(target: Path | str, text: str, overwrite: bool = False) -> None:
    write_bytes(target, text.encode("utf-8"), overwrite)
