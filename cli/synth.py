"""Generate synthetic row-crop fields in the public dataset format (imgN.png + waypoints.csv)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from .common import Overwrite, Quiet, Verbose, run


class Placement(str, Enum):
    paper = "paper"
    followup = "followup"


def synth(
    out_dir: Annotated[Path, typer.Argument(help="Dataset folder to create (must be empty).")],
    n: Annotated[int, typer.Option("--n", help="Number of fields.")] = 3000,
    seed: Annotated[int, typer.Option("--seed", help="Set seed: field i of a seed is always the same.")] = 0,
    curved: Annotated[bool, typer.Option("--curved", help="Bend the rows smoothly.")] = False,
    placement: Annotated[
        Placement, typer.Option("--placement", help="Waypoint convention: DeepWay paper or follow-up paper.")
    ] = Placement.followup,
    geotiff: Annotated[bool, typer.Option("--geotiff", help="Also write georeferenced imgN.tif (1 = row).")] = False,
    preview: Annotated[bool, typer.Option("--preview", help="Also write preview/imgN.png overlays.")] = False,
    size: Annotated[int, typer.Option("--size", help="Field image side, px.")] = 800,
    crs: Annotated[str, typer.Option("--crs", help="CRS of the GeoTIFFs (projected or geographic).")] = "EPSG:32632",
    gsd: Annotated[float, typer.Option("--gsd", help="GeoTIFF ground resolution, metres per pixel.")] = 0.25,
    row_cut_rate: Annotated[
        float, typer.Option("--row-cut-rate", help="Share of row ends cut 0.7-2.7 spacings short (single short rows).")
    ] = 0.04,
    gap_rate: Annotated[
        float, typer.Option("--gap-rate", help="Gaps of 0.4-1.4 row spacings (missing plants) per spacing of row "
                            "length, e.g. 0.03 (at most 1); not row ends.")
    ] = 0.0,
    shapes: Annotated[
        bool, typer.Option("--shapes", help="Rows shaped as real vineyards': L bends, S curves, fans, wavy field "
                           "boundaries (instead of --curved's arcs and waves).")
    ] = False,
    workers: Annotated[int, typer.Option("--workers", help="Worker processes.")] = 2,
    overwrite: Overwrite = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    def body():
        from rich.progress import Progress

        from deepway_gis.learn.synth_files import SynthOptions, write_dataset
        from deepway_gis.options import GSD_M, WORKERS, check

        check("--gsd", gsd, GSD_M)
        check("--workers", workers, WORKERS)
        options = SynthOptions(size, curved, placement.value, geotiff, preview, crs, gsd, row_cut_rate, gap_rate, shapes)
        with Progress(disable=quiet, transient=True) as bar:
            task = bar.add_task("fields", total=n)
            seconds = write_dataset(
                out_dir, n, seed, options, overwrite, workers, lambda done: bar.update(task, completed=done)
            )
        if not quiet:
            typer.echo(f"wrote {n} fields to {out_dir} in {seconds:.1f} s")

    run(body, verbose)
