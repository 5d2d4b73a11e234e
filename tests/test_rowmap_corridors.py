"""Lane lines drawn along the ordering's corridor centre lines (``row_map(given=...)``): they
follow a lane however it bends, and start and end at its waypoints."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from rowfields import straight_field

from deepway_gis.config import DEFAULT
from deepway_gis.order import order_detections
from deepway_gis.rows.rowmap import row_map
from deepway_gis.types import Detections


def test_a_given_corridor_line_is_cut_at_waypoints_inside_it():
    mask, a, b = straight_field(angle_deg=0.0)
    wps, lanes = order_detections(mask, Detections(np.vstack([a, b]), np.ones(2 * len(a))), DEFAULT, 12.0)
    known = lanes.lane_lines()
    assert all(line is not None for line in known)
    # each lane entered two spacings late and left two spacings early
    xy = wps.xy.copy()
    sense = np.sign(xy[1::2, 0] - xy[0::2, 0]).repeat(2)
    xy[:, 0] += 24 * sense * np.where(np.arange(len(xy)) % 2 == 0, 1, -1)
    inside = replace(wps, xy=xy)
    rm = row_map(mask, inside, DEFAULT, 12.0, given=[known[int(lane)] for lane in inside.lane[0::2]])
    assert len(rm.lanes) == len(a)
    for lane in rm.lanes:
        ends = xy[2 * lane.order : 2 * lane.order + 2]
        assert np.abs(lane.xy[[0, -1]] - ends).max() < 1.0
        assert np.all(np.diff(lane.xy[:, 0]) * np.sign(ends[1, 0] - ends[0, 0]) >= -1e-9)  # no step back
