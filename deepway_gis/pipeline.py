"""The whole chain for one field: GeoTIFF -> field -> scale -> detect -> order/plan -> georef.

``plan_field`` computes (no files written); ``run_field`` also writes the outputs a job asks
for and reports what happened. ``run_field`` is the unit of work of batch planning: its inputs
are file names and settings, its result is small.

Frames: the whole field is resampled once into one ``net px`` grid (``georef.NetGrid`` with
the resample factor; offset 0); tiles are windows of that grid; detections, ordering and the
planned path live in it; ``georef`` maps them to src px, the raster CRS and WGS84.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from . import georef
from .atomic import all_or_nothing
from .config import DEFAULT, Config
from .errors import InputError, PlanIncomplete
from .jit import in_background
from .options import check_config
from .detect.onnx import get_detector
from .detect.tiles import detect_tiled
from .rows.scale import FieldScale, choose_scale
from .types import (WARNING, Detections, FieldInfo, FieldLine, FieldPlan, OrderedWaypoints, PlannedPath, RowSpacing,
                    net_position)
from .export.mission import Implement
from .vehicle.coverage import VehiclePath


@dataclass(frozen=True)
class FieldResult:
    """Everything ``plan_field`` learned about one field.

    mask: (H, W) bool net px (True = row; as read, gaps not bridged); grid: net px -> src px; spacing: the row spacing
    in src px (estimated or from --row-spacing); detections and planned: net px; plan: WGS84.
    notes: sentences for the user (what scale was used and why); warnings: what the user must
    see even with -q (a mask that looks inverted); seconds: time per stage.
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
    scale: FieldScale | None = None
    warnings: list[str] = field(default_factory=list)
    vehicle: VehiclePath | None = None  # the drivable path, net px (what the missions drive)


_OCCUPANCY: dict = {}


def field_occupancy(info: FieldInfo, config: Config):
    """``field.check_occupancy`` once per raster file (and version) and process: the parts
    of a raster split into blocks share it (on a 20,000 px raster it costs 1 s a part)."""
    from .field.raster import check_occupancy, is_gdal_virtual

    if is_gdal_virtual(info.path):  # /vsigzip/...: no local file to stat
        version = (str(info.path), None, None)
    else:
        st = Path(info.path).stat()
        version = (str(Path(info.path).resolve()), st.st_size, st.st_mtime_ns)
    key = (*version, info.invert, info.threshold, info.rows_value, config.inverted_warn_fraction)
    if key not in _OCCUPANCY:
        _OCCUPANCY.clear()
        _OCCUPANCY[key] = check_occupancy(info, config)
    return _OCCUPANCY[key]


def plan_vehicle(mask: np.ndarray, detections: Detections, config: Config, scale: FieldScale,
                 spacing_px: float | None = None, valid: np.ndarray | None = None,
                 fine_rows=None, clear=None, prepared=None) -> VehiclePath:
    """Order and plan one field's detections (net px) as ``deepway plan`` does, for the vehicle
    ``config.robot`` (issue 17): every option in metres becomes net px through the field's
    ``scale``; ``spacing_px``: the row spacing in net px measured once for the field (None:
    the ordering measures it on the mask); valid: the mapped net px (nodata is not drivable);
    fine_rows: for the vehicle planner, the source raster's rows on its drivable sub-cells
    (``vehicle_fine_rows``; None: measured on ``mask``); clear: the source raster's rows the
    grid planner keeps its clearance from, which the vehicle planner checks a straight lane
    against exactly when no sub-cells hold it (``grid_source_rows``; None: the mask's, and for
    the vehicle planner the sub-cells alone). prepared: the grid planner's ``prepare_grid_path``
    of the same mask, scale, valid and clear, started before the detections were found.
    ``plan_field``, ``deepway evaluate`` and the benchmarks plan through this one function."""
    from .vehicle.coverage import plan_field_path

    if config.planner == "vehicle":
        return plan_field_path(mask, detections, config, scale.m_per_px, valid, spacing_px, fine_rows, clear)
    return grid_vehicle_path(mask, detections, config, scale, spacing_px, valid, clear, prepared)


def _grid_path_args(config: Config, scale: FieldScale, valid: np.ndarray | None) -> dict:
    """The grid planner's clearance (net px) and obstacles (nodata) for ``plan.astar``."""
    return {"clearance_px": scale.px(config.robot.clearance), "obstacles": None if valid is None else ~valid}


def prepare_grid_path(mask: np.ndarray, config: Config, scale: FieldScale, valid: np.ndarray | None,
                      clear, max_detections: int):
    """Start building the grid planner's search grid and corridors for ``grid_vehicle_path``
    (the same arguments) in the background (``plan.astar.prepare_path``): ``plan_field`` starts
    them before the network runs, for at most ``max_detections`` detections
    (``detection_cap``)."""
    from .plan.astar import prepare_path

    return prepare_path(mask, config, clear=clear, max_detections=max_detections,
                        **_grid_path_args(config, scale, valid))


SOURCE_ROWS_MAX_PX = 64_000_000  # a larger source is kept clear of on the net px grid instead


