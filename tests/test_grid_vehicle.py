"""The grid planner's ``VehiclePath`` when a lane cannot be driven (issue 16): its waypoints are
those of the lanes driven, and every lane driven is one of its lanes (what ``deepway evaluate``
scores and ``deepway plan`` exports)."""

from __future__ import annotations

import cv2
import numpy as np

from deepway_gis.config import DEFAULT
from deepway_gis.pipeline import grid_vehicle_path
from deepway_gis.rows.scale import FieldScale
from deepway_gis.types import Detections


def test_the_ends_of_a_lane_left_out_are_not_waypoints_and_cost_no_lane(monkeypatch):
    # the planner could not drive lane 3 (its ends never reached; here one of them lies near
    # the last lane's exit, as a lane closed off deep in a field may): its waypoints are not on
    # the path; matched to their nearest vertex, the later waypoints' vertices were pushed past
    # every lane driven in between, and those lanes were lost from the path's lanes
    import deepway_gis.plan.astar as astar

    ys = [40, 56, 72, 88, 104, 120, 136, 152]
    mask = np.zeros((200, 240), np.uint8)
    for y in ys:
        cv2.line(mask, (40, y), (200, y), 1, 2)
    mid = [0.5 * (p + q) + 0.5 for p, q in zip(ys[:-1], ys[1:])]
    a = np.array([[37.0, m] for m in mid])
    b = np.array([[204.0, m] for m in mid])
    det = Detections(np.concatenate([a, b]), np.ones(2 * len(a)))
    real = astar.plan_path

    def without_lane_3(*args, **kwargs):
        p = real(*args, **kwargs)
        wp = p.waypoints
        xy = wp.xy.copy()
        xy[wp.lane == 3] = p.xy[-1] + (0.0, 1.0)  # never reached; nearest to the path's end
        moved = type(wp)(xy, wp.conf, wp.group, wp.lane, wp.left_out, wp.ignored)
        return type(p)(p.xy, moved, p.lanes_total, p.lanes_planned - 1, ["lane 3: no collision-free path reaches it"],
                       tuple(k for k in p.driven if k != 3))

    monkeypatch.setattr(astar, "plan_path", without_lane_3)
    vp = grid_vehicle_path(mask.astype(bool), det, DEFAULT, FieldScale(0.06))
    assert vp.lanes_total == 7 and vp.lanes_planned == 6
    assert len(vp.waypoints) == 2 * vp.lanes_planned  # the left-out lane's ends are not waypoints
    assert 3 not in vp.waypoints.lane.tolist()
    assert len(vp.lanes) == 6  # every lane driven is one of the path's lanes
    assert np.all(np.diff(vp.lanes[:, 1]) > 0)
    assert vp.planned().driven == tuple(k for k in range(7) if k != 3)

