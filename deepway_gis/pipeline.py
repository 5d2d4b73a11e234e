"""The whole chain for one field: GeoTIFF -> field -> scale -> detect -> order/plan -> georef.

``plan_field`` computes (no files written); ``run_field`` also writes the outputs a job asks
for and reports what happened. ``run_field`` is the unit of work of batch planning: its inputs
are file names and settings, its result is small.

Frames: the whole field is resampled once into one ``net px`` grid (``georef.NetGrid`` with
the resample factor; offset 0); tiles are windows of that grid; detections, ordering and the
planned path live in it; ``georef`` maps them to src px, the raster CRS and WGS84.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import georef
from .atomic import all_or_nothing
from .config import DEFAULT, Config
from .errors import InputError, PlanIncomplete
from .detect.onnx import get_detector
from .detect.tiles import detect_tiled
from .rows.scale import choose_scale
from .types import WARNING, Detections, FieldInfo, FieldPlan, PlannedPath, RowSpacing


@dataclass(frozen=True)
class FieldResult:
    """Everything ``plan_field`` learned about one field.

    mask: (H, W) bool net px (True = row; as read, gaps not bridged); grid: net px -> src px; spacing: the row spacing
    in src px (estimated or from --row-spacing); detections and planned: net px; plan: WGS84.
    notes: sentences for the user (what scale was used and why); seconds: time per stage.
    """

    info: FieldInfo
    spacing: RowSpacing
    spacing_m: float
    grid: georef.NetGrid
    mask: np.ndarray
    detections: Detections
    planned: PlannedPath
    plan: FieldPlan
    notes: list[str] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)


_OCCUPANCY: dict = {}


def field_occupancy(info: FieldInfo, config: Config):
    """``field.check_occupancy`` once per raster file (and version) and process: the parts
    of a raster split into blocks share it (on a 20,000 px raster it costs 1 s a part)."""
    from .field.raster import check_occupancy

    st = Path(info.path).stat()
    key = (str(Path(info.path).resolve()), st.st_size, st.st_mtime_ns, info.invert, info.threshold,
           info.rows_value, config.inverted_warn_fraction)
    if key not in _OCCUPANCY:
        _OCCUPANCY.clear()
        _OCCUPANCY[key] = check_occupancy(info, config)
    return _OCCUPANCY[key]


def plan_field(path, config: Config = DEFAULT, invert: bool = False, model_path=None, progress=None,
               part=None) -> FieldResult:
    """Plan one GeoTIFF field. Raises InputError for a bad input, ModelError for a bad model.

    part: a ``blocks.FieldPart`` (a block or parcel: a src px window and polygon of the
    raster); only it is read and planned, and the plan carries its field_id and attrs."""
    from .rows.blocks import part_row_spacing
    from .field.parcels import read_part
    from .field.raster import open_field, read_mask, resampled_length
    from .plan.astar import plan_path
    from .rows.gaps import bridge_gaps

    seconds = {}
    t0 = time.perf_counter()
    info = open_field(path, invert=invert, threshold=config.mask_threshold, rows_value=config.rows_value)
    occupancy = field_occupancy(info, config)
    detector = get_detector(model_path)
    if config.conf_threshold is None:
        config = config.with_(conf_threshold=detector.conf_threshold)
    c0, r0, w, h = (0, 0, info.width, info.height) if part is None else part.window
    estimated = None if part is None else part_row_spacing(info, part)
    spacing, spacing_m, factor, notes = choose_scale(info, detector, config, estimated, (h, w))
    notes = [WARNING + w for w in occupancy.warnings] + ([info.values_note] if info.values_note else []) + notes
    # one ratio on both axes, so net = (src - offset) * factor exactly (georef.NetGrid)
    ratio = 1.0 / factor
    out_shape = (resampled_length(h, ratio), resampled_length(w, ratio))
    grid = georef.NetGrid(scale=factor, col_off=float(c0), row_off=float(r0))
    if part is None:
        occ, valid = read_mask(info, ratio=ratio)
        mask = occ & valid
    else:
        mask = read_part(info, part, out_shape, ratio)
        if not mask.any():
            raise InputError(f"{info.path}: {part.field_id} holds no occupied pixels")
    seconds["read"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    spacing_net = spacing.spacing_px * grid.scale
    gap_spacings = config.max_gap_spacings if config.max_gap_m is None else config.max_gap_m / spacing_m
    bridged = bridge_gaps(mask, gap_spacings * spacing_net, spacing_net)
    seconds["bridge"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    det = detect_tiled(detector, bridged, config, progress)
    seconds["detect"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    clearance_px = config.clearance_m / spacing_m * spacing_net
    # on the bridged mask: no lane is split at a gap, and the path never crosses a row through one
    planned = plan_path(bridged, det, config, clearance_px=clearance_px)
    seconds["plan"] = time.perf_counter() - t0
    if progress:
        progress("plan", 1, 1)

    t0 = time.perf_counter()
    plan = georeference(info, grid, planned, part.field_id if part else None, part.attrs if part else None)
    seconds["georef"] = time.perf_counter() - t0
    notes = notes + [f"ignored {s} (net px)" for s in planned.waypoints.ignored]
    return FieldResult(info, spacing, spacing_m, grid, mask, det, planned, plan, notes, seconds)


def georeference(info: FieldInfo, grid: georef.NetGrid, planned: PlannedPath,
                 field_id: str | None = None, attrs: dict | None = None) -> FieldPlan:
    """A planned path in net px -> a FieldPlan in WGS84."""
    wp = planned.waypoints

    def lonlat(xy: np.ndarray) -> np.ndarray:
        if len(xy) == 0:
            return np.zeros((0, 2))
        return georef.net_to_lonlat(xy, grid, info.transform, info.crs)

    path_ll = lonlat(planned.xy)
    return FieldPlan(
        name=info.name,
        field_id=field_id or info.name,
        path_lonlat=path_ll,
        wp_lonlat=lonlat(wp.xy),
        wp_order=np.arange(len(wp), dtype=int),
        wp_group=np.where(np.asarray(wp.group) == 0, "A", "B"),
        wp_lane=np.asarray(wp.lane, int),
        wp_conf=np.asarray(wp.conf, float),
        length_m=georef.geodesic_length_m(path_ll) if len(path_ll) > 1 else 0.0,
        lanes_total=planned.lanes_total,
        lanes_planned=planned.lanes_planned,
        left_out=list(planned.left_out),
        attrs=dict(attrs or {}),
    )


@dataclass(frozen=True)
class Outputs:
    """Where one field's results go (None: not asked)."""

    path: Path | None = None
    waypoints: Path | None = None
    mavlink: Path | None = None
    qgc: Path | None = None
    nav2: Path | None = None
    preview: Path | None = None

    def files(self) -> list[Path]:
        return [p for p in (self.path, self.waypoints, self.mavlink, self.qgc, self.nav2, self.preview) if p]


