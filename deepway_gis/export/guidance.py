"""Guidance lines for farm machinery and row maps for robots (issue 19): one field boundary
and its lane (and row) centre lines, written in the formats that steer tractors and robots.

Every coordinate array here is ``lonlat`` (WGS84, longitude first). Formats:

- ``write_isoxml(DIR)``: ISO 11783-10 (ISOXML, version 4) ``DIR/TASKDATA.XML``, what ISOBUS
  terminals and farm-management software read: one partfield (PFD) with its boundary (PLN
  type 1, "partfield boundary", ring LSG type 1 of PNT type 2) and one guidance group (GGP)
  holding one guidance pattern (GPN) per lane: type 1 "AB" for a straight lane (PNT type 6,
  reference A, and type 7, reference B) or type 3 "curve" (A, guidance points type 9, B),
  propagation 4 "no propagation" (each lane has its own pattern). Element and attribute
  codes as AgGateway's ISO 11783-10 plugin (ADAPT ISOv4Plugin) reads and writes them.
- ``write_shp_zip(FILE.shp.zip)``: a zipped pair of Shapefiles, ``boundary`` (Polygon) and
  ``guidance`` (LineString, one per lane), EPSG:4326, the upload format of farm-management
  portals.
- ``write_agopengps(DIR)``: an AgOpenGPS field folder: ``Field.txt`` (the local plane's
  origin, StartFix), ``Boundary.txt`` and ``TrackLines.txt`` (AgOpenGPS 6: AB tracks, mode 2,
  and curve tracks, mode 4), in AgOpenGPS's own local plane (metres east and north of the
  origin, its metres-per-degree series) and precision (mm, headings in radians, F5).
- ``write_nav2_rows(FILE.gml)``: the field file of Nav2's row coverage server
  (opennav_row_coverage): a ``Field`` polygon and one ``Row`` line per row, GML coordinates
  "lon,lat" with ``srsName="EPSG:4326"``, as Fields2Cover's ``importFieldGml`` and
  opennav's ``parseRows`` read it (set ``coordinates_in_cartesian_frame: false``); beside
  it FILE.gfs, the class template OGR (QGIS, ogr2ogr) needs to read that layout.

Each output is written atomically (``atomic``); a folder output's files appear together.
"""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
from pyproj import Geod

from .. import atomic, __version__
from ..errors import OutputError

DECIMALS = 9  # lonlat decimals in text formats (0.1 mm), as the other exporters
ISOXML_VERSION = (4, 3)  # ISO 11783-10 VersionMajor, VersionMinor
AOG_DECIMALS = 3  # AgOpenGPS writes easting / northing with F3 (mm) and headings with F5
_GEOD = Geod(ellps="WGS84")


@dataclass(frozen=True)
class GuidanceLine:
    """One lane or row centre line: name, lonlat (M >= 2, 2) in driving order, and attributes
    (lane: lane_id, order, direction, width_m, length_m, block; row: row_id, block,
    length_m, gaps)."""

    name: str
    lonlat: np.ndarray
    attrs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FieldGuidance:
    """One field: name, boundary lonlat (N, 2) exterior ring (closed or not), lanes and rows."""

    name: str
    boundary: np.ndarray
    lanes: list[GuidanceLine]
    rows: list[GuidanceLine] = field(default_factory=list)

    def ring(self) -> np.ndarray:
        """The boundary as a closed ring (first point repeated at the end)."""
        b = np.asarray(self.boundary, float).reshape(-1, 2)
        return b if len(b) and np.array_equal(b[0], b[-1]) else np.vstack([b, b[:1]])

    def area_m2(self) -> float:
        ring = self.ring()
        return abs(float(_GEOD.polygon_area_perimeter(ring[:, 0], ring[:, 1])[0]))


