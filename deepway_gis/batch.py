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
that died) becomes a "failed" report; the others go on. Resumption: a raster's vector files
are written last, after every field of it was planned and its own files written, and
atomically: a raster whose vector files all exist is complete and, unless ``overwrite``, is
skipped ("skipped" report), so an interrupted batch resumes where it stopped. A raster whose
fields all failed gets no vector file (it is planned again by a rerun); one with some fields
planned gets a file with those (rerun with ``overwrite`` to plan the failed ones again). A
field's own files are written all or nothing; if a run is interrupted after some fields of a
raster wrote theirs but before the raster's vector file, the rerun reports those fields
failed ("exists") unless ``overwrite``.
"""

from __future__ import annotations

import json
import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from .config import DEFAULT, Config
from .errors import DeepwayError, InputError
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

    @property
    def stem(self) -> str:
        return Path(self.input).stem

    def vector_outputs(self) -> list[Path]:
        return [p for p in (self.path, self.waypoints) if p]

    def field_outputs(self, field_id: str, several: bool) -> Outputs:
        """The per-field files of one field of this raster (no vector files: the parent
        writes those for the whole raster)."""

        fid = "".join(c if c.isalnum() or c in "-_." else "_" for c in field_id) or "field"

        def named(p: Path | None) -> Path | None:
            if p is None:
                return None
            if self.folder is not None:
                return self.folder / f"{fid}_{p.name}"
            return p.with_name(f"{p.stem}_{fid}{p.suffix}") if several else p

        n = self.names
        return Outputs(None, None, named(n.mavlink), named(n.qgc), named(n.nav2), named(n.preview))

    def complete(self) -> bool:
        """All of the raster's vector files exist (they are written last, atomically)."""
        vectors = self.vector_outputs()
        return bool(vectors) and all(p.exists() for p in vectors)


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


@dataclass(frozen=True)
class Done:
    """A planned (or failed) field: its report and, unless it failed, its plan."""

    job_id: int
    index: int
    report: FieldReport
    plan: FieldPlan | None = None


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
    from .atomic import all_or_nothing
    from .rows.blocks import split_field
    from .pipeline import check_outputs, field_report, plan_field, write_outputs
    from .detect.onnx import get_detector

    t0 = time.perf_counter()
    s, job, part = task.settings, task.job, task.part
    field_id = part.field_id if part is not None else job.stem
    try:
        several = task.several
        if part is None:
            _, parts = split_field(job.input, s.config, s.invert, job.parcels)
            if len(parts) > 1:
                return Split(task.job_id, tuple(parts))
            part, several = parts[0], False
        outputs = job.field_outputs(part.field_id, several)
        check_outputs(outputs, s.overwrite)
        get_detector(s.model_path, s.detector_threads)  # loaded once per worker, with its threads
        result = plan_field(job.input, s.config, s.invert, s.model_path, progress, part)
        with all_or_nothing():  # interrupted while writing: none of this field's files appears
            written = write_outputs(result, outputs, s.missions, s.overwrite)
        return Done(task.job_id, task.index, field_report(job.input, result, written, time.perf_counter() - t0),
                    result.plan)
    except DeepwayError as exc:
        return _failed(task, field_id, t0, str(exc))
    except Exception as exc:  # noqa: BLE001 (a bug on one field must not stop the batch)
        return _failed(task, field_id, t0, f"internal error: {type(exc).__name__}: {exc}")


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


