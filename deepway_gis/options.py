"""The user's options, checked before any work: numeric and mission options in their
ranges, and output names that neither repeat each other nor name an input.

Every check raises ``InputError`` with one sentence that names the option as the user typed
it (``--row-spacing``), so ``deepway plan`` and ``deepway export`` refuse a bad value in a
fraction of a second instead of after minutes of planning (or, worse, with exit 0 and a
wrong mission: ``--simplify nan`` used to keep only the lane ends). NaN and infinities are
refused everywhere; the ranges below say where their bounds come from.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .errors import InputError

VEHICLES = ("rover", "copter")  # mission.MAV_TYPE's keys


def is_gdal_virtual(path: Path | str) -> bool:
    """A GDAL virtual file system name (/vsigzip/f.tif.gz, /vsizip/a.zip/f.tif, /vsicurl/...):
    no local file of that name, GDAL opens it."""
    return str(path).startswith("/vsi")


def check_raster_exists(path: Path) -> None:
    """A raster named on the command line that does not exist is refused before the pipeline
    is imported (numba, rasterio, ...: about a second; ``deepway plan missing.tif`` took 0.9-1.4
    s to say so), with the message ``field.raster`` gives it."""
    if not is_gdal_virtual(path) and not Path(path).exists():
        raise InputError(f"{path}: no such file")


@dataclass(frozen=True)
class Range:
    """low <= value <= high (``open_low``: low < value; ``open_high``: value < high)."""

    low: float
    high: float
    open_low: bool = False
    open_high: bool = False

    def describe(self) -> str:
        low = None if math.isinf(self.low) else f"above {self.low:g}" if self.open_low else f"at least {self.low:g}"
        high = None if math.isinf(self.high) else f"below {self.high:g}" if self.open_high else f"at most {self.high:g}"
        return " and ".join(b for b in (low, high) if b) or "a finite number"

    def holds(self, v: float) -> bool:
        above = v > self.low if self.open_low else v >= self.low
        below = v < self.high if self.open_high else v <= self.high
        return math.isfinite(v) and above and below


# Row spacing: vineyards 1.5-3.5 m, orchards 3-8 m; 50 m is far beyond any row crop and keeps
# the resample factor finite (the factor checks of pipeline.choose_scale come after).
ROW_SPACING_M = Range(0.0, 50.0, open_low=True)
# Clearance from the rows: half a vehicle's width; 10 m is half the widest farm machinery.
CLEARANCE_M = Range(0.0, 10.0)
# A* heuristic weight w (paper eq. 5): below 1 only slows the search down (1 is optimal A*);
# above 10 the search is greedy and the paths stray far from the shortest.
ASTAR_WEIGHT = Range(1.0, 10.0)
# Confidence threshold t_c: a probability strictly between 0 and 1 (paper: 0.9).
CONF_THRESHOLD = Range(0.0, 1.0, open_low=True, open_high=True)
# Mission simplification (Douglas-Peucker) tolerance: 0 keeps every vertex; above 10 m (four
# row spacings of a vineyard) a simplified lane would cut through the rows beside it.
SIMPLIFY_M = Range(0.0, 10.0)
# Altitude above home: MAVLink stores it as float32; 10 km is above any ArduPilot mission.
ALTITUDE_M = Range(-1000.0, 10_000.0)
# Speed: MAV_CMD_DO_CHANGE_SPEED needs a positive speed; 100 m/s is beyond every rover and copter.
SPEED_MS = Range(0.0, 100.0, open_low=True)
# Local worker processes.
WORKERS = Range(1, 4096)
# Ground resolution given to ``deepway evaluate`` (--m-per-px) and ``deepway synth`` (--gsd):
# 1 mm to 1 km per pixel, from drone orthomosaics to the coarsest satellite products.
M_PER_PX = Range(0.001, 1000.0)
GSD_M = M_PER_PX
# Mission tolerance of deepway plan's lanes and turns (issue 17): a positive distance, at most
# SIMPLIFY_M's 10 m (it is the missions' simplification tolerance; a larger one was refused
# only when the missions were written, after the planning, as "simplify").
TOLERANCE_M = Range(0.0, 10.0, open_low=True)
# Mission items: at least one, at most MAVLink's own limit, 65,535 (its mission count is a
# uint16), which is the option's default (70,000 was accepted).
MAX_ITEMS = Range(1, 65535)
# Gaps along a row bridged (issue 15): 0 bridges none; 100 m of missing plants is far beyond any
# gap in a row (a longer one is a track or a headland) and bounds the bridging's line kernels.
MAX_GAP_M = Range(0.0, 100.0)
# Headland band (issue 17): ground within M m of the rows driven although unmapped; 100 m is
# far beyond any headland (a tractor with implement turns in under 20 m) and bounds the padding.
HEADLAND_M = Range(0.0, 100.0)
# deepway evaluate --target-spacing (px): the network's training spacings are 8-40 px; 2 px rows
# are no rows, and at 100 px an 800 px mask becomes 8,000 px a side (issue 15's 8x).
TARGET_SPACING_PX = Range(2.0, 100.0)
# deepway evaluate --max-gap-spacings: 0 bridges none; 20 spacings (about 100 m in a vineyard)
# is MAX_GAP_M's bound.
MAX_GAP_SPACINGS = Range(0.0, 20.0)
# Soft-mask threshold and the rows' value of a classed mask: any finite pixel value.
PIXEL_VALUE = Range(-math.inf, math.inf)

# option name (as a Python identifier) -> its range, for cli.options.check_numbers
RANGES = {
    "row_spacing": ROW_SPACING_M, "clearance": CLEARANCE_M, "astar_weight": ASTAR_WEIGHT,
    "conf_threshold": CONF_THRESHOLD, "simplify": SIMPLIFY_M, "altitude": ALTITUDE_M, "speed": SPEED_MS,
    "workers": WORKERS, "m_per_px": M_PER_PX, "tolerance": TOLERANCE_M, "max_items": MAX_ITEMS,
    "max_gap": MAX_GAP_M, "headland": HEADLAND_M, "threshold": PIXEL_VALUE, "rows_value": PIXEL_VALUE,
    "target_spacing": TARGET_SPACING_PX, "max_gap_spacings": MAX_GAP_SPACINGS,
}


# Config field -> its range: a library caller's Config is checked as the CLI's options are
# (``check_config``; a QA review: Config(astar_weight=-1) searched without a word)
CONFIG_RANGES = {
    "conf_threshold": CONF_THRESHOLD, "row_spacing_m": ROW_SPACING_M, "astar_weight": ASTAR_WEIGHT,
    "max_gap_m": MAX_GAP_M, "max_gap_spacings": MAX_GAP_SPACINGS, "headland_m": HEADLAND_M,
    "mission_simplify_m": SIMPLIFY_M, "mission_tolerance_m": TOLERANCE_M, "mission_max_items": MAX_ITEMS,
    "mask_threshold": PIXEL_VALUE, "rows_value": PIXEL_VALUE, "target_spacing_px": TARGET_SPACING_PX,
    "suppression_px": Range(0.0, math.inf), "centre_cost": Range(0.0, 1000.0),
    "tile_px": Range(64, 16384), "tile_overlap_px": Range(0, 4096),
}


def check_config(config) -> None:
    """InputError naming the field (``Config.astar_weight must be ...``) when a number of a
    ``config.Config`` is not finite or outside its option's range; the tiles' overlap must
    be less than half a tile. ``pipeline.plan_field`` and ``deepway evaluate``'s library call
    check their config with it before any work."""
    for name, limits in CONFIG_RANGES.items():
        value = getattr(config, name, None)
        if value is not None and not (isinstance(value, (int, float)) and limits.holds(float(value))):
            raise InputError(f"Config.{name} must be {limits.describe()}, got {value!r}")
    if 2 * config.tile_overlap_px >= config.tile_px:
        raise InputError(f"Config.tile_overlap_px must be less than half Config.tile_px ({config.tile_px}), "
                         f"got {config.tile_overlap_px}")


def check(option: str, value: float | None, limits: Range) -> None:
    """InputError unless ``value`` (None: not given) is finite and inside ``limits``."""
    if value is None:
        return
    if not limits.holds(float(value)):
        raise InputError(f"{option} must be {limits.describe()}, got {value}")


def check_mission(vehicle: str, altitude: float, speed: float | None, simplify_m: float | None,
                  prefix: str = "--") -> None:
    """The mission options of ``plan`` and ``export``."""
    if vehicle not in VEHICLES:
        raise InputError(f"{prefix}vehicle must be one of {', '.join(VEHICLES)}, got {vehicle!r}")
    check(f"{prefix}altitude", altitude, ALTITUDE_M)
    check(f"{prefix}speed", speed, SPEED_MS)
    check(f"{prefix}simplify", simplify_m, SIMPLIFY_M)
    if vehicle == "copter" and not altitude > 0:
        raise InputError(f"a copter mission needs {prefix}altitude above 0 m (its height above home)")


def check_turn_speed(turn_speed: float | None, speed: float | None) -> None:
    """``--turn-speed`` (deepway plan): a speed, and only with ``--speed`` (the lane speed a
    mission returns to after each turn)."""
    if turn_speed is None:
        return
    if speed is None:
        raise InputError("--turn-speed needs --speed (the lane speed to return to after a turn)")
    check("--turn-speed", turn_speed, SPEED_MS)


def _file_key(path: Path) -> tuple:
    """The same key for two names of one file: its inode when it exists, else its real path."""
    try:
        st = path.stat()
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        return ("path", os.path.realpath(path))


def read_files(path) -> list[Path]:
    """The files on disk that reading the input ``path`` reads: the archive of a GDAL
    virtual file system name (/vsizip/fields.zip/a.tif, /vsigzip/f.tif.gz, /vsitar/...), the
    sources of a VRT (and the VRT), else the path itself. An output may name none of them:
    ``--report fields.zip --overwrite`` replaced the archive a /vsizip/ input was read from."""
    import re

    text = str(path)
    if text.startswith("/vsi"):
        rest = re.sub(r"^(/vsi[a-z0-9_]+/)+", "", text)
        if rest.startswith("{") and "}" in rest:
            rest = rest[1:rest.index("}")]
        parts = rest.split("/")
        for k in range(1, len(parts) + 1):  # the archive: the shortest leading part that is a file
            head = "/".join(parts[:k]) or "/"
            if os.path.isfile(head):
                return [Path(head)]
        return []  # (a network name, /vsicurl/...: nothing on this disk)
    files = [Path(text)]
    if Path(text).suffix.lower() == ".vrt" and Path(text).is_file():
        try:
            import rasterio

            with rasterio.open(text) as src:
                files += [Path(f) for f in src.files if not str(f).startswith("/vsi")]
                files += [g for f in src.files if str(f).startswith("/vsi") for g in read_files(f)]
        except Exception:  # noqa: BLE001 (an unreadable VRT is refused when it is read)
            pass
    return files


def check_output_names(named: dict[str, Path | None], inputs: Sequence[Path], folder: bool = False) -> None:
    """Before any work: no output names an input, and no two options name one file (a
    Shapefile counts with its sidecar files), so nothing is written twice or over an input,
    with or without --overwrite.

    named: {option as typed: path or None}. folder: several rasters, -o names a folder and
    the per-field options are names inside it (compared by name); --report stays a path.
    -o and --waypoints may name one .gpkg or .kml (it holds both layers)."""
    from .atomic import sidecars
    from .export.formats import VECTOR_FORMATS

    multi_layer = {f.extension for f in VECTOR_FORMATS.values() if f.multi_layer}

    given = {k: Path(v) for k, v in named.items() if v is not None and not (folder and k == "-o")}
    shared = {k for k in ("-o", "--waypoints") if k in given and given[k].suffix.lower() in multi_layer}
    ins = {_file_key(f): Path(p) for p in inputs for f in read_files(p)}
    seen: dict[tuple, str] = {}
    for option, path in given.items():
        by_name = folder and option != "--report"
        for part in sidecars(path):
            key = ("name", part.name) if by_name else _file_key(part)
            if key in ins:
                raise InputError(f"{option} {path} is the input {ins[key]}; choose another output name")
            other = seen.get(key)
            if other is not None and other != option and not {other, option} <= shared:
                raise InputError(f"{other} and {option} both name {path}; give each output its own file")
            seen[key] = option


# What each file output must be called (its format follows from the option, not the name: a
# PNG written as ``y.jpg`` or QGroundControl's JSON as ``z.waypoints`` opens as neither)
OUTPUT_SUFFIXES = {"--preview": (".png",), "--qgc": (".plan",), "--mavlink": (".waypoints", ".txt"),
                   "--nav2": (".yaml", ".yml")}


def check_output_suffixes(named: dict[str, Path | None], fmt: str | None = None) -> None:
    """Before any work: each output of ``OUTPUT_SUFFIXES`` named with its format's extension,
    and ``--format`` one of the vector formats (also when a single raster does not use it)."""
    from .export.formats import VECTOR_FORMATS

    for option, path in named.items():
        allowed = OUTPUT_SUFFIXES.get(option)
        if path is None or allowed is None or Path(path).suffix.lower() in allowed:
            continue
        if Path(path).exists() and not Path(path).is_file():
            continue  # a folder or a device: refused as such (``atomic.check_writable``)
        raise InputError(f"{option} {path}: the file must end in {' or '.join(allowed)}")
    if fmt is not None and fmt not in VECTOR_FORMATS:
        raise InputError(f"--format must be one of {', '.join(VECTOR_FORMATS)}, got {fmt}")


def check_value_options(threshold: float | None, rows_value: float | None, invert: bool) -> None:
    """How a mask's values say "row": ``--rows-value`` names the rows' value exactly, so it
    takes neither ``--threshold`` nor ``--invert`` (both were accepted, and ignored)."""
    if rows_value is None:
        return
    other = [name for name, given in (("--threshold", threshold is not None), ("--invert", invert)) if given]
    if other:
        raise InputError(f"--rows-value {rows_value:g} names the rows' pixel value; it takes no {' or '.join(other)}")