def boundary_around(lines: list[np.ndarray], margin_m: float) -> np.ndarray:
    """A field boundary (lonlat ring) around row lines: the lines widened by margin_m and
    merged (the convex hull when they stay apart, as blocks across a track do), simplified to
    0.1 m. Computed in an azimuthal equidistant projection centred on the lines."""
    import shapely
    from pyproj import Transformer

    pts = np.concatenate([np.asarray(ln, float).reshape(-1, 2) for ln in lines])
    lon0, lat0 = (float(v) for v in pts.mean(axis=0))
    fwd = Transformer.from_crs("EPSG:4326", f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84", always_xy=True)
    local = [shapely.LineString(np.column_stack(fwd.transform(*np.asarray(ln, float).T))) for ln in lines]
    area = shapely.union_all(shapely.buffer(local, margin_m))
    if area.geom_type != "Polygon":
        area = area.convex_hull
    ring = np.asarray(shapely.simplify(area, 0.1).exterior.coords)
    return np.column_stack(fwd.transform(ring[:, 0], ring[:, 1], direction="INVERSE"))


def field_guidance(name: str, rows: list, lanes: list) -> FieldGuidance:
    """A FieldGuidance from a field's row and lane FieldLines (``types.FieldLine``, as
    ``deepway plan`` writes them): lanes named "lane N" in route order, rows "row N"; the
    boundary around the rows (the lanes when there are none), half a lane width outside.
    A lane with a ``lane_id`` is named by it, as every message and layer of the plan names it,
    with its place in the route: "lane 6 (5 of 35)" (the name is all an ISOXML or AgOpenGPS
    terminal shows: "lane 5" by route order was another lane than the plan's closed lane 5)."""
    if not lanes and not rows:
        raise OutputError(f"field {name!r} has no rows or lanes to write guidance lines from")
    lons = np.concatenate([np.asarray(ln.lonlat, float).reshape(-1, 2)[:, 0] for ln in list(lanes) + list(rows)])
    if np.ptp(lons) > 180.0:  # (AgOpenGPS's origin fell 17,700 km off, the boundary wrapped the globe)
        raise OutputError(f"field {name!r} crosses the antimeridian (180 deg longitude), where the guidance "
                          "formats' local planes are not written right: no guidance lines from it")
    widths = [ln.attrs.get("width_m") for ln in lanes if ln.attrs.get("width_m")]
    margin = 0.5 * float(np.median(widths)) if widths else 1.25  # half a 2.5 m vineyard spacing
    def lane_name(i: int, attrs: dict) -> str:
        order = int(attrs.get("order", i)) + 1
        lane_id = attrs.get("lane_id")
        return f"lane {order}" if lane_id is None else f"lane {int(lane_id)} ({order} of {len(lanes)})"

    g_lanes = [GuidanceLine(lane_name(i, ln.attrs), np.asarray(ln.lonlat, float), dict(ln.attrs))
               for i, ln in enumerate(lanes)]  # fmt: skip
    g_rows = [GuidanceLine(f"row {int(r.attrs.get('row_id', i + 1))}", np.asarray(r.lonlat, float), dict(r.attrs))
              for i, r in enumerate(rows)]  # fmt: skip
    boundary = boundary_around([ln.lonlat for ln in (g_rows or g_lanes)], margin)
    return FieldGuidance(name, boundary, g_lanes, g_rows)


def is_straight(lonlat: np.ndarray, tolerance_m: float) -> bool:
    """True when no vertex of the line is farther than tolerance_m from its chord (an AB line
    then guides along it as well as the curve)."""
    p = np.asarray(lonlat, float)
    if len(p) <= 2:
        return True
    lat0 = math.radians(float(p[:, 1].mean()))
    m = np.column_stack([p[:, 0] * 111_320.0 * math.cos(lat0), p[:, 1] * 110_574.0])  # local metres
    a, b = m[0], m[-1]
    d = b - a
    n = np.linalg.norm(d)
    if n == 0:
        return False
    off = np.abs((m[:, 0] - a[0]) * d[1] - (m[:, 1] - a[1]) * d[0]) / n
    return bool(off.max() <= tolerance_m)


def _check_lines(g: FieldGuidance) -> None:
    if len(np.asarray(g.boundary).reshape(-1, 2)) < 3:
        raise OutputError(f"field {g.name!r}: the boundary needs at least 3 points")
    for ln in g.lanes + g.rows:
        if len(np.asarray(ln.lonlat).reshape(-1, 2)) < 2:
            raise OutputError(f"field {g.name!r}: line {ln.name!r} has fewer than 2 points")


def _folder(directory: Path | str) -> Path:
    """An output folder: created when missing (its parent must exist); a file there is refused."""
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise OutputError(f"output {d} is a file, not a folder")
    if not d.exists():
        atomic.check_folder(d.parent)  # missing or read-only: one line naming it (was exit 3)
        try:
            d.mkdir()
        except OSError as exc:
            raise OutputError(f"cannot create the output folder {d}: {exc.strerror}") from None
    return d


# --- ISOXML ---------------------------------------------------------------------------------


def _sub(parent: ET.Element, tag: str, **attrib) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrib.items() if v is not None})


