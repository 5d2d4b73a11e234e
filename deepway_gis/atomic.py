"""Safe outputs: write to a temporary file beside the target, rename into place when complete.

An interrupted or failing run never leaves a truncated file and never destroys an existing
one; an existing output is kept unless ``overwrite`` is given (the rio / ogr2ogr convention).
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

from .errors import OutputError

# Files that make up one Shapefile "dataset"; all are moved together.
SHAPEFILE_PARTS = (".shp", ".shx", ".dbf", ".prj", ".cpg", ".qml")

# Temporary folders are named ``.<target name>.<host>-<pid>.<random>.tmp``: a later run on the
# same host removes those whose process is gone (killed while writing: SIGKILL, power loss).
# The host keeps a run from removing the temporaries of a live process on another machine
# writing to the same shared folder (Dask workers).
_HOST = re.sub(r"[^A-Za-z0-9]", "-", socket.gethostname()) or "host"
_TEMP = re.compile(r"^\..+\.(?P<host>[A-Za-z0-9-]+)-(?P<pid>\d+)\.[A-Za-z0-9_]+\.tmp$")
_SWEPT: set[str] = set()  # folders already swept by this process
# Below this much free space a failed write is put down to a full disk (GDAL does not always
# pass ENOSPC on: a full GeoPackage reads "no such table: gpkg_contents"); the outputs of one
# field are a few MB.
LOW_SPACE_MB = 64

# Inside ``all_or_nothing``: the (temporary folder, temporary path, target, overwrite) of
# each output written, renamed into place when the block ends.
_PENDING: ContextVar[list | None] = ContextVar("deepway_atomic_pending", default=None)


# Held signals (``signals_held``): a dispatcher, installed once for each of these signals, records
# them while the main thread holds a block, and otherwise hands them to the handler it replaced.
_HELD_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
_held_depth = [0]  # the main thread's held blocks, nested
_held_got: list[int] = []  # the signals that came while held
_held_original: dict = {}  # signal -> the handler the dispatcher stands in for
# False in a pool's worker (``synth_files``' initializer): its parent writes the outputs into
# place, and a worker whose SIGTERM a block held would outlive the pool's terminate()
HOLD_SIGNALS = [True]


def _dispatch(signum, frame) -> None:
    if _held_depth[0] > 0:
        _held_got.append(signum)
        return
    _held_got.clear()  # (a new signal, not held: delivered now, and nothing older after it)
    _deliver(signum, frame)


def _deliver(signum, frame) -> None:
    import signal

    handler = _held_original.get(signum, signal.SIG_DFL)
    if callable(handler):
        handler(signum, frame)
    elif handler == signal.SIG_DFL:  # the default action (the process ends)
        signal.signal(signum, signal.SIG_DFL)
        signal.raise_signal(signum)


@contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP are held while the block runs, then delivered: the renames
    into place and the removal of temporary folders finish before a Ctrl-C or a SIGTERM raises
    (one during the removal left an empty temporary folder behind in an interrupted batch).

    A dispatcher takes each signal's handler over (once, and again whenever the handler was
    changed since): while a block runs it records the signal, which goes to the handler it
    stands in for when the outermost block ends; otherwise it hands it on at once. Blocking
    the signals (``pthread_sigmask``, before session 19) held them in the main thread only:
    the kernel gave them to another thread (numpy's OpenBLAS starts some), and Python ran the
    handler in the main thread inside the block anyway (a review: a Ctrl-C after the first of
    three renames left one output in place). Swapping the handlers in and out at each block
    left one recording for good when a signal came while they were swapped (CPython runs a
    pending handler before it sets another: 113 of 3,801 interrupts in a review's storm of
    SIGINTs); entering and leaving a block now only counts. Python runs signal handlers in the
    main thread only, so a block in another thread is not interrupted by them, and runs as
    it is. An ignored signal is left alone (a worker's SIGINT)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread() or not HOLD_SIGNALS[0]:
        yield
        return
    try:
        for name in _HELD_SIGNALS:
            sig = getattr(signal, name, None)
            if sig is None:
                continue
            current = signal.getsignal(sig)
            if current is not _dispatch and current is not signal.SIG_IGN and current is not None:
                _held_original[sig] = current
                signal.signal(sig, _dispatch)  # (a signal pending here is delivered by its own handler: before the block)
    except (ValueError, OSError):  # (an embedding that does not let Python handle signals: the block just runs)
        pass
    _held_depth[0] += 1
    try:
        yield
    finally:
        _held_depth[0] -= 1
        if _held_depth[0] == 0 and _held_got:
            signum = _held_got[0]
            _held_got.clear()
            _deliver(signum, None)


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
        if p.exists() and not p.is_file():  # renaming a file onto /dev/null (root) or a pipe replaces it
            raise OutputError(f"output {p} is not a regular file (a device or a pipe); name a file")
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
    remove_stale_temporaries(target.parent)
    tmpdir = None
    deferred = False
    try:
        # (the folder made and its removal armed together: a signal as the block ends, held
        # while it ran, is raised inside this try, whose ``finally`` removes the folder)
        with signals_held():
            try:
                tmpdir = Path(tempfile.mkdtemp(prefix=f".{target.name}.{_HOST}-{os.getpid()}.", suffix=".tmp",
                                               dir=target.parent))
            except OSError as exc:  # (a folder os.access lets pass: /sys, FUSE, NFS root_squash: exit 3 before)
                raise write_error(target, exc) from None
        tmp = tmpdir / target.name
        pending = _PENDING.get()
        try:
            yield tmp
        except _environment_errors() as exc:
            raise write_error(target, exc) from None
        if not tmp.exists():
            raise OutputError(f"nothing was written for {target}")
        with signals_held():
            if pending is None:
                _replace(tmp, target, overwrite)
            else:
                pending.append((tmpdir, tmp, target, overwrite))
                deferred = True
    finally:
        if tmpdir is not None and not deferred:
            with signals_held():
                shutil.rmtree(tmpdir, ignore_errors=True)


def temporary_folder(parent: Path | str, name: str) -> Path:
    """A new hidden folder in ``parent`` named after ``name``, this host and this process, so
    that the next run removes it when this one is killed before it removes it itself
    (``remove_stale_temporaries``, run here first): ``deepway synth`` builds its dataset in one
    (a SIGKILL left its folder behind for good; a QA review)."""
    remove_stale_temporaries(parent)
    return Path(tempfile.mkdtemp(prefix=f".{name}.{_HOST}-{os.getpid()}.", suffix=".tmp", dir=parent))


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs: a zombie (killed, not yet reaped by its parent: a batch
    worker just stopped) does not (its temporary folder outlived an interrupted batch, about
    one test run in eight)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
        return state not in (b"Z", b"X")
    except (OSError, IndexError):
        return True


def remove_stale_temporaries(folder: Path | str, again: bool = False) -> None:
    """Remove the temporary folders that runs on this host left in ``folder`` when they
    were killed while writing (their process is gone); once per folder and process unless
    ``again`` (after stopping workers that were writing there)."""
    folder = Path(folder if str(folder) else ".")
    key = str(folder.resolve())
    if key in _SWEPT and not again:
        return
    _SWEPT.add(key)
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    for e in entries:
        m = _TEMP.match(e.name)
        if m and m["host"] == _HOST and int(m["pid"]) != os.getpid() and not _alive(int(m["pid"])):
            shutil.rmtree(e.path, ignore_errors=True)


def _environment_errors() -> tuple[type[BaseException], ...]:
    """What a writer raises when the folder, not deepway, is at fault (disk full, read-only,
    quota, a file system that went away): OSError, and GDAL's errors through pyogrio (a full
    disk inside a GeoPackage reads "no such table: gpkg_...")."""
    import sys

    errors: tuple = (OSError,)
    if "pyogrio" in sys.modules:
        from pyogrio.errors import DataLayerError, DataSourceError

        errors += (DataSourceError, DataLayerError)
    return errors


def write_error(target: Path | str, exc: BaseException) -> OutputError:
    """One sentence for a write that the environment made fail: the file, its folder, the
    folder's free space, the cause and what to do."""
    import errno

    target = Path(target)
    folder = target.parent if str(target.parent) else Path(".")
    cause = exc.strerror if isinstance(exc, OSError) and exc.strerror else " ".join(str(exc).split())
    try:
        free_mb = shutil.disk_usage(folder).free / 2**20
        free = f"{free_mb:.0f} MB free"
    except OSError:
        free_mb, free = None, "free space unknown"
    code = exc.errno if isinstance(exc, OSError) else None
    if code in (errno.EACCES, errno.EPERM, errno.EROFS):  # (first: /sys says 0 MB free)
        hint = "; choose a folder you can write to"
    elif code in (errno.ENOSPC, errno.EDQUOT) or (free_mb is not None and free_mb < LOW_SPACE_MB):
        hint = "; free some space or choose another folder"
    else:
        hint = ""
    return OutputError(f"cannot write {target} in folder {folder} ({free}): {cause}{hint}")


