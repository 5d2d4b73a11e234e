"""Write robot missions (MAVLink WPL, QGroundControl .plan, Nav2 YAML) from a planned path.

PATH_FILE is a path written by `deepway plan` (.geojson, .kml, .shp or .gpkg, any CRS).

The path is simplified to --simplify metres, keeping every lane end: the waypoints in PATH_FILE (a .gpkg or .kml holds them) or in --waypoints.

With several fields in PATH_FILE, each gets its own missions, the field_id added before the extension: --qgc m.plan gives m_<field_id>.plan.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from deepway_gis.config import DEFAULT

from .common import Overwrite, Verbose, run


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
    simplify: Annotated[
        float, typer.Option("--simplify", help="Simplification tolerance in metres.")
    ] = DEFAULT.mission_simplify_m,
    vehicle: Annotated[str, typer.Option("--vehicle", help="rover or copter.")] = "rover",
    overwrite: Overwrite = False,
    verbose: Verbose = False,
) -> None:
    outputs = {k: p for k, p in (("mavlink", mavlink), ("qgc", qgc), ("nav2", nav2)) if p is not None}
    if not outputs:
        raise typer.BadParameter("give at least one of --mavlink, --qgc, --nav2", param_hint="outputs")

    def body():
        from deepway_gis.export.mission import export_missions
        from deepway_gis.options import check_mission

        check_mission(vehicle, altitude, speed, simplify)
        for m in export_missions(path_file, outputs, waypoints, altitude, speed, simplify, vehicle, overwrite):
            typer.echo(f"{m.field_id}: {m.points_in} -> {m.points_out} points: {', '.join(str(p) for p in m.files)}")

    run(body, verbose)