def _pnt(parent: ET.Element, kind: int, lon: float, lat: float) -> None:
    _sub(parent, "PNT", A=kind, C=f"{lat:.{DECIMALS}f}", D=f"{lon:.{DECIMALS}f}")


def _heading_deg(lonlat: np.ndarray) -> float:
    """Azimuth (degrees clockwise from north, [0, 360)) from the first point to the last."""
    az, _, _ = _GEOD.inv(lonlat[0, 0], lonlat[0, 1], lonlat[-1, 0], lonlat[-1, 1])
    return float(az) % 360.0


def isoxml_document(g: FieldGuidance, straight_tolerance_m: float) -> bytes:
    """The TASKDATA.XML of one field (bytes, UTF-8)."""
    _check_lines(g)
    root = ET.Element("ISO11783_TaskData", {
        "VersionMajor": str(ISOXML_VERSION[0]), "VersionMinor": str(ISOXML_VERSION[1]),
        "ManagementSoftwareManufacturer": "deepway", "ManagementSoftwareVersion": __version__,
        "DataTransferOrigin": "1",  # 1 = from the farm-management software to the terminal
    })  # fmt: skip
    area = int(round(g.area_m2()))
    pfd = _sub(root, "PFD", A="PFD1", C=g.name[:32], D=area)
    pln = _sub(pfd, "PLN", A=1, B="boundary", C=area)
    ring = _sub(pln, "LSG", A=1)
    for lon, lat in g.ring():
        _pnt(ring, 2, lon, lat)
    ggp = _sub(pfd, "GGP", A="GGP1", B=f"{g.name} lanes"[:32])
    for i, ln in enumerate(g.lanes, start=1):
        xy = np.asarray(ln.lonlat, float).reshape(-1, 2)
        straight = is_straight(xy, straight_tolerance_m)
        gpn = _sub(ggp, "GPN", A=f"GPN{i}", B=ln.name[:32], C=1 if straight else 3, E=4,
                   G=f"{_heading_deg(xy):.4f}" if straight else None)  # fmt: skip
        lsg = _sub(gpn, "LSG", A=5)
        _pnt(lsg, 6, *xy[0])
        if not straight:
            for lon, lat in xy[1:-1]:
                _pnt(lsg, 9, lon, lat)
        _pnt(lsg, 7, *xy[-1])
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def write_isoxml(directory: Path | str, g: FieldGuidance, straight_tolerance_m: float,
                 overwrite: bool = False) -> Path:
    """``directory/TASKDATA.XML`` (the folder is created when missing). Returns the file."""
    target = _folder(directory) / "TASKDATA.XML"
    atomic.write_bytes(target, isoxml_document(g, straight_tolerance_m), overwrite)
    return target


# --- zipped Shapefile -----------------------------------------------------------------------

SHP_LAYERS = ("boundary", "guidance")


