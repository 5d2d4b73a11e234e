"""Write robot missions (MAVLink WPL, QGroundControl .plan, Nav2 YAML) and guidance lines for farm machinery (ISOXML, zipped Shapefile, AgOpenGPS, Nav2 row coverage) from a planned path.

PATH_FILE is a path written by `deepway plan` (.geojson, .kml, .shp or .gpkg, any CRS). The guidance outputs need its rows and lanes layers: a .gpkg or .kml written by `deepway plan`.

The path's vertices are the missions' items, as `deepway plan` wrote them (its path keeps the clearance between every two of them). --simplify S simplifies it to S metres, keeping every lane end (the waypoints in PATH_FILE, a .gpkg or .kml holds them, or in --waypoints): fewer items, but the mission may then pass up to S m closer to the rows than the planned clearance (a warning says so).

With several fields in PATH_FILE, each gets its own missions, the field_id added before the extension: --qgc m.plan gives m_<field_id>.plan.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import Overwrite, Verbose, run, warn


def export(
    path_file: Annotated[Path, typer.Argument(help="Path written by deepway plan (.geojson/.kml/.shp/.gpkg).")],
    mavlink: Annotated[
        Path | None, typer.Option("--mavlink", help="QGC WPL 110 mission (.waypoints).")
    ] = None,
    qgc: Annotated[Path | None, typer.Option("--qgc", help="QGroundControl mission (.plan).")] = None,
    nav2: Annotated[Path | None, typer.Option("--nav2", help="ROS 2 Nav2 GPS waypoints (.yaml).")] = None,
    waypoints: Annotated[
        Path | None,
        typer.Option("--waypoints", help="Waypoints from deepway plan --waypoints: lane ends to keep."),
    ] = None,
    altitude: Annotated[float, typer.Option("--altitude", help="Metres above home.")] = 0.0,
    speed: Annotated[float | None, typer.Option("--speed", help="Speed in m/s (DO_CHANGE_SPEED).")] = None,
    isoxml: Annotated[Path | None, typer.Option("--isoxml", help="ISOXML folder (TASKDATA.XML): boundary "
                                                "and one AB or curve guidance pattern per lane.")] = None,
    agopengps: Annotated[Path | None, typer.Option("--agopengps", help="AgOpenGPS field folder (Field.txt, "
                                                   "Boundary.txt, TrackLines.txt).")] = None,
    guidance: Annotated[Path | None, typer.Option("--guidance", help="Zipped Shapefile (.shp.zip) of the "
                                                  "boundary and the lane guidance lines.")] = None,
    nav2_rows: Annotated[Path | None, typer.Option("--nav2-rows", help="Nav2 row coverage field (.gml: "
                                                   "boundary polygon and row lines).")] = None,
    simplify: Annotated[
        float, typer.Option("--simplify", help="Simplification tolerance in metres (default 0: the planned "
                            "path's vertices, which keep its clearance; S > 0 may come up to S m closer "
                            "to the rows).")
    ] = 0.0,
    vehicle: Annotated[str, typer.Option("--vehicle", help="rover or copter.")] = "rover",
    overwrite: Overwrite = False,
    verbose: Verbose = False,
) -> None:
    outputs = {k: p for k, p in (("mavlink", mavlink), ("qgc", qgc), ("nav2", nav2)) if p is not None}
    lines_out = {k: p for k, p in (("isoxml", isoxml), ("agopengps", agopengps), ("guidance", guidance),
                                   ("nav2_rows", nav2_rows)) if p is not None}  # fmt: skip
    if not outputs and not lines_out:
        raise typer.BadParameter("give at least one of --mavlink, --qgc, --nav2, --isoxml, --agopengps, "
                                 "--guidance, --nav2-rows", param_hint="outputs")

    def body():
        from deepway_gis.options import check_mission, check_output_names, check_output_suffixes

        # before any work: the mission options, and no output naming the path file, the
        # waypoints file or another output (with --overwrite too)
        if outputs:
            check_mission(vehicle, altitude, speed, simplify)
        check_output_names({f"--{k.replace('_', '-')}": p for k, p in {**outputs, **lines_out}.items()},
                           [p for p in (path_file, waypoints) if p is not None])
        check_output_suffixes({f"--{k}": p for k, p in outputs.items()})
        from deepway_gis.atomic import all_or_nothing
        from deepway_gis.export.guidance import export_guidance
        from deepway_gis.export.mission import export_missions

        # every output of the run appears together, or none (Ctrl-C, a full disk): the guidance
        # files were written as each was done, and stayed when the missions after them failed;
        # an output folder this run created is removed again when it stays empty
        fresh = [Path(p) for p in lines_out.values() if p is not None and not Path(p).exists()]
        said, done = [], []
        try:
            with all_or_nothing():
                if lines_out:
                    for g in export_guidance(path_file, lines_out, overwrite):
                        said.append(f"{g.field_id}: {g.lanes} lanes, {g.rows} rows: "
                                    f"{', '.join(str(p) for p in g.files)}")
                if outputs:
                    done = export_missions(path_file, outputs, waypoints, altitude, speed, simplify, vehicle,
                                           overwrite)
        except BaseException:
            for d in fresh:
                if d.is_dir() and not any(d.iterdir()):
                    d.rmdir()
            raise
        for line in said:
            typer.echo(line)
        if not outputs:
            return
        for m in done:
            typer.echo(f"{m.field_id}: {m.points_in} -> {m.points_out} points: {', '.join(str(p) for p in m.files)}")
        if simplify > 0:
            warn(f"simplified to {simplify:g} m: the missions may pass up to {simplify:g} m closer "
                 "to the rows than the planned path's clearance")
            unknown = [m.field_id for m in done if not m.lane_ends_known]
            if unknown:  # (a GeoJSON path holds no waypoints: lane ends were simplified away unannounced)
                warn(f"{path_file} holds no waypoints for {', '.join(unknown)}: lane ends may have "
                     "been simplified away (give --waypoints FILE from deepway plan)")

    run(body, verbose)
