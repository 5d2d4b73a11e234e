"""Options shared by several subcommands, declared once (as rasterio's ``rio/options.py``), and
the checks every numeric option gets before any work starts."""

from __future__ import annotations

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

def check_numbers(**values) -> None:
    """Raise ``InputError`` naming the first option (``--conf-threshold`` for conf_threshold)
    whose value is not finite or out of its range (``deepway_gis.options.RANGES``, with where
    each bound comes from); None values are not given and pass."""
    from deepway_gis.options import RANGES, check

    for name, value in values.items():
        check(f"--{name.replace('_', '-')}", value, RANGES[name])

Threshold = Annotated[float | None, typer.Option("--threshold", help="Soft mask (probabilities, grey levels): rows "
                                                "are the values >= T (default: half way between the smallest "
                                                "and largest value).")]
RowsValue = Annotated[float | None, typer.Option("--rows-value", help="Classed mask (e.g. 0/1/2): rows are the "
                                                 "pixels of this value.")]