def write_shp_zip(target: Path | str, g: FieldGuidance, overwrite: bool = False) -> Path:
    """A zip of two Shapefiles at its root: ``boundary`` and ``guidance`` (the lanes)."""
    import geopandas as gpd
    import pyogrio
    import shapely

    _check_lines(g)
    target = Path(target)
    if not target.name.lower().endswith(".zip"):
        raise OutputError(f"{target}: a zipped Shapefile is named *.shp.zip")
    boundary = gpd.GeoDataFrame({"name": [g.name], "area_m2": [g.area_m2()]},
                                geometry=[shapely.Polygon(g.ring())], crs="EPSG:4326")  # fmt: skip
    names = sorted({k for ln in g.lanes for k in ln.attrs})
    cols = {"name": [ln.name for ln in g.lanes]} | {k: [ln.attrs.get(k) for ln in g.lanes] for k in names}
    lanes = gpd.GeoDataFrame(cols, geometry=[shapely.LineString(ln.lonlat) for ln in g.lanes], crs="EPSG:4326")
    with atomic.atomic_path(target, overwrite) as tmp, tempfile.TemporaryDirectory(dir=tmp.parent) as work:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for layer, df, geom in (("boundary", boundary, "Polygon"), ("guidance", lanes, "LineString")):
                shp = Path(work) / f"{layer}.shp"
                pyogrio.write_dataframe(df, shp, driver="ESRI Shapefile", geometry_type=geom,
                                        layer_options={"ENCODING": "UTF-8"})  # fmt: skip
                for part in sorted(Path(work).glob(f"{layer}.*")):
                    z.write(part, part.name)
    return target


# --- AgOpenGPS ------------------------------------------------------------------------------


def aog_metres_per_degree(lat0: float) -> tuple[float, float]:
    """Metres per degree of latitude and of longitude at lat0 (degrees): the series AgOpenGPS's
    LocalPlane uses (AgOpenGPS.Core Models/Base/LocalPlane.cs)."""
    r = math.radians(lat0)
    m_lat = 111132.92 - 559.82 * math.cos(2 * r) + 1.175 * math.cos(4 * r) - 0.0023 * math.cos(6 * r)
    m_lon = 111412.84 * math.cos(r) - 93.5 * math.cos(3 * r) + 0.118 * math.cos(5 * r)
    return m_lat, m_lon


def _aog_en(lonlat: np.ndarray, origin: tuple[float, float]) -> np.ndarray:
    """(N, 2) lonlat -> (N, 2) AgOpenGPS easting, northing (m) around origin (lat, lon)."""
    m_lat, m_lon = aog_metres_per_degree(origin[0])
    p = np.asarray(lonlat, float).reshape(-1, 2)
    return np.column_stack([(p[:, 0] - origin[1]) * m_lon, (p[:, 1] - origin[0]) * m_lat])


def _aog_headings(en: np.ndarray) -> np.ndarray:
    """Heading of each point towards the next (radians clockwise from north, [0, 2 pi)), the
    last repeating the one before: AgOpenGPS's CalculateHeadings."""
    d = np.diff(en, axis=0)
    h = np.mod(np.arctan2(d[:, 0], d[:, 1]), 2 * np.pi)
    return np.concatenate([h, h[-1:]]) if len(h) else np.zeros(len(en))


def _f(v: float, decimals: int) -> str:
    return f"{v:.{decimals}f}"


def _en_lines(en: np.ndarray, headings: np.ndarray) -> list[str]:
    return [f"{_f(e, AOG_DECIMALS)},{_f(n, AOG_DECIMALS)},{_f(h, 5)}" for (e, n), h in zip(en, headings)]


