"""Missions of a vehicle plan: implement and speed commands at the lane ends, reverse at the
cusps, the item limit (issue 17)."""

from __future__ import annotations

import numpy as np
import pytest
from test_export import serpentine_plan

from deepway_gis.errors import InputError, OutputError
from deepway_gis.export import mission


@pytest.fixture(scope="module")
def plan():
    return serpentine_plan()


def _lanes(plan):
    ends = mission.vertex_indices(plan.path_lonlat, plan.wp_lonlat)
    return ends.reshape(-1, 2)


def _rows(text):
    return [line.split("\t") for line in text.splitlines()[1:]]


@pytest.mark.parametrize("text, want", [
    ("servo:9:1900:1100", mission.Implement("servo", 9, 1900, 1100)),
    ("relay:0", mission.Implement("relay", 0)),
])
def test_parse_implement(text, want):
    assert mission.parse_implement(text) == want


@pytest.mark.parametrize("text", ["servo:9:1900", "relay:-1", "pump:1", "servo:a:1:2", "relay:1:2"])
def test_parse_implement_refuses(text):
    with pytest.raises(InputError, match="--implement"):
        mission.parse_implement(text)


def test_implement_and_turn_speed_at_the_lane_ends(plan):
    lanes = _lanes(plan)
    drive = mission.Drive(lanes, implement=mission.parse_implement("servo:9:1900:1100"), turn_speed=0.5)
    kept = mission.simplify_indices(plan.path_lonlat, 0.05, lanes.ravel())
    after = mission.drive_commands(kept, drive, speed=1.5)
    rows = _rows(mission.wpl_text(plan.path_lonlat[kept], speed=1.5, after=after))
    commands = [int(r[3]) for r in rows[1:]]  # after home
    assert commands[0] == mission.MAV_CMD_DO_CHANGE_SPEED  # --speed first
    pos = {int(v): k for k, v in enumerate(kept)}
    nav = [i for i, c in enumerate(commands) if c == mission.MAV_CMD_NAV_WAYPOINT]
    for entry, exit_ in lanes:
        at_entry, at_exit = nav[pos[entry]], nav[pos[exit_]]
        # entry: implement on, lane speed; exit: implement off, turn speed
        assert [(int(rows[1 + k][3]), float(rows[1 + k][5])) for k in (at_entry + 1, at_entry + 2)] == [
            (mission.MAV_CMD_DO_SET_SERVO, 1900.0), (mission.MAV_CMD_DO_CHANGE_SPEED, 1.5)]
        assert [(int(rows[1 + k][3]), float(rows[1 + k][5])) for k in (at_exit + 1, at_exit + 2)] == [
            (mission.MAV_CMD_DO_SET_SERVO, 1100.0), (mission.MAV_CMD_DO_CHANGE_SPEED, 0.5)]
    assert commands.count(mission.MAV_CMD_DO_SET_SERVO) == 2 * len(lanes)


def test_pymavlink_and_qgc_read_the_commands(plan, tmp_path):
    mavwp = pytest.importorskip("pymavlink.mavwp")
    lanes = _lanes(plan)
    drive = mission.Drive(lanes, implement=mission.parse_implement("relay:2"))
    mission.write_missions(plan.path_lonlat, None, mavlink=tmp_path / "m.waypoints", qgc=tmp_path / "m.plan",
                           simplify_m=0.05, drive=drive)
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(tmp_path / "m.waypoints"))
    relays = [loader.wp(i) for i in range(n) if loader.wp(i).command == mission.MAV_CMD_DO_SET_RELAY]
    assert [(w.param1, w.param2) for w in relays] == [(2, 1), (2, 0)] * len(lanes)
    import json

    items = json.loads((tmp_path / "m.plan").read_text())["mission"]["items"]
    relay_items = [it for it in items if it["command"] == mission.MAV_CMD_DO_SET_RELAY]
    assert len(relay_items) == 2 * len(lanes) and all("Altitude" not in it for it in relay_items)


def test_reverse_at_the_cusps(plan):
    path = plan.path_lonlat
    lanes = _lanes(plan)
    rev = np.zeros(len(path), bool)
    a, b = lanes[0, 1] + 2, lanes[0, 1] + 5  # vertices reached in reverse after the first lane
    rev[a : b + 1] = True
    kept = mission.simplify_indices(path, 0.05, np.concatenate([lanes.ravel(), [a - 1, b]]))
    after = mission.drive_commands(kept, mission.Drive(lanes, rev), None)
    pos = {int(v): k for k, v in enumerate(kept)}
    assert [it.params[0] for it in after[pos[a - 1]]] == [1.0]  # reverse from the cusp a - 1 on
    assert [it.params[0] for it in after[pos[b]]] == [0.0]  # forward again after b
    assert all(it.command == mission.MAV_CMD_DO_SET_REVERSE for k in (pos[a - 1], pos[b]) for it in after[k])


def test_too_many_items_is_refused_and_nothing_written(plan, tmp_path):
    with pytest.raises(OutputError, match="more than --max-items 10"):
        mission.write_missions(plan.path_lonlat, None, mavlink=tmp_path / "m.waypoints", simplify_m=0.05,
                               drive=mission.Drive(_lanes(plan)), max_items=10)
    assert not list(tmp_path.iterdir())


def test_turn_speed_needs_a_lane_speed(plan, tmp_path):
    with pytest.raises(InputError, match="--turn-speed needs --speed"):
        mission.write_missions(plan.path_lonlat, None, mavlink=tmp_path / "m.waypoints",
                               drive=mission.Drive(_lanes(plan), turn_speed=0.5))
