"""Batch planning: many rasters, blocks or parcels, in parallel, one field per unit of work.

The unit of work is one field: a whole raster, or one block or parcel of it (a
``blocks.FieldPart``). A ``Task`` holds file names, the part's src px window and polygon, and
the settings, never pixels: the worker reads its window through rasterio, plans it, writes
the field's own files (missions, preview) and sends back a ``Done``: the field's small
``FieldReport`` and its ``FieldPlan`` (WGS84 path and waypoints). The parent merges the plans
of one raster into that raster's vector files (``export.write_plans``: one file, one feature
set per field, in the parts' order), so a raster split into blocks gives one GeoPackage.

A raster given without parcels is split by its worker (``blocks.split_field``): one block is
planned at once; several come back as a ``Split`` and the parent submits one task per block.

Where work runs: in-process (``workers=1``; tile progress is reported), a local process pool
(``workers=N``), or an existing Dask distributed cluster (``dask="tcp://host:8786"``; the
workers need deepway installed and the input and output paths visible). Results are the same.

Failure isolation: every error of one field (bad input, unwritable output, a bug, a worker
that died) becomes a "failed" report; the others go on.

Outputs of a raster appear together or not at all: a worker writes its field's own files
(missions, preview) into temporary folders beside them (``atomic.staged``) and sends them
back unrenamed; when every field of the raster is in, the parent writes the raster's
manifest (``.<vector file>.deepway.json``: its files and its fields' reports), renames the
fields' files into place and writes the vector files last. An interrupted batch (Ctrl-C,
SIGTERM, a killed parent: the workers die with it) therefore leaves no field file without
its raster's vector file; temporary folders of killed processes are removed by the next run
(``atomic.remove_stale_temporaries``).

Resumption: a raster is done when its vector files and every file its manifest lists exist;
unless ``overwrite`` a rerun skips it, reporting each field with the status of the run that
planned it (``skipped``: true), so a rerun exits as the first run did. A raster whose
manifest exists but is not done (interrupted between renames, or a file removed since) is
planned again: the files its manifest lists are that raster's own and are replaced. A
raster whose fields all failed gets no files (it is planned again by a rerun).
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from dataclasses import fields as dataclass_fields
from pathlib import Path

from .config import DEFAULT, Config
from .errors import DeepwayError, InputError, OutputError
from .export.formats import safe_name
from .pipeline import FieldReport, MissionSettings, Outputs
from .types import FieldPlan

STATUSES = ("ok", "incomplete", "failed", "skipped")


@dataclass(frozen=True)
class Settings:
    """What every field of a batch is planned with."""

    config: Config = DEFAULT
    missions: MissionSettings = MissionSettings()
    invert: bool = False
    model_path: str | None = None
    overwrite: bool = False
    detector_threads: int | None = None  # ONNX intra-op threads per worker (None: Detector's default)


@dataclass(frozen=True)
class RasterJob:
    """One input raster and where its outputs go.

    path / waypoints: the raster's vector files (all its fields). names: the per-field files
    (mavlink, qgc, nav2, preview) as the user named them. folder: with several rasters, the
    output folder (per-field files go there as ``<field_id>_<name>``); None: one raster, a
    raster that is one field writes ``names`` as given, a field of several writes
    ``<stem>_<field_id>.<ext>`` beside each name (as ``deepway export`` does). parts: the fields to plan; None: the worker
    splits the raster, into the parcels of ``parcels`` (a GeoDataFrame from
    ``blocks.read_parcels``) when given, else into its blocks.
    """

    input: str
    path: Path | None
    waypoints: Path | None
    names: Outputs = Outputs()
    folder: Path | None = None
    parts: tuple | None = None
    parcels: object | None = None
    taken: frozenset = frozenset()  # file keys the batch's other rasters use (their stems)
    qualify: bool = False  # parcel ids may repeat in the batch's other rasters

    @property
    def stem(self) -> str:
        return Path(self.input).stem

    def vector_outputs(self) -> list[Path]:
        return [p for p in (self.path, self.waypoints) if p]

    def file_keys(self, field_ids: Sequence[str]) -> list[str]:
        """The name that each field's own files carry (see ``field_outputs``): its id made
        safe for a file name, prefixed by the raster's stem where another raster of the batch
        may use it (as its stem, or the same parcel id), then unique in this raster
        (``blocks.unique_ids``). A function of the batch's inputs only, not of the order in
        which fields finish."""
        from .rows.blocks import unique_ids

        keys = []
        for fid in field_ids:
            key = safe_name(fid)
            keys.append(f"{safe_name(self.stem)}_{key}" if self.qualify or key in self.taken else key)
        return unique_ids(keys)

    def field_outputs(self, field_id: str, several: bool) -> Outputs:
        """The per-field files of one field of this raster (no vector files: the parent
        writes those for the whole raster); ``field_id`` is best one of ``file_keys``."""

        fid = safe_name(field_id)

        def named(p: Path | None) -> Path | None:
            if p is None:
                return None
            if self.folder is not None:
                return self.folder / f"{fid}_{p.name}"
            return p.with_name(f"{p.stem}_{fid}{p.suffix}") if several else p

        n = self.names
        return Outputs(None, None, named(n.mavlink), named(n.qgc), named(n.nav2), named(n.preview))


def folder_job(input, folder: Path, fmt: str, waypoints: Path | None, names: Outputs,
               parcels: object | None = None) -> RasterJob:
    """The job of one raster of a multi-raster run: ``FOLDER/<raster>.<fmt>`` for its vector
    file, ``FOLDER/<raster>_<name>`` for --waypoints, ``FOLDER/<field_id>_<name>`` for the
    per-field files (``field_id`` is the raster's name when it is one field)."""
    stem = Path(input).stem
    wp = folder / f"{stem}_{Path(waypoints).name}" if waypoints else None
    return RasterJob(str(input), folder / f"{stem}.{fmt}", wp, names, folder, parcels=parcels)


@dataclass(frozen=True)
class Task:
    """One field to plan (``part``), or a raster to split and plan (``part`` None)."""

    job_id: int
    index: int
    job: RasterJob
    settings: Settings
    part: object | None = None
    several: bool = False
    key: str | None = None  # the field's file key (RasterJob.file_keys); None: the worker's one part


@dataclass(frozen=True)
class Done:
    """A planned (or failed) field: its report and, unless it failed, its plan."""

    job_id: int
    index: int
    report: FieldReport
    plan: FieldPlan | None = None
    staged: tuple = ()  # atomic.staged entries of the field's own files, renamed by the parent


@dataclass(frozen=True)
class Split:
    """A raster that holds several blocks: plan each on its own."""

    job_id: int
    parts: tuple


def _failed(task: Task, field_id: str, t0: float, message: str) -> Done:
    report = FieldReport(task.job.input, field_id, "failed", seconds=time.perf_counter() - t0, message=message)
    return Done(task.job_id, task.index, report)


def run_task(task: Task, progress: Callable | None = None) -> Done | Split:
    """The unit of work (runs on a worker): split the raster if needed, plan the field,
    write its own files. Never raises for a problem of this field (returns a failed Done),
    except KeyboardInterrupt."""
    from .atomic import staged
    from .detect.onnx import get_detector
    from .pipeline import needs_lines, run_field
    from .rows.blocks import split_field

    t0 = time.perf_counter()
    s, job, part = task.settings, task.job, task.part
    field_id = part.field_id if part is not None else job.stem
    try:
        several, info = task.several, None
        if part is None:
            info, parts = split_field(job.input, s.config, s.invert, job.parcels)
            if len(parts) > 1:
                return Split(task.job_id, tuple(parts))
            part, several = parts[0], False
        outputs = job.field_outputs(task.key or job.file_keys([part.field_id])[0], several)
        get_detector(s.model_path, s.detector_threads)  # loaded once per worker, with its threads
        with staged() as pending:  # renamed into place by the parent, with the raster's vector files
            report = run_field(job.input, outputs, s.config, s.missions, s.invert, s.model_path, s.overwrite,
                               progress, part, info, lines=needs_lines(job.path, job.names.rows, job.names.lanes))
        return Done(task.job_id, task.index, replace(report, seconds=time.perf_counter() - t0), report.plan,
                    tuple(pending))
    except DeepwayError as exc:
        return _failed(task, field_id, t0, str(exc))
    except Exception as exc:  # noqa: BLE001 (a bug on one field must not stop the batch)
        return _failed(task, field_id, t0, f"internal error: {type(exc).__name__}: {exc}")


def _import_answers_modules() -> None:
    """Import here, in the main thread, what the workers' answers hold (a raster's blocks:
    shapely polygons). They are unpickled in the pool's (or Dask client's) own thread, which
    imported shapely there when this process had not; the main thread importing it at the
    same time (to write a raster's files) then found it "partially initialized": an internal
    error, exit 3, in about one in four runs of tests/test_reliability_signals.py's batch."""
    import shapely  # noqa: F401
    import shapely.geometry  # noqa: F401


class _InProcess:
    """Runs tasks one after the other in this process, with tile progress."""

    def __init__(self, progress: Callable | None):
        self.queue: deque = deque()
        self.progress = progress

    def submit(self, task: Task) -> None:
        self.queue.append(task)

    def pending(self) -> int:
        return len(self.queue)

    def next_done(self):
        task = self.queue.popleft()
        return task, run_task(task, self.progress)

    def close(self) -> None:
        self.queue.clear()

    abort = close


# How often a pool worker looks whether its parent is still there (where the kernel cannot
# tell it: PR_SET_PDEATHSIG is Linux only). A worker outlives a killed parent by at most this.
PARENT_POLL_S = 0.5
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _worker_init(parent: int) -> None:
    """Start of a pool worker: Ctrl-C is the parent's to handle (a SIGINT to the terminal's
    process group reaches the workers too: they ignore it and the parent stops them), and the
    worker dies with its parent (SIGKILL on Linux, a watch thread everywhere)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])  # blocked by the parent while starting it
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the thread below does it
        pass

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="deepway-parent-watch", daemon=True).start()


class _Pool:
    """A local process pool (spawned workers: no state inherited from the parent)."""

    def __init__(self, workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        _import_answers_modules()
        self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_worker_init, initargs=(os.getpid(),))
        self.futures: dict = {}

    def submit(self, task: Task) -> None:
        # Workers start on submit; SIGINT stays blocked in a new worker until it ignores it, so
        # a Ctrl-C while it imports deepway is not a traceback (the parent gets it afterwards).
        old = signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGINT])
        try:
            self.futures[self.pool.submit(run_task, task)] = task
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def pending(self) -> int:
        return len(self.futures)

    def next_done(self):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(self.futures, return_when=FIRST_COMPLETED)
        future = done.pop()
        return self.futures.pop(future), future

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)

    def abort(self) -> None:
        """Stop now (interrupted): kill the workers rather than wait for their fields. Every
        child process is killed, the pool's and any it was starting when the signal came (a
        worker started but not yet registered outlived the batch and left its temporary
        folder, once in a clean CI run), before and after the pool is shut down."""
        import multiprocessing

        procs: dict = {}

        def kill_all() -> None:
            alive = list((getattr(self.pool, "_processes", None) or {}).values()) + multiprocessing.active_children()
            for proc in alive:
                if proc.pid is not None and proc.pid not in procs:
                    procs[proc.pid] = proc
                    proc.kill()

        kill_all()
        self.pool.shutdown(wait=False, cancel_futures=True)
        kill_all()
        for proc in procs.values():
            proc.join(5)
        # the pool's manager thread, once its workers are dead, closes its wake-up pipe; the
        # interpreter's exit hook then wrote to it ("Exception ignored ... OSError: [Errno 9]
        # Bad file descriptor", a traceback after "interrupted", once in a full test run):
        # a manager thread that has ended is taken off that hook's list
        manager = getattr(self.pool, "_executor_manager_thread", None)
        if manager is not None:
            manager.join(5)
            if not manager.is_alive():
                try:
                    from concurrent.futures import process as futures_process

                    futures_process._threads_wakeups.pop(manager, None)
                except (ImportError, AttributeError):
                    pass


class _Dask:
    """An existing Dask distributed cluster; results in completion order (as_completed)."""

    def __init__(self, address: str):
        _import_answers_modules()
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise InputError("--dask needs the packages dask and distributed "
                             "(pip install 'deepway[dask]')") from None
        try:
            self.client = Client(address, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
        self.completed = as_completed()
        self.futures: dict = {}
        self.submitted: list = []

    def submit(self, task: Task) -> None:
        future = self.client.submit(run_task, task, pure=False)
        self.futures[future.key] = task
        self.submitted.append(future)
        self.completed.add(future)

    def pending(self) -> int:
        return len(self.futures)

    def next_done(self):
        future = next(self.completed)
        return self.futures.pop(future.key), future

    def close(self) -> None:
        self.client.close()

    def abort(self) -> None:
        self.client.cancel(self.submitted)
        self.client.close()


def _result(task: Task, outcome) -> Done | Split:
    """The worker's answer; a future that raised (a worker died) becomes a failed field."""
    if isinstance(outcome, (Done, Split)):
        return outcome
    try:
        return outcome.result()
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 (a worker that died, a lost connection: this field only)
        field_id = task.part.field_id if task.part is not None else task.job.stem
        return _failed(task, field_id, time.perf_counter(), f"worker failed: {type(exc).__name__}: {exc}")