class _Pool:
    """A local process pool (spawned workers: no state inherited from the parent)."""

    def __init__(self, workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        self.futures: dict = {}

    def submit(self, task: Task) -> None:
        self.futures[self.pool.submit(run_task, task)] = task

    def pending(self) -> int:
        return len(self.futures)

    def next_done(self):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(self.futures, return_when=FIRST_COMPLETED)
        future = done.pop()
        return self.futures.pop(future), future

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class _Dask:
    """An existing Dask distributed cluster; results in completion order (as_completed)."""

    def __init__(self, address: str):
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

    def submit(self, task: Task) -> None:
        future = self.client.submit(run_task, task, pure=False)
        self.futures[future.key] = task
        self.completed.add(future)

    def pending(self) -> int:
        return len(self.futures)

    def next_done(self):
        future = next(self.completed)
        return self.futures.pop(future.key), future

    def close(self) -> None:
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


def _write_raster(job: RasterJob, done: list[Done], overwrite: bool) -> list[FieldReport]:
    """Write one raster's vector files from its fields' plans (parts' order); the reports of
    its fields, with the vector files added to ``written`` (or failed if they cannot be)."""
    from .export.vector import write_plans

    done = sorted(done, key=lambda d: d.index)
    plans = [d.plan for d in done if d.plan is not None]
    reports = [d.report for d in done]
    if not plans or not job.vector_outputs():
        return reports
    try:
        written = write_plans(plans, job.path or job.waypoints, job.waypoints if job.path else None,
                              overwrite=overwrite)
    except DeepwayError as exc:
        return [r if r.status == "failed" else replace(r, status="failed", message=str(exc)) for r in reports]
    paths = tuple(str(p) for p in written)
    return [r if r.status == "failed" else replace(r, written=r.written + paths) for r in reports]


def run_batch(jobs: Sequence[RasterJob], settings: Settings = Settings(), workers: int | None = None,
              dask: str | None = None, on_field: Callable[[FieldReport], None] | None = None,
              on_total: Callable[[int], None] | None = None, tile_progress: Callable | None = None
              ) -> list[FieldReport]:
    """Plan every field of ``jobs``; one report per field, in the jobs' and parts' order.

    workers: local processes (default: all cores; 1 runs in this process); dask: the address
    of a Dask scheduler (then ``workers`` is ignored). on_field(report) is called as each
    field finishes; on_total(n) when the number of fields grows (a raster split into n
    blocks); tile_progress(stage, done, total) for the tiles of a field planned in-process.
    Complete rasters are skipped unless ``settings.overwrite``.
    """
    workers = workers or os.cpu_count() or 1
    finished: dict[int, list[FieldReport]] = {}
    todo = []
    for j, job in enumerate(jobs):
        if not settings.overwrite and job.complete():
            report = FieldReport(job.input, job.stem, "skipped",
                                 message="outputs exist (complete); --overwrite plans it again",
                                 written=tuple(str(p) for p in job.vector_outputs()))
            finished[j] = [report]
            if on_field:
                on_field(report)
        elif job.parts is None:
            todo.append(Task(j, 0, job, settings))
        else:
            todo += [Task(j, k, job, settings, p, len(job.parts) > 1) for k, p in enumerate(job.parts)]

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
                for k, part in enumerate(res.parts):
                    executor.submit(Task(res.job_id, k, job, settings, part, True))
                continue
            expected.setdefault(res.job_id, 1)
            results.setdefault(res.job_id, []).append(res)
            if on_field:
                on_field(res.report)
            if len(results[res.job_id]) == expected[res.job_id]:
                finished[res.job_id] = _write_raster(jobs[res.job_id], results[res.job_id], settings.overwrite)
    except KeyboardInterrupt:
        discard_unfinished(results, finished)
        raise
    finally:
        executor.close()
    return [r for j in sorted(finished) for r in finished[j]]


def discard_unfinished(results: dict[int, list[Done]], finished: dict[int, list[FieldReport]]) -> None:
    """On an interrupt: remove the per-field files (missions, previews) already written for
    rasters whose vector files were not, so an interrupted batch leaves no partial raster and
    a rerun plans those rasters again."""
    for j, done in results.items():
        if j in finished:
            continue
        for d in done:
            for f in d.report.written:
                Path(f).unlink(missing_ok=True)


def exit_status(reports: Sequence[FieldReport]) -> int:
    """0 when every field is ok or skipped, else 1 (some failed or are incomplete)."""
    from .errors import EXIT_INCOMPLETE, EXIT_OK

    return EXIT_INCOMPLETE if any(r.status in ("failed", "incomplete") for r in reports) else EXIT_OK


def report_json(reports: Sequence[FieldReport], seconds: float) -> str:
    """The run's report: a summary (fields per status, wall time, fields per second) and one
    entry per field (status, lanes planned / left out, time, message, files written)."""
    counts = {s: sum(r.status == s for r in reports) for s in STATUSES}
    planned = sum(r.status in ("ok", "incomplete") for r in reports)
    fields = []
    for r in reports:
        entry = asdict(r)
        entry["lanes_left_out"] = r.lanes_total - r.lanes_planned
        entry["notes"], entry["written"] = list(r.notes), list(r.written)
        fields.append(entry)
    summary = dict(counts, fields=len(reports), seconds=round(seconds, 3),
                   fields_per_second=round(planned / seconds, 3) if seconds > 0 else None)
    return json.dumps({"summary": summary, "fields": fields}, indent=1) + "\n"


def write_report(path: Path, reports: Sequence[FieldReport], seconds: float) -> None:
    """Write ``report_json`` atomically; it replaces the report of an earlier run."""
    from .atomic import write_text

    write_text(path, report_json(reports, seconds), overwrite=True)