def agopengps_files(g: FieldGuidance, straight_tolerance_m: float, now: datetime | None = None) -> dict[str, str]:
    """{file name: text} of an AgOpenGPS field folder (Field.txt, Boundary.txt, TrackLines.txt)."""
    _check_lines(g)
    ring = g.ring()
    lon0, lat0 = (float(v) for v in ring[:-1].mean(axis=0))
    origin = (lat0, lon0)
    stamp = (now or datetime.now()).strftime("%Y-%B-%d %I:%M:%S %p")
    field_txt = [stamp, "$FieldDir", g.name, "$Offsets", "0,0", "Convergence", "0", "StartFix", f"{lat0!r},{lon0!r}"]
    fence = _aog_en(ring[:-1], origin)
    fence_headings = _aog_headings(np.vstack([fence, fence[:1]]))[:-1]  # the last towards the first
    boundary = ["$Boundary", "False", str(len(fence))] + _en_lines(fence, fence_headings)
    tracks = ["$TrackLines"]
    for ln in g.lanes:
        xy = np.asarray(ln.lonlat, float).reshape(-1, 2)
        en = _aog_en(xy, origin)
        straight = is_straight(xy, straight_tolerance_m)
        heading = float(np.mod(np.arctan2(en[-1, 0] - en[0, 0], en[-1, 1] - en[0, 1]), 2 * np.pi))
        tracks += [ln.name, repr(heading),
                   f"{_f(en[0, 0], AOG_DECIMALS)},{_f(en[0, 1], AOG_DECIMALS)}",
                   f"{_f(en[-1, 0], AOG_DECIMALS)},{_f(en[-1, 1], AOG_DECIMALS)}",
                   "0", "2" if straight else "4", "True"]  # fmt: skip
        if straight:
            tracks.append("0")
        else:
            tracks += [str(len(en))] + _en_lines(en, _aog_headings(en))
    return {name: "\r\n".join(lines) + "\r\n" for name, lines in
            (("Field.txt", field_txt), ("Boundary.txt", boundary), ("TrackLines.txt", tracks))}  # fmt: skip


def write_agopengps(directory: Path | str, g: FieldGuidance, straight_tolerance_m: float,
                    overwrite: bool = False) -> list[Path]:
    """An AgOpenGPS field folder (created when missing; its files appear together)."""
    files = agopengps_files(g, straight_tolerance_m)
    d = _folder(directory)
    atomic.check_writable([d / n for n in files], overwrite)
    with atomic.all_or_nothing():
        for name, text in files.items():
            atomic.write_text(d / name, text, overwrite)
    return [d / n for n in files]


# --- Nav2 row coverage ----------------------------------------------------------------------

GML_NS = "http://www.opengis.net/gml"


def _gml_coords(lonlat: np.ndarray) -> str:
    return " ".join(f"{lon:.{DECIMALS}f},{lat:.{DECIMALS}f}" for lon, lat in np.asarray(lonlat, float).reshape(-1, 2))


def nav2_rows_document(g: FieldGuidance) -> bytes:
    """The opennav_row_coverage field file: Field polygon, then one Row per row (id from 1)."""
    _check_lines(g)
    if not g.rows:
        raise OutputError(f"field {g.name!r} has no rows to write for Nav2's row coverage")
    root = ET.Element("GAOS_parcel", {"xmlns:gml": GML_NS, "id": g.name})
    fld = _sub(root, "Field", id="boundary", area=f"{g.area_m2() / 10_000:.4f}")  # hectares, as Fields2Cover's files
    poly = _sub(_sub(fld, "geometry"), "gml:Polygon", srsName="EPSG:4326")
    ring = _sub(_sub(poly, "gml:outerBoundaryIs"), "gml:LinearRing")
    _sub(ring, "gml:coordinates").text = _gml_coords(g.ring())
    for k, ln in enumerate(g.rows, start=1):
        row = _sub(root, "Row", id=int(ln.attrs.get("row_id", k)))
        line = _sub(_sub(row, "geometry"), "gml:LineString", srsName="EPSG:4326")
        _sub(line, "gml:coordinates").text = _gml_coords(ln.lonlat)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


# OGR's GML driver finds no features in this schema-less layout by itself; this class
# template (read automatically from FILE.gfs beside FILE.gml) lets QGIS and ogr2ogr open the
# Field and Row layers.
NAV2_GFS = """<GMLFeatureClassList>
  <GMLFeatureClass>
    <Name>Field</Name><ElementPath>Field</ElementPath>
    <GeometryName>geometry</GeometryName><GeometryElementPath>geometry</GeometryElementPath>
    <GeometryType>3</GeometryType><SRSName>EPSG:4326</SRSName>
  </GMLFeatureClass>
  <GMLFeatureClass>
    <Name>Row</Name><ElementPath>Row</ElementPath>
    <GeometryName>geometry</GeometryName><GeometryElementPath>geometry</GeometryElementPath>
    <GeometryType>2</GeometryType><SRSName>EPSG:4326</SRSName>
  </GMLFeatureClass>
</GMLFeatureClassList>
"""


