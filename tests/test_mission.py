"""Missions: simplification, and the files checked by real clients (pymavlink, MAVSDK, YAML)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_export import LAT0, LON0, serpentine_plan

from deepway_gis.export import mission
from deepway_gis.errors import InputError, OutputError


@pytest.fixture(scope="module")
def plan():
    return serpentine_plan()


@pytest.fixture(scope="module")
def simple(plan):
    keep = mission.vertex_indices(plan.path_lonlat, plan.wp_lonlat)
    return mission.simplify_path(plan.path_lonlat, 0.1, keep)


def _seg_dist(p, a, b):
    ab = b - a
    t = np.clip((p - a) @ ab / (ab @ ab), 0, 1)
    return np.linalg.norm(p - (a + t * ab))


def test_simplify_keeps_lane_ends_and_stays_within_tolerance(plan):
    path = plan.path_lonlat
    keep = mission.vertex_indices(path, plan.wp_lonlat)
    np.testing.assert_allclose(path[keep], plan.wp_lonlat, atol=1e-12)  # lane ends are vertices
    idx = mission.simplify_indices(path, 0.1, keep)
    assert set(keep) <= set(idx) and idx[0] == 0 and idx[-1] == len(path) - 1
    assert len(idx) < len(path) / 5  # straight lanes collapse to their ends
    en = mission.to_en(path)
    kept = en[idx]
    worst = max(
        min(_seg_dist(p, kept[k], kept[k + 1]) for k in range(len(kept) - 1)) for p in en
    )
    assert worst <= 0.1 + 1e-9


def test_simplify_straight_line_and_small_inputs():
    line = np.column_stack([np.linspace(LON0, LON0 + 1e-3, 50), np.full(50, LAT0)])
    assert list(mission.simplify_indices(line, 0.1)) == [0, 49]
    assert list(mission.simplify_indices(line, 0.1, keep=[7, 30])) == [0, 7, 30, 49]
    assert len(mission.simplify_path(line[:2], 0.1)) == 2
    assert len(mission.simplify_path(line, 0.0)) == 50  # no tolerance, no simplification
    dup = np.repeat(line[:3], 2, axis=0)  # repeated vertices (zero-length segments)
    assert list(mission.simplify_indices(dup, 0.1)) == [0, 5]
    with pytest.raises(ValueError):
        mission.simplify_indices(line, 0.1, keep=[50])


def test_headings_are_enu_radians():
    # east, then north: 0, then pi/2, and the last repeats
    pts = np.array([[LON0, LAT0], [LON0 + 1e-4, LAT0], [LON0 + 1e-4, LAT0 + 1e-4]])
    yaw = mission.headings(pts)
    assert np.allclose(yaw, [0.0, math.pi / 2, math.pi / 2], atol=1e-3)
    assert list(mission.headings(pts[:1])) == [0.0]


def _wpl_rows(text: str) -> list[list[str]]:
    lines = text.split("\n")
    assert lines[0] == "QGC WPL 110" and lines[-1] == ""
    return [line.split("\t") for line in lines[1:-1]]


def test_wpl_format(simple, tmp_path):
    target = tmp_path / "m.waypoints"
    mission.write_wpl(target, simple, altitude=0.0, speed=1.5)
    text = target.read_text()
    assert " " not in text.replace("QGC WPL 110", "")
    rows = _wpl_rows(text)
    assert all(len(r) == 12 and all(r) for r in rows)  # 12 fields, no empty (no trailing tab)
    assert [int(r[0]) for r in rows] == list(range(len(rows)))
    home, speed, wps = rows[0], rows[1], rows[2:]
    assert home[1:4] == ["1", "0", "16"]
    assert speed[1:4] == ["0", "2", "178"] and float(speed[5]) == 1.5
    assert all(r[1:4] == ["0", "3", "16"] for r in wps)
    assert all(len(r[8].split(".")[1]) >= 8 and len(r[9].split(".")[1]) >= 8 for r in [home, *wps])
    assert len(wps) == len(simple)
    np.testing.assert_allclose([float(home[9]), float(home[8])], simple[0], atol=1e-9)


def test_the_autopilot_and_vehicle_codes_are_mavlinks():
    common = pytest.importorskip("pymavlink.dialects.v20.common")
    assert mission.MAV_AUTOPILOT_ARDUPILOTMEGA == common.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert mission.MAV_TYPE == {"rover": common.MAV_TYPE_GROUND_ROVER, "copter": common.MAV_TYPE_QUADROTOR}


def test_pymavlink_loads_the_wpl(simple, tmp_path):
    mavwp = pytest.importorskip("pymavlink.mavwp")
    target = tmp_path / "m.waypoints"
    mission.write_wpl(target, simple, altitude=2.0)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(target)) == len(simple) + 1  # home + waypoints
    items = [loader.wp(i) for i in range(loader.count())]
    assert items[0].current == 1 and items[0].frame == 0
    got = np.array([[w.y, w.x] for w in items[1:]])
    np.testing.assert_allclose(got, simple, rtol=0, atol=1e-8)
    assert all(w.command == 16 and w.frame == 3 and w.z == 2.0 for w in items[1:])


def test_qgc_plan_structure(simple, tmp_path):
    target = tmp_path / "m.plan"
    mission.write_qgc_plan(target, simple, altitude=0.0, speed=1.2)
    doc = json.loads(target.read_text())
    assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "QGroundControl")
    m = doc["mission"]
    # MAV_AUTOPILOT_ARDUPILOTMEGA (12, PX4, was written before: QGroundControl opened the
    # plans as PX4 missions)
    assert m["version"] == 2 and m["firmwareType"] == 3 and m["vehicleType"] == 10
    assert m["cruiseSpeed"] == 1.2 and m["hoverSpeed"] == 1.2
    np.testing.assert_allclose(m["plannedHomePosition"], [simple[0][1], simple[0][0], 0])
    assert doc["geoFence"] == {"version": 2, "circles": [], "polygons": []}
    assert doc["rallyPoints"] == {"version": 2, "points": []}
    items = m["items"]
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    assert all(it["type"] == "SimpleItem" and len(it["params"]) == 7 and it["autoContinue"] for it in items)
    assert items[0]["command"] == 178 and items[0]["params"][1] == 1.2
    for it in items[1:]:
        assert (it["command"], it["frame"], it["AltitudeMode"], it["Altitude"]) == (16, 3, 1, 0)
        assert it["AMSLAltAboveTerrain"] is None
    np.testing.assert_allclose([it["params"][4:6][::-1] for it in items[1:]], simple, atol=1e-12)


def test_copter_mission_takes_off_first(simple, tmp_path):
    doc = mission.qgc_plan(simple, altitude=3.0, vehicle="copter")
    assert doc["mission"]["vehicleType"] == 2
    first = doc["mission"]["items"][0]
    assert first["command"] == 22 and first["params"][6] == 3.0
    rows = _wpl_rows(mission.wpl_text(simple, altitude=3.0, vehicle="copter"))
    assert rows[1][3] == "22" and float(rows[2][10]) == 3.0
    with pytest.raises(InputError, match="altitude"):
        mission.qgc_plan(simple, altitude=0.0, vehicle="copter")


def test_bad_mission_options(simple):
    with pytest.raises(InputError, match="vehicle"):
        mission.wpl_text(simple, vehicle="boat")
    with pytest.raises(InputError, match="speed"):
        mission.qgc_plan(simple, speed=-1.0)
    with pytest.raises(InputError, match="empty"):
        mission.nav2_yaml_text(np.zeros((0, 2)))


_MAVSDK_SCRIPT = r"""
import json, socket, sys, threading
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw
from mavsdk.plugins.mission_raw_server.mission_raw_server import MissionRawServer

