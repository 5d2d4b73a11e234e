"""The export registry: every output format once, by name and file extension, and the one
file-name sanitiser for names made from field ids. Light on purpose (no GDAL, no numpy): the
CLI lists the formats in its help from here."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Format:
    """An output format: its name (``--format``), file extension, OGR driver (vector formats)
    and whether one file holds several layers (path and waypoints)."""

    name: str
    extension: str
    driver: str | None = None
    multi_layer: bool = False


VECTOR_FORMATS = {f.name: f for f in (
    Format("geojson", ".geojson", "GeoJSON"),
    Format("kml", ".kml", "KML", multi_layer=True),
    Format("shp", ".shp", "ESRI Shapefile"),
    Format("gpkg", ".gpkg", "GPKG", multi_layer=True),
)}
MISSION_FORMATS = {f.name: f for f in (
    Format("mavlink", ".waypoints"),  # QGC WPL 110
    Format("qgc", ".plan"),  # QGroundControl plan JSON
    Format("nav2", ".yaml"),  # ROS 2 Nav2 GPS waypoints
)}
BY_EXTENSION = {f.extension: f for f in VECTOR_FORMATS.values()}


def vector_format(extension: str) -> Format | None:
    """The vector format of a file extension (".gpkg", any case), or None."""
    return BY_EXTENSION.get(extension.lower())


def safe_name(text: str) -> str:
    """A field id made safe for a file name: letters, digits, '-', '_' and '.' kept, anything
    else '_'; an empty id becomes 'field'."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(text)) or "field"