def write_nav2_rows(target: Path | str, g: FieldGuidance, overwrite: bool = False) -> list[Path]:
    """FILE.gml for opennav_row_coverage, and FILE.gfs, OGR's template to read it."""
    target = Path(target)
    gfs = target.with_suffix(".gfs")
    document = nav2_rows_document(g)
    atomic.check_writable([target, gfs], overwrite)
    with atomic.all_or_nothing():
        atomic.write_bytes(target, document, overwrite)
        atomic.write_text(gfs, NAV2_GFS, overwrite)
    return [target, gfs]


# --- deepway export -------------------------------------------------------------------------


@dataclass(frozen=True)
class ExportedGuidance:
    """One field's guidance outputs written by ``export_guidance``: its field id, lanes and
    rows written, and the files."""

    field_id: str
    lanes: int
    rows: int
    files: list[Path]


def _field_names(outputs: dict[str, Path], field_ids: list[str]) -> list[dict[str, Path]]:
    """``mission.mission_names`` (``<stem>_<field id>``), keeping a double extension
    (.shp.zip) whole."""
    from .mission import mission_names

    zipped = {k for k, p in outputs.items() if p.name.lower().endswith(".shp.zip")}
    plain = {k: (p.with_name(p.name[:-4]) if k in zipped else p) for k, p in outputs.items()}
    return [{k: (p.with_name(p.name + ".zip") if k in zipped else p) for k, p in names.items()}
            for names in mission_names(plain, field_ids)]  # fmt: skip


def export_guidance(path_file: Path | str, outputs: dict[str, Path], overwrite: bool = False,
                    straight_tolerance_m: float | None = None) -> list[ExportedGuidance]:
    """``deepway export``'s guidance outputs (``outputs``: isoxml / agopengps / guidance /
    nav2_rows -> folder or file) of every field in PATH_FILE, from its rows and lanes layers
    (a .gpkg or .kml from ``deepway plan``); several fields get ``<name>_<field id>``."""
    from ..config import DEFAULT
    from ..errors import InputError
    from . import vector

    path_file = Path(path_file)
    tol = DEFAULT.guidance_straight_tolerance_m if straight_tolerance_m is None else straight_tolerance_m
    rows, lanes = vector.read_lines(path_file, vector.ROW_LAYER), vector.read_lines(path_file, vector.LANE_LAYER)
    if not lanes:
        if vector.has_layer(path_file, vector.LANE_LAYER):  # (it said "no lanes layer" of an empty one)
            raise InputError(f"{path_file}: no lane was planned (its lanes layer is empty)")
        raise InputError(f"{path_file} has no lanes layer: write the plan as .gpkg or .kml (deepway plan -o)")
    if "nav2_rows" in outputs and not rows:
        raise InputError(f"{path_file} has no rows layer for --nav2-rows")
    field_ids = sorted(lanes)
    done = []
    for fid, out in zip(field_ids, _field_names(outputs, field_ids)):
        g = field_guidance(fid or path_file.stem, rows.get(fid, []), lanes[fid])
        files: list[Path] = []
        if "isoxml" in out:
            files.append(write_isoxml(out["isoxml"], g, tol, overwrite))
        if "agopengps" in out:
            files += write_agopengps(out["agopengps"], g, tol, overwrite)
        if "guidance" in out:
            files.append(write_shp_zip(out["guidance"], g, overwrite))
        if "nav2_rows" in out:
            files += write_nav2_rows(out["nav2_rows"], g, overwrite)
        done.append(ExportedGuidance(fid or path_file.stem, len(g.lanes), len(g.rows), files))
    return done