@dataclass(frozen=True)
class MissionSettings:
    altitude: float = 0.0
    speed: float | None = None
    simplify_m: float = DEFAULT.mission_simplify_m
    vehicle: str = "rover"


def check_outputs(outputs: Outputs, overwrite: bool) -> None:
    """Fail before any work when an output cannot be written (exists, bad folder, bad type)."""
    from .atomic import check_writable
    from .export.vector import output_format

    if outputs.path:
        output_format(outputs.path)
    if outputs.waypoints:
        output_format(outputs.waypoints)
    check_writable(outputs.files(), overwrite)


def write_outputs(result: FieldResult, outputs: Outputs, missions: MissionSettings, overwrite: bool) -> list[Path]:
    """Write the vector files, missions and preview of one planned field (each atomically)."""
    from .export.vector import write_plans
    from .export.mission import vertex_indices, write_missions

    written = []
    plan = result.plan
    if outputs.path or outputs.waypoints:
        written += write_plans([plan], outputs.path or outputs.waypoints,
                               outputs.waypoints if outputs.path else None, overwrite=overwrite)
    if (outputs.mavlink or outputs.qgc or outputs.nav2) and len(plan.path_lonlat) > 1:
        keep = vertex_indices(plan.path_lonlat, plan.wp_lonlat) if len(plan.wp_lonlat) else None
        write_missions(plan.path_lonlat, keep, mavlink=outputs.mavlink, qgc=outputs.qgc, nav2=outputs.nav2,
                       altitude=missions.altitude, speed=missions.speed, simplify_m=missions.simplify_m,
                       vehicle=missions.vehicle, overwrite=overwrite)
        written += [p for p in (outputs.mavlink, outputs.qgc, outputs.nav2) if p]
    if outputs.preview:
        from .export.preview import render_preview, save_png

        wp = result.planned.waypoints
        image = render_preview(result.mask, wp.xy, np.asarray(wp.group), result.planned.xy,
                               np.arange(len(wp)))
        save_png(outputs.preview, image, overwrite=overwrite)
        written.append(outputs.preview)
    return written


@dataclass(frozen=True)
class FieldReport:
    """What happened to one field of a run (small: this is what batch workers send back)."""

    input: str
    field_id: str
    status: str  # "ok", "incomplete", "failed", "skipped"
    lanes_total: int = 0
    lanes_planned: int = 0
    length_m: float = 0.0
    seconds: float = 0.0
    message: str = ""
    notes: tuple[str, ...] = ()
    written: tuple[str, ...] = ()


def run_field(path, outputs: Outputs, config: Config = DEFAULT, missions: MissionSettings = MissionSettings(),
              invert: bool = False, model_path=None, overwrite: bool = False, progress=None,
              part=None) -> FieldReport:
    """Plan one field (or one ``part`` of it, see ``plan_field``) and write its outputs.
    Raises the library's typed errors; a plan that left lanes out still writes what it
    planned and is reported as "incomplete"."""
    t0 = time.perf_counter()
    check_outputs(outputs, overwrite)
    result = plan_field(path, config, invert=invert, model_path=model_path, progress=progress, part=part)
    with all_or_nothing():  # interrupted while writing: none of this field's outputs appears
        written = write_outputs(result, outputs, missions, overwrite)
    return field_report(path, result, written, time.perf_counter() - t0)


def field_report(path, result: FieldResult, written, seconds: float) -> FieldReport:
    """The report of one planned field: "ok", or "incomplete" when lanes were left out."""
    planned = result.planned
    status = "ok" if planned.complete and planned.lanes_planned > 0 else "incomplete"
    message = "; ".join(planned.left_out) if planned.left_out else ""
    if planned.lanes_planned == 0 and not message:
        message = "no lane could be planned"
    return FieldReport(str(path), result.plan.field_id, status, planned.lanes_total, planned.lanes_planned,
                       result.plan.length_m, seconds, message, tuple(result.notes),
                       tuple(str(p) for p in written))


def raise_if_incomplete(report: FieldReport) -> None:
    if report.status == "incomplete":
        raise PlanIncomplete(f"{report.input}: planning incomplete ({report.lanes_planned} of "
                             f"{report.lanes_total} lanes): {report.message}; the rest was written")