s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
port = s.getsockname()[1]
s.close()
autopilot = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
autopilot.add_any_connection(f"udpin://127.0.0.1:{port}")
server = MissionRawServer(autopilot.server_component())
received, box = threading.Event(), {}
def on_mission(result, plan, _):
    box["result"], box["items"] = int(result), plan.mission_items
    received.set()
server.subscribe_incoming_mission(on_mission)
gcs = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
gcs.add_any_connection(f"udpout://127.0.0.1:{port}")
system = gcs.first_autopilot(10.0)
out = {"connected": system is not None}
if system is not None:
    raw = MissionRaw(system)
    imported = raw.import_qgroundcontrol_mission(sys.argv[1]).mission_items
    raw.upload_mission(imported)
    out["received"] = received.wait(10.0)
    row = lambda it: [it.seq, it.frame, it.command, it.x, it.y, it.z, it.param1, it.param2]
    out["imported"] = [row(it) for it in imported]
    out["server"] = [row(it) for it in box.get("items", [])]
    out["result"] = box.get("result")
gcs.destroy()
autopilot.destroy()
print("RESULT " + json.dumps(out))
"""


@pytest.fixture(scope="module")
def mavsdk_run(simple, tmp_path_factory):
    """Import the .plan with MAVSDK and upload it over loopback UDP to a MAVSDK autopilot."""
    mavsdk = pytest.importorskip("mavsdk")
    if int(mavsdk.__version__.split(".")[0]) < 4:
        pytest.skip("needs the native mavsdk >= 4 binding (MissionRawServer in-process)")
    target = tmp_path_factory.mktemp("mavsdk") / "m.plan"
    mission.write_qgc_plan(target, simple, altitude=0.0, speed=1.0)
    try:
        r = subprocess.run(
            [sys.executable, "-c", _MAVSDK_SCRIPT, str(target)], capture_output=True, text=True, timeout=90
        )
    except subprocess.TimeoutExpired:
        pytest.fail("MAVSDK import/upload did not finish in 90 s")
    lines = [line for line in r.stdout.splitlines() if line.startswith("RESULT ")]
    assert r.returncode == 0 and lines, r.stdout + r.stderr
    return json.loads(lines[-1][len("RESULT ") :])


def test_mavsdk_imports_the_plan(mavsdk_run, simple):
    items = mavsdk_run["imported"]
    assert len(items) == len(simple) + 1  # speed item + waypoints
    assert items[0][2] == 178 and items[0][7] == 1.0
    wps = np.array(items[1:], float)
    assert (wps[:, 2] == 16).all() and (wps[:, 1] == 3).all()
    got = np.column_stack([wps[:, 4], wps[:, 3]]) / 1e7  # MISSION_ITEM_INT: degrees * 1e7
    np.testing.assert_allclose(got, simple, rtol=0, atol=1e-7)


def test_mavsdk_autopilot_receives_the_same_items(mavsdk_run):
    assert mavsdk_run["connected"], "the GCS never saw the autopilot"
    assert mavsdk_run["received"], "the autopilot got no mission within 10 s"
    assert mavsdk_run["result"] == 1  # MissionRawServerResult.SUCCESS
    assert mavsdk_run["server"] == mavsdk_run["imported"]


def test_nav2_yaml(simple, tmp_path):
    yaml = pytest.importorskip("yaml")
    target = tmp_path / "w.yaml"
    mission.write_nav2_yaml(target, simple)
    doc = yaml.safe_load(target.read_text())
    wps = doc["waypoints"]
    assert len(wps) == len(simple) and set(wps[0]) == {"latitude", "longitude", "yaw"}
    got = np.array([[w["longitude"], w["latitude"]] for w in wps])
    np.testing.assert_allclose(got, simple, rtol=0, atol=1e-8)
    yaw = np.array([w["yaw"] for w in wps])
    assert yaw[0] == pytest.approx(math.pi / 2, abs=1e-3)  # the first lane runs north
    assert yaw[-1] == yaw[-2]
    assert np.all(np.abs(yaw) <= math.pi + 1e-9)


def test_write_missions_checks_every_output_first(plan, tmp_path):
    (tmp_path / "m.plan").write_text("keep")
    keep = mission.vertex_indices(plan.path_lonlat, plan.wp_lonlat)
    outs = {"mavlink": tmp_path / "m.waypoints", "qgc": tmp_path / "m.plan", "nav2": tmp_path / "m.yaml"}
    with pytest.raises(OutputError, match="exists"):
        mission.write_missions(plan.path_lonlat, keep, **outs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.plan"]
    assert (tmp_path / "m.plan").read_text() == "keep"
    simple = mission.write_missions(plan.path_lonlat, keep, overwrite=True, **outs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.plan", "m.waypoints", "m.yaml"]
    assert len(json.loads((tmp_path / "m.plan").read_text())["mission"]["items"]) == len(simple.simple)


def test_write_missions_to_missing_folder(plan, tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        mission.write_missions(plan.path_lonlat, None, qgc=Path(tmp_path / "no" / "m.plan"))