def manifest_path(job: RasterJob) -> Path | None:
    """Where the parent records a raster's files and reports: beside its first vector file."""
    vectors = job.vector_outputs()
    return vectors[0].with_name(f".{vectors[0].name}.deepway.json") if vectors else None


def settings_key(settings: Settings, job: RasterJob) -> str:
    """A digest of what a raster's plans were made with: the planning and mission settings,
    the mask's reading, the model and the outputs asked for. A rerun whose key differs is not
    taken for a resumption (``earlier_reports``)."""
    import hashlib

    what = repr((settings.config, settings.missions, settings.invert, settings.model_path, job.names,
                 str(job.path), str(job.waypoints)))
    return hashlib.sha1(what.encode()).hexdigest()[:16]


def _write_manifest(job: RasterJob, reports: list[FieldReport], key: str | None = None) -> None:
    from .atomic import write_text

    files = sorted({f for r in reports for f in r.written})
    doc = {"input": job.input, "files": files, "fields": [r.summary() for r in reports], "settings": key}
    write_text(manifest_path(job), json.dumps(doc, indent=1) + "\n", overwrite=True)


def _read_manifest(job: RasterJob) -> dict | None:
    path = manifest_path(job)
    try:
        doc = json.loads(path.read_text(encoding="utf-8")) if path is not None else None
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and {"files", "fields"} <= set(doc) else None