def _replace(tmp: Path, target: Path, overwrite: bool) -> None:
    if not overwrite and target.exists():
        raise OutputError(f"output {target} exists; pass --overwrite to replace it")
    try:
        for part in sidecars(tmp):
            dest = target.parent / part.name
            if part.exists():
                os.replace(part, dest)
            elif dest.exists() and dest != target:
                dest.unlink()  # a stale sidecar of the replaced Shapefile
    except OSError as exc:
        raise write_error(target, exc) from None


@contextmanager
def staged() -> Iterator[list]:
    """Outputs written through ``atomic_path`` inside this block stay in their temporary
    folders when it ends: it yields the list of them (picklable: a batch worker sends it to
    the parent), for ``commit`` or ``discard`` later. If the block raises, they are removed."""
    pending: list = []
    token = None
    try:
        with signals_held():  # (set, and its reset armed: a held signal raises inside the try)
            token = _PENDING.set(pending)
        yield pending
    except BaseException:
        discard(pending)
        raise
    finally:
        if token is not None:
            _PENDING.reset(token)


def commit(pending: list) -> None:
    """Rename staged outputs into place (each target checked first), then remove their
    temporary folders; on any error none that was not renamed yet appears."""
    try:
        for _, _, target, overwrite in pending:
            check_writable([target], overwrite)
        with signals_held():  # (all renamed, or none past the one that failed)
            for _, tmp, target, overwrite in pending:
                _replace(Path(tmp), Path(target), overwrite)
    finally:
        discard(pending)


def discard(pending: list) -> None:
    """Remove the temporary folders of staged outputs (the targets are untouched)."""
    with signals_held():
        for tmpdir, *_ in pending:
            shutil.rmtree(tmpdir, ignore_errors=True)


@contextmanager
def all_or_nothing() -> Iterator[None]:
    """Outputs written through ``atomic_path`` inside this block are renamed into place
    together when it ends; if it raises (Ctrl-C included), none is and every temporary file
    is removed. For the several files of one run: an interrupted run leaves none of them.
    Inside ``staged`` the outputs stay staged: the outer block's owner renames them."""
    if _PENDING.get() is not None:
        yield
        return
    pending: list = []
    try:
        with staged() as pending:
            yield
        commit(pending)
    except BaseException:  # (a signal between the block's end and the renames: nothing stays staged)
        discard(pending)
        raise


def write_bytes(target: Path | str, data: bytes, overwrite: bool = False) -> None:
    with atomic_path(target, overwrite) as tmp:
        tmp.write_bytes(data)


def write_text(target: Path | str, text: str, overwrite: bool = False) -> None:
    write_bytes(target, text.encode("utf-8"), overwrite)
