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
    with pytest.raises(OutputError, match="--split"):
        mission.write_missions(plan.path_lonlat, None, mavlink=tmp_path / "m.waypoints", simplify_m=0.05,
                               drive=mission.Drive(_lanes(plan)), max_items=10)
    assert not list(tmp_path.iterdir())


def test_turn_speed_needs_a_lane_speed(plan, tmp_path):
    with pytest.raises(InputError, match="--turn-speed needs --speed"):
        mission.write_missions(plan.path_lonlat, None, mavlink=tmp_path / "m.waypoints",
                               drive=mission.Drive(_lanes(plan), turn_speed=0.5))


def _wpl_items(path):
    rows = [line.split("\t") for line in path.read_text().splitlines()[1:]]
    return [(int(r[3]), float(r[4]), float(r[5]), float(r[8]), float(r[9])) for r in rows]


def test_split_at_lane_exits(tmp_path):
    """--split: parts of at most --max-items items (home included), each starting where the
    previous one stopped, with its home, speed and the implement off; every lane in one part."""
    mavwp = pytest.importorskip("pymavlink.mavwp")
    import json

    from test_export import serpentine_plan as field

    plan = field(lanes=8)
    lanes = _lanes(plan)
    drive = mission.Drive(lanes, implement=mission.parse_implement("relay:3"), turn_speed=0.5)
    whole = mission.write_missions(plan.path_lonlat, None, mavlink=tmp_path / "all.waypoints", simplify_m=0.05,
                                   speed=1.5, drive=drive)
    total = len(_wpl_items(tmp_path / "all.waypoints"))
    done = mission.write_missions(plan.path_lonlat, None, mavlink=tmp_path / "m.waypoints", qgc=tmp_path / "m.plan",
                                  nav2=tmp_path / "m.yaml", simplify_m=0.05, speed=1.5, drive=drive, max_items=30,
                                  split=True)
    k = len(done.parts)
    assert k >= 3 and total > 30
    assert [p.name for p in done.files] == ([f"m_{i}.waypoints" for i in range(1, k + 1)]
                                            + [f"m_{i}.plan" for i in range(1, k + 1)] + ["m.yaml"])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["all.waypoints", *(p.name for p in done.files)])
    np.testing.assert_array_equal(done.simple, whole.simple)
    relay_on = 0
    previous_end = None
    for i in range(1, k + 1):
        loader = mavwp.MAVWPLoader()
        n = loader.load(str(tmp_path / f"m_{i}.waypoints"))
        assert n <= 30  # home included
        items = [loader.wp(j) for j in range(n)]
        assert items[0].current == 1 and items[0].command == mission.MAV_CMD_NAV_WAYPOINT  # home
        assert items[1].command == mission.MAV_CMD_DO_CHANGE_SPEED and items[1].param2 == 1.5
        nav = [w for w in items[1:] if w.command == mission.MAV_CMD_NAV_WAYPOINT]
        assert (items[0].x, items[0].y) == (nav[0].x, nav[0].y)  # home where the part starts
        if previous_end is not None:
            assert (nav[0].x, nav[0].y) == previous_end  # where the previous part stopped
        previous_end = (nav[-1].x, nav[-1].y)
        relays = [int(w.param2) for w in items if w.command == mission.MAV_CMD_DO_SET_RELAY]
        if i > 1:  # starts at the previous part's last lane exit: implement off there
            assert relays[0] == 0
            relays = relays[1:]
        assert relays == [1, 0] * (len(relays) // 2) and relays  # whole lanes only, ends off
        relay_on += relays.count(1)
        doc = json.loads((tmp_path / f"m_{i}.plan").read_text())["mission"]
        assert len(doc["items"]) + 1 <= 30
        assert [it["doJumpId"] for it in doc["items"]] == list(range(1, len(doc["items"]) + 1))
        np.testing.assert_allclose(doc["plannedHomePosition"][:2], [nav[0].x, nav[0].y], atol=1e-9)
    assert relay_on == len(lanes)
    assert len((tmp_path / "m.yaml").read_text().split("latitude")) - 1 == len(done.simple)  # nav2: one file


def test_split_refuses_a_lane_over_the_limit(plan, tmp_path):
    with pytest.raises(OutputError, match="cannot be split"):
        mission.write_missions(plan.path_lonlat, None, mavlink=tmp_path / "m.waypoints", simplify_m=0.05,
                               drive=mission.Drive(_lanes(plan)), max_items=3, split=True)
    assert not list(tmp_path.iterdir())


def test_split_names():
    from pathlib import Path

    assert mission.split_names(Path("a/m.plan"), 1) == [Path("a/m.plan")]
    assert mission.split_names(Path("a/m.plan"), 2) == [Path("a/m_1.plan"), Path("a/m_2.plan")]
    # 10 parts or more: numbered to the same width, so that they sort in order
    twelve = [p.name for p in mission.split_names(Path("a/m.plan"), 12)]
    assert twelve[0] == "m_01.plan" and twelve[-1] == "m_12.plan" and sorted(twelve) == twelve