def earlier_reports(job: RasterJob, key: str | None = None) -> list[FieldReport] | None:
    """The reports of the run that completed this raster (``skipped`` set), or None when it is
    not done: a vector file is missing, or a file its manifest lists. Rasters completed by a
    deepway without manifests get one "skipped" report. key: this run's ``settings_key``; a
    raster completed with other settings (options or outputs) is an OutputError: a rerun
    with another clearance kept the old plans, "ok (earlier run)", and wrote none of the
    outputs newly asked for."""
    vectors = job.vector_outputs()
    if not vectors or not all(p.exists() for p in vectors):
        return None
    doc = _read_manifest(job)
    if doc is None:
        return [FieldReport(job.input, job.stem, "skipped", message="outputs exist (complete); --overwrite plans "
                            "it again", written=tuple(str(p) for p in vectors), skipped=True)]
    if not all(Path(f).exists() for f in doc["files"]):
        return None
    if key is not None and doc.get("settings") not in (None, key):
        raise OutputError(f"{vectors[0]} was planned by an earlier run with other options or outputs; "
                          "--overwrite plans it again with these, or name another -o folder")
    tuples = ("notes", "written", "warnings", "left_out", "ignored")
    return [replace(FieldReport(**{k: tuple(v) if k in tuples else v for k, v in f.items()
                                   if k in FieldReport.__dataclass_fields__}), skipped=True)
            for f in doc["fields"]]


