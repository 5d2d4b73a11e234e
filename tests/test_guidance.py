"""Guidance outputs (``export.guidance``) read back by their ecosystems' readers.

ISOXML: an independent XML parse checking the elements and attributes ISO 11783-10 requires;
zipped Shapefile and GML: OGR (pyogrio); AgOpenGPS: a parser written here from AgOpenGPS's
own loaders (SourceCode/GPS/Classes/IO/TrackFiles.cs, BoundaryFiles.cs, FieldPlaneFiles.cs,
AgOpenGPS.Core/Models/Base/LocalPlane.cs); Nav2: the reading order of opennav_row_coverage's
``parseRows`` and Fields2Cover's ``importFieldGml``. Coordinates agree within 1e-7 degrees.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from deepway_gis.errors import OutputError
from deepway_gis.export.guidance import (
    FieldGuidance, GuidanceLine, write_agopengps, write_isoxml, write_nav2_rows, write_shp_zip,
)  # fmt: skip

TOL_DEG = 1e-7
LON0, LAT0 = 8.05, 44.70  # the sample fields' vineyard
M_LAT, M_LON = 111_132.0, 111_320.0 * math.cos(math.radians(LAT0))  # rough metres per degree


def _en_to_lonlat(e, n) -> np.ndarray:
    return np.column_stack([LON0 + np.asarray(e) / M_LON, LAT0 + np.asarray(n) / M_LAT])


@pytest.fixture
def field() -> FieldGuidance:
    boundary = _en_to_lonlat([0, 60, 60, 0], [0, 0, 40, 40])
    t = np.linspace(0, np.pi / 2, 12)
    lanes = [
        GuidanceLine("lane 1", _en_to_lonlat(np.linspace(5, 55, 6), np.full(6, 5.0)),
                     {"lane_id": 0, "order": 0, "direction": "AB", "width_m": 2.5, "length_m": 50.0, "block": 1}),
        GuidanceLine("lane 2", _en_to_lonlat(55 - np.linspace(0, 50, 4), np.full(4, 7.5) + 1e-4),
                     {"lane_id": 1, "order": 1, "direction": "BA", "width_m": 2.5, "length_m": 50.0, "block": 1}),
        GuidanceLine("lane 3", _en_to_lonlat(30 + 20 * np.cos(t), 10 + 20 * np.sin(t)),
                     {"lane_id": 2, "order": 2, "direction": "AB", "width_m": 2.5, "length_m": 31.4, "block": 1}),
    ]  # fmt: skip
    rows = [GuidanceLine(f"row {k}", _en_to_lonlat([5, 55], [3.75 + 2.5 * k] * 2),
                         {"row_id": k, "block": 1, "length_m": 50.0, "gaps": 0}) for k in (1, 2, 3)]  # fmt: skip
    return FieldGuidance("vineyard 7", boundary, lanes, rows)


def _close(a, b) -> None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    assert np.abs(a - b).max() < TOL_DEG


def test_isoxml_partfield_boundary_and_one_pattern_per_lane(tmp_path, field):
    out = write_isoxml(tmp_path / "TASKDATA", field, straight_tolerance_m=0.1)
    assert out == tmp_path / "TASKDATA" / "TASKDATA.XML"
    root = ET.parse(out).getroot()
    check_isoxml(root)
    assert root.tag == "ISO11783_TaskData"
    assert root.get("VersionMajor") == "4" and root.get("VersionMinor").isdigit()
    assert root.get("DataTransferOrigin") in ("1", "2")
    for attr in ("ManagementSoftwareManufacturer", "ManagementSoftwareVersion"):
        assert root.get(attr)
    (pfd,) = root.findall("PFD")
    assert re.fullmatch(r"PFD-?\d+", pfd.get("A")) and pfd.get("C") == "vineyard 7"
    assert int(pfd.get("D")) == pytest.approx(60 * 40, rel=0.01)  # area, m2
    (pln,) = pfd.findall("PLN")
    assert pln.get("A") == "1"  # partfield boundary
    (ring,) = pln.findall("LSG")
    assert ring.get("A") == "1"  # polygon exterior
    pts = ring.findall("PNT")
    assert {p.get("A") for p in pts} == {"2"}
    _close([[float(p.get("D")), float(p.get("C"))] for p in pts], field.ring())
    (ggp,) = pfd.findall("GGP")
    assert re.fullmatch(r"GGP-?\d+", ggp.get("A"))
    gpns = ggp.findall("GPN")
    assert len(gpns) == 3 and len({g.get("A") for g in gpns}) == 3
    assert [g.get("C") for g in gpns] == ["1", "1", "3"]  # AB, AB, curve
    for gpn, lane in zip(gpns, field.lanes):
        assert re.fullmatch(r"GPN-?\d+", gpn.get("A")) and gpn.get("B") == lane.name
        (lsg,) = gpn.findall("LSG")
        assert lsg.get("A") == "5"  # guidance pattern
        kinds = [p.get("A") for p in lsg.findall("PNT")]
        assert kinds[0] == "6" and kinds[-1] == "7" and set(kinds[1:-1]) <= {"9"}
        got = np.array([[float(p.get("D")), float(p.get("C"))] for p in lsg.findall("PNT")])
        want = lane.lonlat if gpn.get("C") == "3" else lane.lonlat[[0, -1]]
        _close(got, want)
    heading = float(gpns[0].get("G"))
    assert heading == pytest.approx(90.0, abs=0.1)  # lane 1 runs east


# ISO 11783-10 (version 4) element definitions of what deepway writes, as its XSD gives them
# (and the models the ``isoxml`` package generates from it, isoxml/models/base/v4): the
# attributes each element may have, those it must have, its child elements, and the values
# allowed. The ``isoxml`` package reads without checking any of this (a missing required
# attribute, an unknown enumeration value or a latitude of 144 are all accepted), so the
# check is written out here.
ISO_ATTRIBUTES = {  # element: (allowed attributes, required attributes, allowed children)
    "ISO11783_TaskData": ({"VersionMajor", "VersionMinor", "ManagementSoftwareManufacturer",
                           "ManagementSoftwareVersion", "TaskControllerManufacturer", "TaskControllerVersion",
                           "DataTransferOrigin", "lang"},
                          {"VersionMajor", "VersionMinor", "ManagementSoftwareManufacturer",
                           "ManagementSoftwareVersion", "DataTransferOrigin"}, None),
    "PFD": (set("ABCDEFGHI"), set("ACD"), {"PLN", "LSG", "PNT", "GGP"}),
    "PLN": (set("ABCDE"), set("A"), {"LSG"}),
    "LSG": (set("ABCDEF"), set("A"), {"PNT"}),
    "PNT": (set("ABCDEFGHIJK"), set("ACD"), set()),
    "GGP": (set("AB"), set("A"), {"GPN", "PLN"}),
    "GPN": (set("ABCDEFGHIJKLMNO"), set("AC"), {"LSG", "PLN"}),
}
ISO_VALUES = {  # (element, attribute): check of the value
    ("ISO11783_TaskData", "VersionMajor"): lambda v: v in {"4"},
    ("ISO11783_TaskData", "VersionMinor"): lambda v: v in {"0", "1", "2", "3"},
    ("ISO11783_TaskData", "DataTransferOrigin"): lambda v: v in {"1", "2"},
    ("PFD", "A"): lambda v: re.fullmatch(r"PFD-?\d+", v) and len(v) <= 14,
    ("PFD", "C"): lambda v: 0 < len(v) <= 32,
    ("PFD", "D"): lambda v: v.isdigit() and int(v) <= 4294967294,
    ("PLN", "A"): lambda v: v in {str(k) for k in range(1, 13)},
    ("PLN", "B"): lambda v: len(v) <= 32,
    ("PLN", "C"): lambda v: v.isdigit() and int(v) <= 4294967294,
    ("LSG", "A"): lambda v: v in {str(k) for k in range(1, 10)},
    ("PNT", "A"): lambda v: v in {str(k) for k in range(1, 12)},
    ("PNT", "C"): lambda v: -90 <= float(v) <= 90,
    ("PNT", "D"): lambda v: -180 <= float(v) <= 180,
    ("GGP", "A"): lambda v: re.fullmatch(r"GGP-?\d+", v) and len(v) <= 14,
    ("GGP", "B"): lambda v: len(v) <= 32,
    ("GPN", "A"): lambda v: re.fullmatch(r"GPN-?\d+", v) and len(v) <= 14,
    ("GPN", "B"): lambda v: len(v) <= 32,
    ("GPN", "C"): lambda v: v in {"1", "2", "3", "4", "5"},
    ("GPN", "E"): lambda v: v in {"1", "2", "3", "4"},
    ("GPN", "G"): lambda v: 0 <= float(v) <= 360,
}


def check_isoxml(root: ET.Element) -> None:
    """Every element and attribute of a TASKDATA.XML against ISO_ATTRIBUTES / ISO_VALUES;
    object ids unique; a guidance pattern holds its line (LSG type 5) and a boundary its ring
    (LSG type 1)."""
    ids = []
    for el in root.iter():
        assert el.tag in ISO_ATTRIBUTES, el.tag
        allowed, required, children = ISO_ATTRIBUTES[el.tag]
        assert set(el.attrib) <= allowed and required <= set(el.attrib), (el.tag, el.attrib)
        assert children is None or {c.tag for c in el} <= children, el.tag
        for name, value in el.attrib.items():
            assert ISO_VALUES.get((el.tag, name), lambda v: True)(value), (el.tag, name, value)
        if el.tag in ("PFD", "GGP", "GPN"):
            ids.append(el.get("A"))
    assert len(ids) == len(set(ids))
    assert {c.tag for c in root} <= {"PFD"}
    for gpn in root.iter("GPN"):
        assert [lsg.get("A") for lsg in gpn.findall("LSG")] == ["5"]
    for pln in root.iter("PLN"):
        assert "1" in [lsg.get("A") for lsg in pln.findall("LSG")]


@pytest.mark.parametrize("old, new", [('<PNT A="2" C=', '<PNT A="99" C='), ('<PFD A="PFD1"', '<PFD A="X1"'),
                                      (' C="1" E="4"', ' E="4"'), ('<LSG A="5">', '<LSG A="3">'),
                                      ('<PFD A=', '<PFD Z="1" A=')])
def test_the_isoxml_check_finds_what_the_standard_forbids(tmp_path, field, old, new):
    text = write_isoxml(tmp_path / "T", field, straight_tolerance_m=0.1).read_text()
    assert old in text
    with pytest.raises(AssertionError):
        check_isoxml(ET.fromstring(text.split("?>", 1)[1].replace(old, new, 1)))


def test_zipped_shapefile_reads_in_ogr(tmp_path, field):
    import pyogrio

    out = write_shp_zip(tmp_path / "lines.shp.zip", field)
    layers = sorted(str(n) for n, _ in pyogrio.list_layers(out))
    assert layers == ["boundary", "guidance"]
    lanes = pyogrio.read_dataframe(out, layer="guidance")
    assert lanes.crs.equals("EPSG:4326") and len(lanes) == 3
    assert list(lanes["name"]) == ["lane 1", "lane 2", "lane 3"]
    assert list(lanes["order"]) == [0, 1, 2] and list(lanes["direction"]) == ["AB", "BA", "AB"]
    for geom, lane in zip(lanes.geometry, field.lanes):
        _close(np.asarray(geom.coords), lane.lonlat)
    boundary = pyogrio.read_dataframe(out, layer="boundary")
    assert boundary.geom_type.tolist() == ["Polygon"]
    ring = np.asarray(boundary.geometry[0].exterior.coords)
    # OGR writes Shapefile rings clockwise: compare as sets of vertices
    assert sorted(map(tuple, np.round(ring, 8))) == sorted(map(tuple, np.round(field.ring(), 8)))


# --- AgOpenGPS: a reader written from AgOpenGPS's loaders ---------------------------------


def _aog_local_plane(lat0: float):
    r = math.radians(lat0)
    m_lat = 111132.92 - 559.82 * math.cos(2 * r) + 1.175 * math.cos(4 * r) - 0.0023 * math.cos(6 * r)
    m_lon = 111412.84 * math.cos(r) - 93.5 * math.cos(3 * r) + 0.118 * math.cos(5 * r)
    return m_lat, m_lon


def read_agopengps(folder: Path) -> dict:
    """{'origin': (lat, lon), 'boundary': lonlat, 'tracks': [dict(name, mode, heading, lonlat)]}
    following FieldPlaneFiles.LoadLocalPlaneOrDefault, BoundaryFiles.Load and TrackFiles.Load."""
    field_lines = (folder / "Field.txt").read_text().splitlines()
    start = [i for i, ln in enumerate(field_lines) if ln.strip().lower() == "startfix"][0]
    lat0, lon0 = (float(v) for v in field_lines[start + 1].split(",")[:2])
    m_lat, m_lon = _aog_local_plane(lat0)

    def to_lonlat(en):
        en = np.asarray(en, float).reshape(-1, 2)
        return np.column_stack([en[:, 0] / m_lon + lon0, en[:, 1] / m_lat + lat0])

    b = (folder / "Boundary.txt").read_text().splitlines()
    idx = 1 if b[0].startswith("$") else 0
    assert b[idx] in ("True", "False")  # isDriveThru
    count = int(b[idx + 1])
    fence = [ln.split(",") for ln in b[idx + 2 : idx + 2 + count]]
    assert all(len(p) == 3 for p in fence)
    boundary = to_lonlat([[float(p[0]), float(p[1])] for p in fence])

    t = (folder / "TrackLines.txt").read_text().splitlines()
    i = 1 if t[0].startswith("$") else 0
    tracks = []
    while i < len(t):
        name, heading = t[i], float(t[i + 1])
        a = [float(v) for v in t[i + 2].split(",")]
        bb = [float(v) for v in t[i + 3].split(",")]
        float(t[i + 4])  # nudge distance
        mode = int(t[i + 5])
        assert t[i + 6] in ("True", "False")
        n = int(t[i + 7])
        pts = [[float(v) for v in ln.split(",")] for ln in t[i + 8 : i + 8 + n]]
        i += 8 + n
        if mode == 2:  # TrackMode.AB
            assert heading == pytest.approx(math.atan2(bb[0] - a[0], bb[1] - a[1]) % (2 * math.pi), abs=1e-3)
            tracks.append({"name": name, "mode": mode, "lonlat": to_lonlat([a, bb])})
        elif mode == 4:  # TrackMode.Curve
            assert n > 1 and all(len(p) == 3 for p in pts)
            tracks.append({"name": name, "mode": mode, "lonlat": to_lonlat([p[:2] for p in pts])})
    return {"origin": (lat0, lon0), "boundary": boundary, "tracks": tracks}


def test_agopengps_field_folder(tmp_path, field):
    written = write_agopengps(tmp_path / "Vineyard7", field, straight_tolerance_m=0.1)
    assert sorted(p.name for p in written) == ["Boundary.txt", "Field.txt", "TrackLines.txt"]
    got = read_agopengps(tmp_path / "Vineyard7")
    _close(got["boundary"], field.ring()[:-1])
    assert [tr["name"] for tr in got["tracks"]] == ["lane 1", "lane 2", "lane 3"]
    assert [tr["mode"] for tr in got["tracks"]] == [2, 2, 4]
    _close(got["tracks"][0]["lonlat"], field.lanes[0].lonlat[[0, -1]])
    _close(got["tracks"][2]["lonlat"], field.lanes[2].lonlat)


def _wkt_coords(text: str) -> str:
    """The coordinate string rewrite of parseRows / importFieldGml: "x,y x,y" -> "x y, x y"."""
    return text.replace(",", ";").replace(" ", ", ").replace(";", " ")


def _opennav_rows(gml: Path) -> list:
    """Rows as opennav_row_coverage's ``util::parseRows`` (utils.hpp) finds them: every ``Row``
    child of the root, with an integer ``id``, ``geometry/gml:LineString`` with a srsName and
    ``gml:coordinates``; in id order (its order_ids parameter, true by default)."""
    import shapely

    root = ET.fromstring(gml.read_bytes().replace(b"gml:", b"gml_"))  # the literal names tinyxml2 matches
    rows = []
    for row in root.findall("Row"):
        line = row.find("geometry").find("gml_LineString")
        assert line.get("srsName")
        rows.append((int(row.get("id", "0")), shapely.from_wkt(f"LINESTRING ({_wkt_coords(line.find('gml_coordinates').text)})")))
    return [geom for _, geom in sorted(rows, key=lambda r: r[0])]


def _f2c_field(gml: Path):
    """The field polygon as Fields2Cover's ``Parser::importFieldGml`` reads it: the first
    ``Field`` child, ``geometry/gml:Polygon`` (srsName an EPSG code), its outer ring."""
    import shapely

    root = ET.fromstring(gml.read_bytes().replace(b"gml:", b"gml_"))
    poly = root.find("Field").find("geometry").find("gml_Polygon")
    assert re.fullmatch(r"EPSG:\d+", poly.get("srsName"))
    text = poly.find("gml_outerBoundaryIs").find("gml_LinearRing").find("gml_coordinates").text
    return shapely.from_wkt(f"POLYGON (({_wkt_coords(text)}))")


def test_nav2_row_coverage_gml(tmp_path, field):
    import pyogrio

    out, gfs = write_nav2_rows(tmp_path / "field.gml", field)
    assert gfs == tmp_path / "field.gfs"
    root = ET.parse(out).getroot()
    gml = "{http://www.opengis.net/gml}"
    fld = root.find("Field")
    poly = fld.find("geometry").find(f"{gml}Polygon")
    assert poly.get("srsName") == "EPSG:4326"
    text = poly.find(f"{gml}outerBoundaryIs").find(f"{gml}LinearRing").find(f"{gml}coordinates").text
    _close([[float(v) for v in p.split(",")] for p in text.split()], field.ring())
    rows = root.findall("Row")
    assert [int(r.get("id")) for r in rows] == [1, 2, 3]
    for r, want in zip(rows, field.rows):
        line = r.find("geometry").find(f"{gml}LineString")
        assert line.get("srsName") == "EPSG:4326"
        pts = [[float(v) for v in p.split(",")] for p in line.find(f"{gml}coordinates").text.split()]
        _close(pts, want.lonlat)
    # as opennav_row_coverage's util::parseRows and Fields2Cover's Parser::importFieldGml read it
    # (tinyxml2, element names with their literal "gml:" prefix, then the coordinates turned
    # into WKT by swapping "," and " ")
    for row, want in zip(_opennav_rows(out), field.rows):
        _close(np.asarray(row.coords), want.lonlat)
    _close(np.asarray(_f2c_field(out).exterior.coords), field.ring())
    # and OGR's GML driver reads the same geometries (with the .gfs written beside)
    layers = {str(n) for n, _ in pyogrio.list_layers(out)}
    assert {"Field", "Row"} <= layers
    ogr_rows = pyogrio.read_dataframe(out, layer="Row")
    assert len(ogr_rows) == 3 and ogr_rows.crs.equals("EPSG:4326")
    (ogr_field,) = pyogrio.read_dataframe(out, layer="Field").geometry
    _close(np.asarray(ogr_field.exterior.coords)[:, :2], field.ring())
    for geom, want in zip(ogr_rows.geometry, field.rows):
        _close(np.asarray(geom.coords)[:, :2], want.lonlat)


def test_outputs_are_kept_unless_overwrite(tmp_path, field):
    write_isoxml(tmp_path / "T", field, 0.1)
    with pytest.raises(OutputError):
        write_isoxml(tmp_path / "T", field, 0.1)
    write_isoxml(tmp_path / "T", field, 0.1, overwrite=True)
    write_agopengps(tmp_path / "A", field, 0.1)
    with pytest.raises(OutputError):
        write_agopengps(tmp_path / "A", field, 0.1)
    with pytest.raises(OutputError):
        write_shp_zip(tmp_path / "lines.shp", field)  # not a zip name
    with pytest.raises(OutputError):
        write_isoxml(tmp_path / "missing" / "T", field, 0.1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["A", "T"]
    no_rows = FieldGuidance(field.name, field.boundary, field.lanes)
    with pytest.raises(OutputError):
        write_nav2_rows(tmp_path / "f.gml", no_rows)
    assert not (tmp_path / "f.gml").exists() and not (tmp_path / "f.gfs").exists()


def test_isoxml_reads_in_the_isoxml_package(tmp_path, field):
    """The ``isoxml`` package (models generated from the ISO 11783-10 XSD) reads it back."""
    isoxml_io = pytest.importorskip("isoxml.util.isoxml_io")
    out = write_isoxml(tmp_path / "TASKDATA", field, straight_tolerance_m=0.1)
    td, _ = isoxml_io.isoxml_from_path(out.parent)
    (pfd,) = td.partfields
    assert pfd.designator == "vineyard 7" and pfd.polygons[0].type.value == "1"
    patterns = pfd.guidance_groups[0].guidance_patterns
    assert [p.type.value for p in patterns] == ["1", "1", "3"]
    pts = patterns[2].line_strings[0].points
    _close([[float(p.east), float(p.north)] for p in pts], field.lanes[2].lonlat)
