"""Every count of a plan agrees: a lane counted as planned is in the path, the lanes layer and
the missions (issue 16; a QA review, session 17: satellite img31 said 61 lanes planned and drew
59, img92 said "1 of 133" and wrote no path)."""

from __future__ import annotations

import numpy as np

from deepway_gis import pipeline
from deepway_gis.config import DEFAULT
from deepway_gis.pipeline import _waypoint_vertices
from deepway_gis.types import GROUP_A, GROUP_B, OrderedWaypoints, PlannedPath


def test_waypoints_take_their_own_vertices_in_driving_order():
    """The path passes near lane 1's exit again later: its nearest vertex anywhere was that
    later pass's, before its entry's, so the lane had no vertices of its own."""
    xy = np.array([[0, 0], [0, 10], [5, 10], [5, 0], [0.1, 0.2], [9, 9]], float)
    wp = np.array([[0, 0], [0, 10], [5, 10], [5, 0]], float)
    assert _waypoint_vertices(xy, wp).tolist() == [0, 1, 2, 3]
    again = np.array([[0, 0], [3, 0], [0, 0], [3, 0]], float)  # the same place twice, in order
    assert _waypoint_vertices(again, again).tolist() == [0, 1, 2, 3]
    assert _waypoint_vertices(np.zeros((0, 2)), wp).tolist() == []


def test_a_lane_whose_ends_are_one_vertex_is_left_out(monkeypatch):
    """A lane the planner counted as driven whose two ends are one point of the path (a pocket
    of free space a few px long) is left out, saying so: planned + left out = total."""
    xy = np.array([[0, 0], [0, 50], [10, 50], [10, 0], [10, 0]], float)
    wp = OrderedWaypoints(np.array([[0, 0], [0, 50], [10, 0], [10, 0]], float), np.ones(4),
                          np.array([GROUP_A, GROUP_B, GROUP_A, GROUP_B]), np.array([0, 0, 1, 1]))
    planned = PlannedPath(xy, wp, 2, 2, [], (0, 1))
    monkeypatch.setattr("deepway_gis.plan.astar.plan_path", lambda *a, **k: planned)
    vp = pipeline.grid_vehicle_path(np.zeros((60, 20), bool), None, DEFAULT, _Scale())
    assert vp.lanes_planned == 1 and vp.lanes[:, 0].tolist() == [0]
    assert [lane for lane, _, _ in vp.missed] == [1] and "too short to drive" in vp.left_out[0]
    assert vp.waypoints.lane.tolist() == [0, 0]
    assert vp.planned().lanes_planned == len(vp.planned().driven) == 1


class _Scale:
    def px(self, metres):
        return 1.0