def remove_leftovers(job: RasterJob) -> None:
    """The files an earlier, unfinished run of this raster recorded in its manifest (and the
    manifest): they are this raster's own, and are planned again."""
    doc = _read_manifest(job)
    if doc is None:
        return
    for f in doc["files"]:
        Path(f).unlink(missing_ok=True)
    manifest_path(job).unlink(missing_ok=True)


def _write_raster(job: RasterJob, done: list[Done], overwrite: bool, key: str | None = None) -> list[FieldReport]:
    """Put one raster's files into place: its vector files from its fields' plans (parts'
    order), the manifest, then its fields' own files (staged by the workers) and the vector
    files, renamed together. Returns the reports of its fields, with the vector files added
    to ``written`` (or failed when the files cannot be written)."""
    from .atomic import commit, discard, signals_held, staged
    from .export.vector import write_plans

    done = sorted(done, key=lambda d: d.index)
    plans = [d.plan for d in done if d.plan is not None]
    reports = [d.report for d in done]
    field_files = [entry for d in done for entry in d.staged]

    def failed(exc: DeepwayError) -> list[FieldReport]:
        discard(field_files)
        return [r if r.status == "failed" else replace(r, status="failed", message=str(exc), written=())
                for r in reports]

    if not plans or not job.vector_outputs():
        discard(field_files)
        return reports
    vectors: list = []
    try:
        with staged() as vectors:
            written = write_plans(plans, job.path or job.waypoints, job.waypoints if job.path else None,
                                  overwrite=overwrite)
        paths = tuple(str(p) for p in written)
        reports = [r if r.status == "failed" else replace(r, written=r.written + paths) for r in reports]
        with signals_held():  # (the renames that put one raster's files into place do not stop halfway)
            _write_manifest(job, reports, key)
            commit(field_files + vectors)  # the vector files last: they mark the raster done
    except DeepwayError as exc:
        discard(vectors)
        return failed(exc)
    except BaseException:
        # a signal once the vector files were staged, before their renames: nothing else
        # removes them (their folder has this process's id, which no sweep removes: one CI run in a few)
        discard(vectors)
        raise
    return reports


