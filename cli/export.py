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

VEHICLES = ("rover", "copter")  # deepway_gis.mission.VEHICLES, not imported to keep --help fast


def _safe(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text) or "field"


def mission_names(outputs: dict[str, Path], field_ids: list[str]) -> list[dict[str, Path]]:
    """One set of outputs per field: the names as given for one field, else `stem_<id>.ext`."""
    if len(field_ids) == 1:
        return [dict(outputs)]
    ids = [_safe(f) for f in field_ids]
    if len(set(ids)) < len(ids):
        ids = [f"{i}_{f}" for i, f in enumerate(ids, start=1)]
    return [{k: p.with_name(f"{p.stem}_{fid}{p.suffix}") for k, p in outputs.items()} for fid in ids]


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
    if vehicle not in VEHICLES:
        raise typer.BadParameter(f"use one of {', '.join(VEHICLES)}", param_hint="--vehicle")

    def body():
        from deepway_gis import atomic
        from deepway_gis.export import vector as ex
        from deepway_gis.export import mission
        atomic.check_writable(list(outputs.values()), overwrite)
        paths = ex.read_paths(path_file)
        wps = ex.read_waypoints(path_file)
        if waypoints is not None:
            wps.update(ex.read_waypoints(waypoints))
        field_ids = [str(attrs.get("field_id") or "") for _, attrs in paths]
        names = mission_names(outputs, field_ids)
        atomic.check_writable([p for n in names for p in n.values()], overwrite)
        for (lonlat, _), fid, out in zip(paths, field_ids, names):
            lane_ends = wps.get(fid)
            if lane_ends is None and len(paths) == 1 and len(wps) == 1:
                (lane_ends,) = wps.values()
            keep = mission.vertex_indices(lonlat, lane_ends) if lane_ends is not None else None
            simple = mission.write_missions(
                lonlat, keep, altitude=altitude, speed=speed, simplify_m=simplify, vehicle=vehicle,
                overwrite=overwrite, **out,
            )  # fmt: skip
            written = ", ".join(str(p) for p in out.values())
            typer.echo(f"{fid or path_file.stem}: {len(lonlat)} -> {len(simple)} points: {written}")

    run(body, verbose)