def grid_source_rows(info: FieldInfo, part, ratio: float, mask: np.ndarray, bridged: np.ndarray,
                     valid: np.ndarray | None):
    """What the grid planner keeps its clearance from (``plan.smooth.SourceRows``): the source
    raster's row pixels at their own resolution (of the part's window), and on the net px grid
    the gaps ``bridge_gaps`` closed and the ground that is not drivable (nodata, outside the
    part). None (the net px mask is used) when the window holds over SOURCE_ROWS_MAX_PX px."""
    from .field.raster import ANISOTROPY_CLEARANCE_REFINE, read_mask, read_mask_cover
    from .plan.smooth import SourceRows

    window = None if part is None else part.rio_window()
    w, h = (info.width, info.height) if window is None else (int(window.width), int(window.height))
    if w * h > SOURCE_ROWS_MAX_PX:
        return None
    extra = bridged & ~mask
    if valid is not None:
        extra |= ~valid
    if info.raster_shape is not None:
        # px not square on the ground: the squares that cover the raster's row px, on a grid m
        # times finer than the src px (the covering is at most one of its px too wide)
        m = max(1, min(ANISOTROPY_CLEARANCE_REFINE, math.isqrt(SOURCE_ROWS_MAX_PX // max(1, w * h))))
        occ, _ = read_mask_cover(info, window, (h * m, w * m), 1.0 / m)
        return SourceRows(occ, ratio * m, extra)
    occ, src_valid = read_mask(info, window)
    return SourceRows(occ & src_valid, ratio, extra)


def vehicle_fine_rows(info: FieldInfo, part, ratio: float, mask: np.ndarray, bridged: np.ndarray,
                      m_per_px: float | None = None):
    """The rows the vehicle planner's clearance is measured against (``turns.FineRows``): the
    source raster's row pixels covered by the drivable area's sub-cells (``ratio``: src px
    per net px; ``part``: a ``blocks.FieldPart`` or None), with the gaps ``bridge_gaps``
    closed (``bridged & ~mask``, net px) added; the rows outside the part's polygon too."""
    from .field.raster import read_mask_cover
    from .vehicle.turns import fine_factor

    f = fine_factor(mask.shape, m_per_px)
    shape = (mask.shape[0] * f, mask.shape[1] * f)
    window = None if part is None else part.rio_window()
    rows, valid = read_mask_cover(info, window, shape, ratio / f)
    # (not cut to the part's polygon: the rows outside it, a neighbouring parcel's, are kept
    # clear of too; the path crossed them)
    return _fine_rows(rows, valid, f, mask, bridged, whole=window is None)


def source_fine_rows(source: np.ndarray, ratio: float, mask: np.ndarray, bridged: np.ndarray,
                     m_per_px: float | None = None, source_valid: np.ndarray | None = None):
    """``vehicle_fine_rows`` of a source mask in memory (``deepway evaluate``: the dataset's
    mask after ``--resample``, (H, W) bool, True = row; source_valid: its mapped px or None,
    all): the same covering (``field.raster.mask_cover``) at ``ratio`` src px per net px of
    ``mask``, with the gaps bridged on the net mask added."""
    from .field.raster import mask_cover
    from .vehicle.turns import fine_factor

    f = fine_factor(mask.shape, m_per_px)
    rows, valid = mask_cover(source, source_valid, (mask.shape[0] * f, mask.shape[1] * f), ratio / f)
    return _fine_rows(rows, valid, f, mask, bridged, whole=True)


def _fine_rows(rows: np.ndarray, valid: np.ndarray, f: int, mask: np.ndarray, bridged: np.ndarray, whole: bool):
    """``turns.FineRows`` of the covered source rows and mapped sub-cells, with the bridged
    gaps added; valid None when the whole raster is planned and every sub-cell is mapped."""
    from .vehicle.turns import FineRows

    added = bridged & ~mask
    if added.any():
        rows |= np.repeat(np.repeat(added, f, axis=0), f, axis=1)
    if whole and valid.all():
        valid = None
    return FineRows(rows, valid, f)


def grid_vehicle_path(mask: np.ndarray, detections: Detections, config: Config, scale: FieldScale,
                      spacing_px: float | None = None, valid: np.ndarray | None = None,
                      clear=None, prepared=None) -> VehiclePath:
    """The "grid" planner (``plan.astar.plan_path``: A* on the rows grown by the robot's
    clearance; nodata, when ``valid`` is given, is an obstacle too) as a ``VehiclePath``: every
    waypoint is a kept vertex, each driven lane runs from its entry to its exit waypoint,
    nothing is driven in reverse."""
    from .plan.astar import plan_path

    planned = plan_path(mask, detections, config, spacing_px=spacing_px, clear=clear, prepared=prepared,
                        **_grid_path_args(config, scale, valid))
    xy, wp = planned.xy, planned.waypoints
    # the waypoints of the lanes driven only (as the vehicle planner gives them): the ends of a
    # lane left out are not on the path, and their nearest vertices, anywhere along it, pushed
    # every later waypoint's vertex past the lanes driven in between
    wp = _waypoints_of(wp, set(planned.driven))
    lanes = _lane_spans(wp, _waypoint_vertices(xy, wp.xy))
    # a lane the planner drove whose entry and exit are one vertex of the path (a pocket of
    # free space a few px long, between two inferred ends) is in no lanes layer and no mission:
    # it is left out, saying so, so that every count agrees (satellite img92 said "1 of 133
    # lanes planned" and wrote no path; a QA review)
    left_out, missed = list(planned.left_out), list(planned.missed)
    in_lanes = {lane for lane, _, _ in lanes}
    for lane in sorted(set(planned.driven) - in_lanes):
        ends = np.asarray(planned.waypoints.xy)[np.asarray(planned.waypoints.lane) == lane]
        reason = "too short to drive: its two ends are one point of the path (no lane between them)"
        left_out.append(f"lane {lane}: {reason}")
        missed.append((lane, np.asarray(ends, float).copy(), reason))
    if len(in_lanes) < len(set(planned.driven)):
        # the remaining lanes' vertices: the same path, the waypoints of the lanes kept
        wp = _waypoints_of(wp, in_lanes)
        lanes = _lane_spans(wp, _waypoint_vertices(xy, wp.xy))
    # every vertex stays in the missions: the path is straightened already as far as the
    # clearance allows (``plan.smooth.shortcut``), and simplifying it to the tolerance could cut
    # a corner by up to the tolerance, closer to a row than the clearance
    return VehiclePath(xy, np.arange(len(xy)), np.array(lanes, int).reshape(-1, 3), np.zeros(len(xy), bool), wp,
                       planned.lanes_total, len(lanes), left_out, tuple(missed), planned.corridors,
                       planned.waypoints)


def _waypoints_of(wp: OrderedWaypoints, lanes: set) -> OrderedWaypoints:
    """``wp`` with the waypoints of ``lanes`` only (``wp`` itself when it holds no other)."""
    kept = np.isin(wp.lane, list(lanes))
    if kept.all():
        return wp
    return OrderedWaypoints(wp.xy[kept], wp.conf[kept], wp.group[kept], wp.lane[kept],
                            list(wp.left_out), list(wp.ignored))


def _lane_spans(wp: OrderedWaypoints, keep: np.ndarray) -> list[tuple[int, int, int]]:
    """(lane, first vertex, last vertex) of each lane driven: from its entry (waypoint i) to
    its exit (i + 1), their path vertices ``keep``, the exit's after the entry's."""
    return [(int(wp.lane[i]), int(keep[i]), int(keep[i + 1])) for i in range(len(keep) - 1)
            if wp.lane[i] == wp.lane[i + 1] and (i == 0 or wp.lane[i - 1] != wp.lane[i]) and keep[i + 1] > keep[i]]


def _waypoint_vertices(xy: np.ndarray, wp_xy: np.ndarray) -> np.ndarray:
    """The path vertex (index into ``xy``) of each waypoint, in driving order: the waypoints
    are vertices of the path (the planner keeps them), each at or after the previous one's.
    The nearest vertex anywhere (as before) can lie on an earlier pass near the same place:
    a lane's exit then took its entry's vertex, the lane was in no lanes layer and no
    mission, and still counted as planned (satellite img31: 61 planned, 59 drawn; a QA review)."""
    if len(xy) == 0 or len(wp_xy) == 0:
        return np.zeros(0, int)
    keep = np.zeros(len(wp_xy), int)
    start = 0
    for k, p in enumerate(np.asarray(wp_xy, float)):
        d2 = ((xy[start:] - p) ** 2).sum(axis=1)
        exact = np.flatnonzero(d2 <= 1e-12)
        keep[k] = start + int(exact[0] if len(exact) else np.argmin(d2))
        start = keep[k]
    return keep


def plan_detections(mask: np.ndarray, detections: Detections, config: Config, scale: FieldScale,
                    spacing_px: float | None = None, fine_rows=None, clear=None) -> PlannedPath:
    """``plan_vehicle``'s path as a ``PlannedPath`` (what ``deepway evaluate`` scores);
    fine_rows, clear: as ``plan_vehicle``'s (``source_fine_rows`` and ``plan.smooth.SourceRows``
    for a mask in memory)."""
    return plan_vehicle(mask, detections, config, scale, spacing_px, fine_rows=fine_rows, clear=clear).planned()


def detection_cap(shape: tuple[int, int], spacing_px: float, config: Config) -> int:
    """The most detections ``cap_detections`` keeps on a net px grid of ``shape``."""
    area = shape[0] * shape[1] / max(spacing_px, 1.0) ** 2
    return max(config.min_detections_cap, int(config.max_detections_per_spacing2 * area))


def cap_detections(det: Detections, shape: tuple[int, int], spacing_px: float,
                   config: Config) -> tuple[Detections, str | None]:
    """At most ``config.max_detections_per_spacing2`` detections per spacing_px^2 of a net px
    grid of ``shape`` (and never fewer than ``config.min_detections_cap``): the most
    confident, and a sentence saying so when some were dropped (else None)."""
    cap = detection_cap(shape, spacing_px, config)
    if len(det) <= cap:
        return det, None
    keep = np.sort(np.argsort(-det.conf, kind="stable")[:cap])
    return Detections(det.xy[keep], det.conf[keep]), (
        f"the network found {len(det)} waypoints, more than a mask of rows gives ({cap} for this area); "
        f"planned with the {cap} most confident: is the mask clean (grey levels, JPEG noise, speckle)?")


def plan_field(path, config: Config = DEFAULT, invert: bool = False, model_path=None, progress=None,
               part=None, info: FieldInfo | None = None, lines: bool = True) -> FieldResult:
    """Plan one GeoTIFF field. Raises InputError for a bad input, ModelError for a bad model.

    lines: also trace the rows' and lanes' centre lines (``rows.rowmap``, the rows and lanes
    layers); False when no output holds them (``needs_lines``), a third of a field's time.

    part: a ``blocks.FieldPart`` (a block or parcel: a src px window and polygon of the
    raster); only it is read and planned, and the plan carries its field_id and attrs.
    info: the raster's ``FieldInfo`` when it was opened already (``blocks.split_field``)."""
    from .field.parcels import read_part_valid
    from .field.raster import open_field, read_mask, resampled_length, shear_warning
    from .rows.blocks import part_row_spacing
    from .rows.gaps import bridge_gaps
    from .plan.astar import BACKGROUND_MAX_PX
    from .rows.rowmap import map_rows, row_map

    check_config(config)  # a library caller's numbers, checked as the CLI's options are
    seconds = {}
    t0 = time.perf_counter()
    if info is None:
        info = open_field(path, invert=invert, threshold=config.mask_threshold, rows_value=config.rows_value)
    occupancy = field_occupancy(info, config)
    detector = get_detector(model_path)
    config = detector.thresholds(config)
    c0, r0, w, h = (0, 0, info.width, info.height) if part is None else part.window
    estimated = None if part is None else part_row_spacing(info, part)
    spacing, spacing_m, factor, notes = choose_scale(info, detector, config, estimated, (h, w))
    notes = ([info.values_note] if info.values_note else []) + notes
    # one ratio on both axes, so net = (src - offset) * factor exactly (georef.NetGrid)
    ratio = 1.0 / factor
    out_shape = (resampled_length(h, ratio), resampled_length(w, ratio))
    grid = georef.NetGrid(scale=factor, col_off=float(c0), row_off=float(r0))
    valid = None
    if part is None:
        occ, valid = read_mask(info, ratio=ratio)
        mask = occ & valid
    else:
        mask, valid = read_part_valid(info, part, out_shape, ratio)
        if not mask.any():
            raise InputError(f"{info.path}: {part.field_id} holds no occupied pixels")
    seconds["read"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    spacing_net = spacing.spacing_px * grid.scale
    gap_spacings = config.max_gap_spacings if config.max_gap_m is None else config.max_gap_m / spacing_m
    bridged = bridge_gaps(mask, gap_spacings * spacing_net, spacing_net)
    seconds["bridge"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    scale = FieldScale.of(spacing, spacing_m, factor)
    # on the bridged mask: no lane is split at a gap, and the path never crosses a row through one
    # the vehicle's clearance is to the source raster's row pixel edges, not to the net px
    # mask's (resampling moves them by up to a pixel)
    clear = grid_source_rows(info, part, ratio, mask, bridged, valid)
    # the grid planner's search grid and corridors need no detections: they are built in the
    # background while the network runs (on the other core; the wait is counted in "plan")
    prepared = (prepare_grid_path(bridged, config, scale, valid, clear, detection_cap(mask.shape, spacing_net, config))
                if config.planner == "grid" else None)
    seconds["plan"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    det = detect_tiled(detector, bridged, config, progress)
    det, too_many = cap_detections(det, mask.shape, spacing_net, config)
    seconds["detect"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    # the rows of the row map need no plan: traced in the background while the path is
    # planned (the network is done; the grid planner's lane searches use one core)
    spacing_rows = spacing.spacing_px * grid.scale
    rows_mapped = in_background(map_rows, mask, config, spacing_rows) if lines and mask.size <= BACKGROUND_MAX_PX else None
    fine_rows = (vehicle_fine_rows(info, part, ratio, mask, bridged, scale.m_per_px)
                 if config.planner == "vehicle" else None)
    vehicle = plan_vehicle(bridged, det, config, scale, spacing_net, valid, fine_rows, clear, prepared)
    prepared = None  # its result holds the search grid: freed now, before the row map (memory)
    planned = vehicle.planned()
    # each lane left out along the corridor the ordering traced, from one end to the other:
    # measured, placed, and (with no row map) drawn along it
    missed_lines = left_out_lines(planned, spacing_net)
    planned = explain_closed(planned, bridged if clear is None else clear, scale, config.robot.clearance,
                             spacing_net, missed_lines)
    planned = locate_left_out(planned, missed_lines)
    planned = replace(planned, left_out=[place_positions(n, info, grid) for n in planned.left_out],
                      missed=tuple((lane, ends, place_positions(why, info, grid)) for lane, ends, why in planned.missed),
                      waypoints=replace(planned.waypoints,
                                        ignored=[place_positions(n, info, grid) for n in planned.waypoints.ignored]))
    seconds["plan"] += time.perf_counter() - t0
    if progress:
        progress("plan", 1, 1)

    t0 = time.perf_counter()
    rm = None
    if lines:
        wp = planned.waypoints
        keep = np.isin(np.asarray(wp.lane), planned.driven)  # a lane the path could not reach is no lane line
        driven = replace(wp, xy=wp.xy[keep], conf=wp.conf[keep], group=np.asarray(wp.group)[keep],
                         lane=np.asarray(wp.lane)[keep])  # fmt: skip
        # the lanes' corridors are those the path was planned on (gaps bridged), the rows the mask's
        known = planned.corridors  # each lane's corridor centre line, by lane id (None: not known)

        def along(lane: int):
            return known[lane] if 0 <= lane < len(known) else None

        rm = row_map(mask, driven, config, spacing_px=spacing_rows, corridors=bridged,
                     left_out=[ends[:2] for _, ends, _ in planned.missed],
                     given=[along(int(lane)) for lane in driven.lane[0::2]],
                     left_out_given=[along(int(lane)) for lane, _, _ in planned.missed], rows_mapped=rows_mapped)
        rows_mapped = None  # (its result holds the rows' directions)
        # each lane left out along its corridor where the row map traced it, else between its
        # ends (the left_out layer and the preview draw these)
        planned = replace(planned, missed=tuple((lane, ends if line is None else line, reason) for
                                                (lane, ends, reason), line in zip(planned.missed, rm.left_out_lines)))
    elif planned.missed:
        # no row map: each lane left out along the corridor the ordering traced (the preview and
        # ``--left-out`` draw these), not straight across the field between its ends
        planned = replace(planned, missed=tuple((lane, missed_lines[lane], reason) for lane, _, reason in planned.missed))
    seconds["rowmap"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    attrs = dict(part.attrs) if part else {}
    back = np.asarray(vehicle.reverse, bool) if vehicle.reverse is not None else np.zeros(0, bool)
    if back.any():  # how many legs run in reverse: deepway export refuses such a path (its file cannot tell which)
        attrs["reverse_legs"] = int(np.count_nonzero(back[1:] & ~back[:-1]) + int(back[0]))
    plan = georeference(info, grid, planned, part.field_id if part else None, attrs or None, rm)
    seconds["georef"] = time.perf_counter() - t0
    notes = notes + [f"ignored {s}" for s in planned.waypoints.ignored[:MAX_LISTED]] + (
        [f"ignored {len(planned.waypoints.ignored) - MAX_LISTED} more detection(s) (--report or --verbose "
         "lists them all)"] if len(planned.waypoints.ignored) > MAX_LISTED else [])
    # what the user must see even with -q: the occupancy's warnings, the scale's (notes marked WARNING)
    warnings = (list(occupancy.warnings) + list(part.warnings if part is not None else ())
                + [n[len(WARNING):] for n in notes if n.startswith(WARNING)]
                + ([f"{info.name}: {too_many}"] if too_many else [])
                + ([f"{info.name}: {sheared}"] if (sheared := shear_warning(info)) else [])
                + ([f"{info.name}: the field crosses the antimeridian (180 deg longitude): its lines in the "
                    "WGS84 outputs jump between +180 and -180, and guidance lines cannot be exported from them"]
                   if georef.crosses_antimeridian(plan.path_lonlat) else []))
    notes = [n for n in notes if not n.startswith(WARNING)]
    return FieldResult(info, spacing, spacing_m, grid, mask, det, planned, plan, notes, seconds, scale, warnings,
                       vehicle)


CLOSED_REASONS = ("closed", "no centre line keeps the clearance")  # a lane closed at the clearance
UNREACHED = "no collision-free path reaches it"  # (``plan.astar``'s reason for a lane no path reaches)


def left_out_lines(planned: PlannedPath, reach: float) -> dict[int, np.ndarray]:
    """Lane id -> the polyline (K >= 2, 2) px of each lane of ``planned.missed`` along its
    corridor's centre line (``corridor_between``, within ``reach`` px of its two ends), else
    through its ends."""
    def known(lane: int):
        return planned.corridors[lane] if 0 <= lane < len(planned.corridors) else None

    return {lane: corridor_between(ends, known(lane), reach) for lane, ends, _ in planned.missed}


def explain_closed(planned: PlannedPath, rows, scale: FieldScale, clearance_m: float, spacing_px: float,
                   lines: dict[int, np.ndarray]) -> PlannedPath:
    """``planned`` with the reason of each lane closed at the clearance (``CLOSED_REASONS``)
    told in metres: how wide the lane is, or where it narrows, against the width the vehicle
    needs (twice the clearance). rows: the ``plan.smooth.SourceRows`` the clearance is kept
    from, or the net px mask (bool); lines: ``left_out_lines``."""
    from .plan.smooth import SourceRows, net_rows
    from .plan.widths import lane_widths

    # a lane nothing reaches (its ends in pockets of the free space) is told its width too, or
    # where it narrows under the vehicle (satellite_curved_dev img141's lanes 4-6: 1.2 m wide,
    # 0.36 m at their narrowest)
    closed = [(lane, ends, reason) for lane, ends, reason in planned.missed
              if reason.startswith(CLOSED_REASONS) or reason == UNREACHED]
    if not closed or not clearance_m > 0:
        return planned
    rows = rows if isinstance(rows, SourceRows) else net_rows(rows)
    need = 2.0 * clearance_m
    # to the cm, the need rounded up and a width that would round to it down: "narrows to
    # 1.00 m ..., under the 1.00 m the vehicle needs" read as if the lane fitted (0.996 m)
    up = math.ceil(need * 100 - 1e-9) / 100

    def shown(v: float) -> str:
        return f"{round(v, 2) if round(v, 2) < up else math.floor(v * 100) / 100:.2f}"

    told, cache = {}, {}
    for lane, _, reason in closed:
        line = lines[lane]
        widths = lane_widths(rows, line, spacing_px, scale.px(need), cache)
        if widths is None:
            continue
        typical, narrowest, where = scale.metres(widths[0]), scale.metres(widths[1]), widths[2]
        if len(line) <= 2:  # no corridor traced: a curved lane may leave the chord between its ends
            narrowest, where = typical, None
        wide, narrow, needed = shown(typical), shown(narrowest), f"{up:.2f}"
        if typical < need:
            told[lane] = f"{reason}: about {wide} m wide, narrower than the {needed} m the vehicle needs"
        elif narrowest < need:
            told[lane] = (f"{reason}: it narrows to {narrow} m"
                          + (f" at {net_position(where)}" if where is not None else "")
                          + f", under the {needed} m the vehicle needs")
    if not told:
        return planned
    tail = " (twice --clearance)"
    told = {lane: text + tail for lane, text in told.items()}
    left_out = [f"lane {_lane_of(n)}: {told[_lane_of(n)]}" if _lane_of(n) in told else n for n in planned.left_out]
    missed = tuple((lane, ends, told.get(lane, reason)) for lane, ends, reason in planned.missed)
    return replace(planned, left_out=left_out, missed=missed)


def locate_left_out(planned: PlannedPath, lines: dict[int, np.ndarray]) -> PlannedPath:
    """``planned`` with each lane left out placed in its note: "lane 2 at [net X Y]: ..."
    (the middle of its line, ``left_out_lines``; ``place_positions`` gives it in the CRS and
    lon/lat). The ``left_out`` layer's reasons stay as they are (the layer has the lines)."""
    where = {}
    for lane, line in lines.items():
        at = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
        half = 0.5 * at[-1]
        where[lane] = np.array([np.interp(half, at, line[:, 0]), np.interp(half, at, line[:, 1])])
    if not where:
        return planned
    left_out = []
    for n in planned.left_out:
        lane = _lane_of(n)
        left_out.append(f"lane {lane} at {net_position(where[lane])}: {n.partition(': ')[2]}" if lane in where else n)
    return replace(planned, left_out=left_out)


def _lane_of(note: str) -> int | None:
    """The lane id of a note "lane N: ...", else None."""
    head, sep, _ = note.partition(": ")
    if sep and head.startswith("lane ") and head[5:].isdigit():
        return int(head[5:])
    return None


def place_positions(text: str, info: FieldInfo, grid: georef.NetGrid) -> str:
    """``text`` with each position tagged ``[net X Y]`` (``types.net_position``) given in the
    raster's CRS and in lon/lat (issue 16: never in net px)."""
    import re

    from .field.raster import crs_decimals, crs_label
    from .types import NET_POSITION

    decimals = crs_decimals(info)

    def one(m) -> str:
        src = georef.net_to_src(np.array([[float(m.group(1)), float(m.group(2))]]), grid)
        x, y = georef.src_to_crs(src, info.transform)[0]
        lon, lat = georef.wrap_lon(georef.crs_to_lonlat(np.array([[x, y]]), info.crs))[0]
        crs = crs_label(info)
        where = f"{x:.{decimals}f}, {y:.{decimals}f}"
        return f"({where} {crs}; lon {lon:.6f}, lat {lat:.6f})"

    return re.sub(NET_POSITION, one, text)


# A console line names at most this many lanes left out or detections ignored, then a count;
# the report JSON (``FieldReport.left_out`` / ``ignored``) holds them all.
MAX_LISTED = 3


def listing(items, limit: int = MAX_LISTED) -> str:
    """``items`` joined by "; ", the first ``limit`` of them and a count of the rest."""
    items = list(items)
    shown = "; ".join(items[:limit])
    return shown + (f"; and {len(items) - limit} more (--report or --verbose lists them all)"
                    if len(items) > limit else "")


def field_lines(info: FieldInfo, grid: georef.NetGrid, rm) -> tuple[list[FieldLine], list[FieldLine]]:
    """A ``rows.rowmap.RowMap`` (net px) -> (rows, lanes) as FieldLines in WGS84, lengths
    geodesic, lane widths in metres across the rows."""

    lines = [r.xy for r in rm.rows] + [ln.xy for ln in rm.lanes]
    # one transformation for all the lines (pyproj's cost is mostly per call)
    every = georef.net_to_lonlat(np.concatenate(lines), grid, info.transform, info.crs) if lines else None
    cuts = np.cumsum([len(xy) for xy in lines])[:-1]
    lonlats = iter(np.split(every, cuts) if lines else [])
    across_m = info.metres_per_px(rm.angle + math.pi / 2) / grid.scale  # per net px
    rows = []
    for r in rm.rows:
        ll = next(lonlats)
        rows.append(FieldLine(ll, {"row_id": r.row_id, "block": r.block,
                                   "length_m": georef.geodesic_length_m(ll), "gaps": r.gaps}))  # fmt: skip
    lanes = []
    for ln in rm.lanes:
        ll = next(lonlats)
        lanes.append(FieldLine(ll, {"lane_id": ln.lane_id, "order": ln.order, "direction": ln.direction,
                                    "length_m": georef.geodesic_length_m(ll),
                                    "width_m": ln.width_px * across_m, "block": ln.block}))  # fmt: skip
    return rows, lanes


def georeference(info: FieldInfo, grid: georef.NetGrid, planned: PlannedPath,
                 field_id: str | None = None, attrs: dict | None = None, rowmap=None) -> FieldPlan:
    """A planned path in net px -> a FieldPlan in WGS84 (with its rows and lanes when the
    ``rows.rowmap.RowMap`` of the field is given)."""
    wp = planned.waypoints

    def lonlat(xy: np.ndarray) -> np.ndarray:
        if len(xy) == 0:
            return np.zeros((0, 2))
        return georef.net_to_lonlat(xy, grid, info.transform, info.crs)

    path_ll = lonlat(planned.xy)
    rows, lanes = field_lines(info, grid, rowmap) if rowmap is not None else ([], [])
    missed = [FieldLine(lonlat(xy), {"lane_id": int(lane), "reason": reason})
              for lane, xy, reason in planned.missed]
    off = planned.left_out_waypoints()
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
        rows=rows,
        lanes=lanes,
        left_out_lanes=missed,
        left_out_wp_lonlat=lonlat(off.xy),
        left_out_wp_group=np.where(np.asarray(off.group) == 0, "A", "B"),
        left_out_wp_lane=np.asarray(off.lane, int),
        left_out_wp_conf=np.asarray(off.conf, float),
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
    rows: Path | None = None
    lanes: Path | None = None
    left_out: Path | None = None  # the lanes left out (issue 16's ``--left-out FILE``)

    def files(self) -> list[Path]:
        return [p for p in (self.path, self.waypoints, self.mavlink, self.qgc, self.nav2, self.preview,
                            self.rows, self.lanes, self.left_out) if p]  # fmt: skip


@dataclass(frozen=True)
class MissionSettings:
    """How a planned field's missions are written. simplify_m: their lateral tolerance (the
    planner's ``Config.mission_tolerance_m`` for ``deepway plan``); implement, turn_speed,
    max_items, split: see ``export.mission.write_missions`` and ``Drive``."""

    altitude: float = 0.0
    speed: float | None = None
    simplify_m: float = DEFAULT.mission_tolerance_m
    vehicle: str = "rover"
    implement: Implement | None = None
    turn_speed: float | None = None
    max_items: int = DEFAULT.mission_max_items
    split: bool = False


def check_outputs(outputs: Outputs, overwrite: bool) -> None:
    """Fail before any work when an output cannot be written (exists, bad folder, bad type)."""
    from .atomic import check_writable
    from .export.vector import output_format

    if outputs.path:
        output_format(outputs.path)
    for p in (outputs.waypoints, outputs.rows, outputs.lanes, outputs.left_out):
        if p:
            output_format(p)
    check_writable(outputs.files(), overwrite)


def write_outputs(result: FieldResult, outputs: Outputs, missions: MissionSettings,
                  overwrite: bool, turning_radius_m: float = 0.0) -> tuple[list[Path], list[str]]:
    """Write the vector files, missions and preview of one planned field (each atomically).
    Returns the files written and the warnings for the user: a plan with no path (no lane
    planned) writes no mission, and says so, naming a file of an earlier run left in place.
    turning_radius_m: the vehicle's, when it drove the plan on arcs (``write_missions``)."""
    from .export.vector import write_plans
    from .export.mission import Drive, write_missions

    written, warnings = [], []
    plan = result.plan
    mission_files = [p for p in (outputs.mavlink, outputs.qgc, outputs.nav2) if p]
    if mission_files and len(plan.path_lonlat) <= 1:
        stale = [str(p) for p in mission_files if Path(p).exists()]
        warnings.append(f"no mission written ({', '.join(str(p) for p in mission_files)}): no lane was planned"
                        + (f"; {', '.join(stale)} is from an earlier run" if stale else ""))
    if outputs.path or outputs.waypoints:
        written += write_plans([plan], outputs.path or outputs.waypoints,
                               outputs.waypoints if outputs.path else None, overwrite=overwrite,
                               rows_out=outputs.rows, lanes_out=outputs.lanes,
                               left_out_out=outputs.left_out)  # fmt: skip
    if mission_files and len(plan.path_lonlat) > 1:
        vehicle = result.vehicle
        drive = Drive(vehicle.lanes[:, 1:], vehicle.reverse, missions.implement, missions.turn_speed)
        done = write_missions(plan.path_lonlat, vehicle.keep, mavlink=outputs.mavlink, qgc=outputs.qgc,
                              nav2=outputs.nav2, altitude=missions.altitude, speed=missions.speed,
                              simplify_m=missions.simplify_m, vehicle=missions.vehicle, overwrite=overwrite,
                              drive=drive, max_items=missions.max_items, split=missions.split,
                              turning_radius_m=turning_radius_m)
        written += list(done.files)
    if outputs.preview:
        from .export.preview import MIN_SIDE_PX, render_preview, save_png

        wp = result.planned.waypoints
        p = result.planned
        # each waypoint labelled by its lane's id (the messages' "lane 4"), not its index
        image = render_preview(result.mask, wp.xy, np.asarray(wp.group), p.xy, np.asarray(wp.lane),
                               left_out=[ends for _, ends, _ in p.missed],
                               left_out_ids=[int(lane) for lane, _, _ in p.missed],
                               title=f"{result.info.name}: {plan.status}, {plan.lanes_planned} of "
                                     f"{plan.lanes_total} lanes planned", min_side=MIN_SIDE_PX)
        save_png(outputs.preview, image, overwrite=overwrite)
        written.append(outputs.preview)
    return written, warnings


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
    warnings: tuple[str, ...] = ()  # what the user must see even with -q (a mask that looks inverted)
    left_out: tuple[str, ...] = ()  # every lane or segment left out, with its reason (message lists a few)
    ignored: tuple[str, ...] = ()  # every detection the ordering could not use, with its reason
    skipped: bool = False  # planned by an earlier run whose outputs are complete; status is that run's
    # the georeferenced plan (for the batch's parent, which writes a raster's vector files);
    # not part of the report's JSON
    plan: FieldPlan | None = field(default=None, repr=False, compare=False)

    def summary(self) -> dict:
        """The report as JSON-ready values (without ``plan``)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "plan"}


def run_field(path, outputs: Outputs, config: Config = DEFAULT, missions: MissionSettings = MissionSettings(),
              invert: bool = False, model_path=None, overwrite: bool = False, progress=None,
              part=None, info: FieldInfo | None = None, lines: bool | None = None) -> FieldReport:
    """Plan one field (or one ``part`` of it, see ``plan_field``) and write its outputs: the one
    function that runs a field, for the CLI, the batch workers and QGIS (through the CLI).
    Raises the library's typed errors; a plan that left lanes out still writes what it
    planned and is reported as "incomplete". The report carries the plan (``plan``).
    lines: whether the plan carries the rows and lanes layers (None: when ``outputs`` holds
    them, ``needs_lines``; a batch worker, whose parent writes the vector files, is told)."""
    t0 = time.perf_counter()
    check_outputs(outputs, overwrite)
    if lines is None:
        lines = needs_lines(outputs.path, outputs.rows, outputs.lanes)
    result = plan_field(path, config, invert=invert, model_path=model_path, progress=progress, part=part,
                        info=info, lines=lines)
    with all_or_nothing():  # interrupted while writing: none of this field's outputs appears
        radius = config.robot.turning_radius_m if config.planner == "vehicle" else 0.0
        written, warnings = write_outputs(result, outputs, missions, overwrite, radius)
    return field_report(path, result, written, time.perf_counter() - t0, warnings)


def corridor_between(ends: np.ndarray, corridor, reach: float) -> np.ndarray:
    """The polyline (K, 2) px of a lane from its first end to its second (``ends`` (2, 2))
    along its corridor's centre line (``corridor`` (M, 2) or None) where that line passes
    within ``reach`` px of both ends, else the two ends."""
    from .rows.geometry import oriented_between

    ends = np.asarray(ends, float).reshape(-1, 2)
    if corridor is None or len(ends) != 2 or len(corridor) < 2:
        return ends
    a, b = ends
    line = oriented_between(corridor, a, b)
    if len(line) < 2 or max(np.hypot(*(line[0] - a)), np.hypot(*(line[-1] - b))) > reach:
        return ends
    return np.vstack([a, line, b])


def needs_lines(path, rows=None, lanes=None) -> bool:
    """Whether the outputs hold the rows' and lanes' centre lines: ``--rows`` or ``--lanes``,
    or a path file of a format with several layers (GeoPackage, KML)."""
    from .export.formats import vector_format

    if rows or lanes:
        return True
    fmt = vector_format(Path(path).suffix) if path else None
    return bool(fmt is not None and fmt.multi_layer)


def field_report(path, result: FieldResult, written, seconds: float, warnings=()) -> FieldReport:
    """The report of one planned field: "ok", or "incomplete" when lanes were left out."""
    planned = result.planned
    status = "ok" if planned.complete and planned.lanes_planned > 0 else "incomplete"
    message = listing(planned.left_out)
    if planned.lanes_planned == 0 and not message:
        message = "no lane could be planned"
    return FieldReport(str(path), result.plan.field_id, status, planned.lanes_total, planned.lanes_planned,
                       result.plan.length_m, seconds, message, tuple(result.notes),
                       tuple(str(p) for p in written), tuple(result.warnings) + tuple(warnings),
                       tuple(planned.left_out),
                       tuple(planned.waypoints.ignored), plan=result.plan)


def raise_if_incomplete(report: FieldReport) -> None:
    if report.status == "incomplete" and report.lanes_total == 0:
        ignored = f" ({len(report.ignored)} detections ignored)" if report.ignored else ""
        raise PlanIncomplete(f"{report.input}: no lanes found: {report.message}{ignored}; the rest was written")
    if report.status == "incomplete":
        raise PlanIncomplete(f"{report.input}: planning incomplete ({report.lanes_planned} of "
                             f"{report.lanes_total} lanes): {report.message}; the rest was written")