def run_batch(jobs: Sequence[RasterJob], settings: Settings = Settings(), workers: int | None = None,
              dask: str | None = None, on_field: Callable[[FieldReport], None] | None = None,
              on_total: Callable[[int], None] | None = None, tile_progress: Callable | None = None
              ) -> list[FieldReport]:
    """Plan every field of ``jobs``; one report per field, in the jobs' and parts' order.

    workers: local processes (default: all cores; 1 runs in this process); dask: the address
    of a Dask scheduler (then ``workers`` is ignored). on_field(report) is called as each
    field finishes; on_total(n) when the number of fields grows (a raster split into n
    blocks); tile_progress(stage, done, total) for the tiles of a field planned in-process.
    A raster done by an earlier run (``earlier_reports``) is not planned again unless
    ``settings.overwrite``: its fields are reported with that run's status, ``skipped`` set.
    """
    workers = workers or os.cpu_count() or 1
    if len(jobs) > 1:
        stems = [safe_name(job.stem) for job in jobs]
        jobs = [replace(job, taken=frozenset(stems[:j] + stems[j + 1 :]), qualify=job.parcels is not None)
                if job.folder is not None else job for j, job in enumerate(jobs)]
    finished: dict[int, list[FieldReport]] = {}
    todo = []
    for j, job in enumerate(jobs):
        earlier = None if settings.overwrite else earlier_reports(job, settings_key(settings, job))
        if earlier is not None:
            finished[j] = earlier
            for report in earlier:
                if on_field:
                    on_field(report)
            continue
        if not settings.overwrite:
            remove_leftovers(job)
        if job.parts is None:
            todo.append(Task(j, 0, job, settings))
        else:
            keys = job.file_keys([p.field_id for p in job.parts])
            todo += [Task(j, k, job, settings, p, len(job.parts) > 1, key) for k, (p, key) in
                     enumerate(zip(job.parts, keys))]

    def pool() -> _Pool:
        # Pool workers share this machine's cores: ONNX threads beyond them spin-wait and slow
        # everyone down (measured, 2 workers on 2 cores, 30 fields: 0.92 and 1.23 fields/s with
        # one thread each, 0.57 and 1.02 with two). Dask workers keep the default.
        nonlocal settings, todo
        threads = settings.detector_threads or max(1, (os.cpu_count() or 1) // workers)
        settings = replace(settings, detector_threads=threads)
        todo = [replace(t, settings=settings) for t in todo]
        return _Pool(workers)

    # One task runs in this process: a spawned worker would import everything a second time
    # (about 1.5 s of a single-field run); it moves to a pool if the raster splits into blocks.
    upgrade = False
    if dask:
        executor = _Dask(dask)
    elif workers <= 1 or len(todo) == 1:
        executor = _InProcess(tile_progress)
        upgrade = workers > 1 and len(todo) == 1 and todo[0].part is None
    else:
        executor = pool()
    expected = {j: len(job.parts) for j, job in enumerate(jobs) if job.parts is not None}
    results: dict[int, list[Done]] = {}
    try:
        for task in todo:
            executor.submit(task)
        while executor.pending():
            task, outcome = executor.next_done()
            res = _result(task, outcome)
            if isinstance(res, Split):
                expected[res.job_id] = len(res.parts)
                if on_total:
                    on_total(len(res.parts) - 1)
                job = replace(task.job, parcels=None)  # each part task carries its own polygon only
                if upgrade and len(res.parts) > 1:
                    executor.close()
                    executor, upgrade = pool(), False
                keys = job.file_keys([part.field_id for part in res.parts])
                for k, (part, key) in enumerate(zip(res.parts, keys)):
                    executor.submit(Task(res.job_id, k, job, settings, part, True, key))
                continue
            expected.setdefault(res.job_id, 1)
            results.setdefault(res.job_id, []).append(res)
            if on_field:
                on_field(res.report)
            if len(results[res.job_id]) == expected[res.job_id]:
                finished[res.job_id] = _write_raster(jobs[res.job_id], results[res.job_id], settings.overwrite,
                                                     settings_key(settings, jobs[res.job_id]))
    except BaseException as exc:  # Ctrl-C, SIGTERM (the CLI raises errors.Terminated), or a bug here
        executor.abort()
        discard_unfinished(results, finished)
        _sweep(jobs)
        if isinstance(exc, KeyboardInterrupt):
            # the rasters whose files are in place: the CLI says they were kept (it said "no partial
            # outputs were left" only, of a folder holding them: a QA review)
            exc.rasters_kept = sum(1 for reports in finished.values() if any(r.written for r in reports))
        raise
    executor.close()
    return [r for j in sorted(finished) for r in finished[j]]


def discard_unfinished(results: dict[int, list[Done]], finished: dict[int, list[FieldReport]]) -> None:
    """On an interrupt: remove the staged files (missions, previews) of the fields of rasters
    that were not put into place, so an interrupted batch leaves no partial raster."""
    from .atomic import discard

    for j, done in results.items():
        if j not in finished:
            for d in done:
                discard(list(d.staged))


def _sweep(jobs: Sequence[RasterJob]) -> None:
    """After the workers were stopped: remove the temporary folders they were writing."""
    from .atomic import remove_stale_temporaries

    folders = {p.parent for job in jobs for p in job.vector_outputs()}
    folders |= {job.folder for job in jobs if job.folder is not None}
    folders |= {p.parent for job in jobs if job.folder is None for p in job.names.files()}
    for folder in folders:
        remove_stale_temporaries(folder, again=True)


def exit_status(reports: Sequence[FieldReport]) -> int:
    """0 when every field is ok or skipped; 2 when every field failed (nothing was planned:
    bad input, as for one raster); else 1 (some failed or are incomplete)."""
    from .errors import EXIT_INCOMPLETE, EXIT_OK, EXIT_USAGE

    if reports and all(r.status == "failed" for r in reports):
        return EXIT_USAGE
    return EXIT_INCOMPLETE if any(r.status in ("failed", "incomplete") for r in reports) else EXIT_OK


def report_json(reports: Sequence[FieldReport], seconds: float) -> str:
    """The run's report: a summary (fields per status, wall time, fields per second) and one
    entry per field (status, lanes planned / left out, time, message, files written)."""
    counts = {s: sum(r.status == s for r in reports) for s in STATUSES}
    planned = sum(r.status in ("ok", "incomplete") for r in reports)
    fields = []
    for r in reports:
        entry = r.summary()
        entry["lanes_left_out"] = r.lanes_total - r.lanes_planned
        entry["notes"], entry["written"] = list(r.notes), list(r.written)
        fields.append(entry)
    summary = dict(counts, fields=len(reports), warned=sum(bool(r.warnings) for r in reports),
                   skipped_earlier=sum(r.skipped for r in reports),
                   # the run's lanes, as the fields' entries count them (a QA review: a batch's
                   # summary had no lane totals)
                   lanes_total=sum(r.lanes_total for r in reports),
                   lanes_planned=sum(r.lanes_planned for r in reports),
                   lanes_left_out=sum(r.lanes_total - r.lanes_planned for r in reports),
                   seconds=round(seconds, 3),
                   fields_per_second=round(planned / seconds, 3) if seconds > 0 else None)
    return json.dumps({"summary": summary, "fields": fields}, indent=1) + "\n"


def write_report(path: Path, reports: Sequence[FieldReport], seconds: float, overwrite: bool = False) -> None:
    """Write ``report_json`` atomically; an existing file is replaced only with ``overwrite``."""
    from .atomic import write_text

    write_text(path, report_json(reports, seconds), overwrite=overwrite)


@dataclass(frozen=True)
class PlanRequest:
    """What ``deepway plan`` was asked: the rasters, where their outputs go, the settings.

    out: the vector file of one raster, or a folder for several (``fmt`` then names the
    format of each raster's file); names: the per-field files (mavlink, qgc, nav2, preview;
    rows and lanes for one raster of one field; ``Outputs.path`` and ``waypoints`` unused);
    parcels: a parcel file (None: blocks).
    """

    fields: tuple[Path, ...]
    out: Path
    settings: Settings = Settings()
    waypoints: Path | None = None
    names: Outputs = Outputs()
    fmt: str = "gpkg"
    parcels: Path | None = None
    workers: int | None = None
    dask: str | None = None
    report: Path | None = None
    reads: tuple[Path, ...] = ()  # other files the run reads (the --robot file): no output may name one

    def __post_init__(self) -> None:
        # paths given as str by a library caller ("'str' object has no attribute 'exists'")
        object.__setattr__(self, "fields", tuple(Path(f) for f in self.fields))
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "reads", tuple(Path(f) for f in self.reads))
        for name in ("waypoints", "parcels", "report"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, Path(getattr(self, name)))
        given = {f.name: Path(v) for f in dataclass_fields(self.names) if (v := getattr(self.names, f.name)) is not None}
        object.__setattr__(self, "names", replace(self.names, **given))


