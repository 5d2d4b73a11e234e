"""Options shared by several subcommands, declared once (as rasterio's ``rio/options.py``), and
the checks every numeric option gets before any work starts."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

Overwrite = Annotated[bool, typer.Option("--overwrite", help="Replace existing outputs.")]
Verbose = Annotated[bool, typer.Option("--verbose", "-v", help="Details (and tracebacks) on errors.")]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars or tables.")]
Model = Annotated[Path | None, typer.Option("--model", help="ONNX model (default: the shipped one, or "
                                            "$DEEPWAY_MODEL).")]
ConfThreshold = Annotated[float | None, typer.Option("--conf-threshold", help="Waypoint confidence threshold "
                                                     "t_c (default: the model's metadata, else the paper's "
                                                     "0.9).")]
Clearance = Annotated[float | None, typer.Option("--clearance", help="Clearance from rows in metres "
                                                 "(default 0.3: half a typical robot width).")]
RowSpacing = Annotated[float | None, typer.Option("--row-spacing", help="Row spacing in metres (default: "
                                                  "estimated from the mask); used by every stage.")]
Workers = Annotated[int | None, typer.Option("--workers", help="Local worker processes (default: all cores; "
                                             "1 plans in this process).")]

# option -> (the check, what it must be), for ``check_numbers``
_RULES = {
    "conf_threshold": (lambda v: 0 < v < 1, "between 0 and 1"),
    "clearance": (lambda v: v >= 0, "a distance in metres, 0 or more"),
    "row_spacing": (lambda v: v > 0, "a positive distance in metres"),
    "m_per_px": (lambda v: v > 0, "a positive number of metres per px"),
    "astar_weight": (lambda v: v >= 0, "0 or more"),
    "simplify": (lambda v: v >= 0, "a distance in metres, 0 or more"),
    "workers": (lambda v: v >= 1, "at least 1"),
}


def check_numbers(**values) -> None:
    """Raise ``InputError`` naming the first option (``--conf-threshold`` for conf_threshold)
    whose value is not finite or out of its range; None values are not given and pass."""
    from deepway_gis.errors import InputError

    for name, value in values.items():
        if value is None:
            continue
        ok, what = _RULES[name]
        if not (math.isfinite(value) and ok(value)):
            raise InputError(f"--{name.replace('_', '-')} must be {what}, got {value}")