class PlanProgress:
    """What ``plan_rasters`` tells while it runs (a CLI shows it; every method may be left as
    is). stage(name, done, total): the tiles of a single field planned in this process;
    batch(n) once before several fields are planned, then field(report) as each finishes,
    total(extra) when a raster splits into more fields, tile(stage, done, total)."""

    def stage(self, name: str, done: int, total: int) -> None: ...

    def batch(self, n_fields: int) -> None: ...

    def field(self, report: FieldReport) -> None: ...

    def total(self, extra: int) -> None: ...

    def tile(self, stage: str, done: int, total: int) -> None: ...


def plan_rasters(req: PlanRequest, progress: PlanProgress = PlanProgress()) -> list[FieldReport]:
    """``deepway plan``: check every output before any work, plan every raster (one raster that
    is one field in this process, anything else through ``run_batch``), write the report.
    Returns one report per field; raises the library's typed errors for bad input."""
    from .atomic import all_or_nothing, check_folder, check_writable
    from .detect.onnx import model_file
    from .export.formats import VECTOR_FORMATS
    from .options import check_output_names, check_output_suffixes
    from .pipeline import check_outputs, run_field

    t0 = time.perf_counter()
    s, n = req.settings, req.names
    single = len(req.fields) == 1 and not (req.out.exists() and req.out.is_dir())
    model = model_file(s.model_path)  # a missing model is found before any work
    # the inputs: the rasters, the parcels, the model (the shipped one too), the robot file: none is an output
    check_output_names({"-o": req.out, "--waypoints": req.waypoints, "--mavlink": n.mavlink, "--qgc": n.qgc,
                        "--nav2": n.nav2, "--preview": n.preview, "--rows": n.rows, "--lanes": n.lanes, "--left-out": n.left_out,
                        "--report": req.report},
                       [*req.fields, *([req.parcels] if req.parcels is not None else []), model, *req.reads], not single)
    check_output_suffixes({"--preview": n.preview, "--qgc": n.qgc, "--mavlink": n.mavlink, "--nav2": n.nav2}, req.fmt)
    if req.report:
        if req.report.is_file() and not s.overwrite:  # a rerun of a batch (which skips the fields done)
            raise OutputError(f"--report {req.report} exists (an earlier run's report?); name another report "
                              "file, or pass --overwrite to replace it (which also plans every field again)")
        check_writable([req.report], s.overwrite)
    layer = None
    if req.parcels is not None:
        from .field.parcels import read_parcels

        layer = read_parcels(req.parcels)
    made = False  # whether this run made the -o folder
    if single:
        from .rows.blocks import split_field

        outputs = Outputs(req.out, req.waypoints, n.mavlink, n.qgc, n.nav2, n.preview, n.rows, n.lanes, n.left_out)
        check_outputs(outputs, s.overwrite)
        info, parts = split_field(req.fields[0], s.config, s.invert, layer)
        if len(parts) > 1 and (n.rows or n.lanes or n.left_out):
            raise OutputError(f"{req.fields[0]} holds {len(parts)} blocks or parcels: --rows, --lanes and --left-out "
                              "take one field; a .gpkg or .kml -o holds the rows, lanes and lanes left out of every block")
        if len(parts) == 1:
            # the report is renamed into place with the field's outputs: a Ctrl-C between them left
            # the outputs, no report, and "no partial outputs were left" (a QA review)
            with all_or_nothing():
                reports = [run_field(req.fields[0], outputs, s.config, s.missions, s.invert, s.model_path,
                                     s.overwrite, progress=progress.stage, part=parts[0], info=info)]
                if req.dask:  # (it was ignored without a word)
                    reports = [replace(r, warnings=r.warnings + (f"--dask {req.dask} is not used: one field is "
                                                                 "planned in this process",)) for r in reports]
                if req.report:
                    write_report(req.report, reports, time.perf_counter() - t0, s.overwrite)
            return reports
        jobs = [RasterJob(str(req.fields[0]), req.out, req.waypoints, n, parts=tuple(parts))]
    else:
        if n.rows or n.lanes or n.left_out:
            raise OutputError("--rows, --lanes and --left-out take one field; with several, use --format gpkg or kml "
                              "(their files hold the rows, lanes and lanes left out)")
        if req.out.exists() and not req.out.is_dir():
            raise OutputError(f"with several fields, -o must name a folder; {req.out} is a file")
        if not req.out.exists() and req.out.suffix.lower() in {f.extension for f in VECTOR_FORMATS.values()}:
            # (a folder named one.geojson holding .gpkg files was made for -o one.geojson)
            raise OutputError(f"with several rasters, -o must name a folder (each raster gets its own file "
                              f"in it, --format {req.fmt}); {req.out} names a {req.out.suffix} file")
        stems = [safe_name(Path(f).stem) for f in req.fields]  # the names of their files
        twice = sorted({stem for stem in stems if stems.count(stem) > 1})
        if twice:
            raise InputError(f"several inputs are named {', '.join(twice)}; their outputs in {req.out} would "
                             "collide (rename them or run them separately)")
        from .detect.onnx import get_detector

        # a model that does not load, before any folder is made or field planned (each field
        # failed alone, and with -q only "3 of 3 fields failed" was said: a QA review)
        get_detector(s.model_path, s.detector_threads)
        made = not req.out.exists()
        try:
            req.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the output folder {req.out}: {exc.strerror}") from None
        check_folder(req.out)
        jobs = [folder_job(f, req.out, req.fmt, req.waypoints, n, layer) for f in req.fields]
    if not s.overwrite:  # a folder planned with other settings: refused before the progress starts
        for job in jobs:
            earlier_reports(job, settings_key(s, job))
    made = not single and made
    progress.batch(len(jobs))
    try:
        reports = run_batch(jobs, s, req.workers, req.dask, progress.field, progress.total, progress.tile)
    except BaseException:
        # (an interrupted batch that had written nothing left the -o folder it made, empty)
        if made and req.out.is_dir() and not any(req.out.iterdir()):
            req.out.rmdir()
        raise
    if req.report:
        write_report(req.report, reports, time.perf_counter() - t0, s.overwrite)
    return reports
