"""``plan.widths.lane_widths``: how wide a lane is and where it narrows, told when the
clearance closes it (in metres, by ``pipeline.explain_closed``)."""

import numpy as np
import pytest

from deepway_gis.plan.smooth import SourceRows, net_rows
from deepway_gis.plan.widths import lane_widths

LINE = np.array([[0.0, 23.0], [199.0, 23.0]])


def _lane():
    """Two rows 10 px thick with a lane 6 px wide between them (y 20-26)."""
    m = np.zeros((60, 200), bool)
    m[10:20] = True
    m[26:36] = True
    return m


@pytest.mark.parametrize("pinch, width", [(0, 6), (2, 4), (3, 3), (5, 1)])
def test_typical_and_narrowest_width(pinch, width):
    """Across a gap drawn along the grid the narrowest width reads half a px short (on half-px
    sub-cells), never more than the lane's; the typical width is right."""
    m = _lane()
    m[20:20 + pinch, 100:104] = True  # a row's edge juts into the lane
    typical, narrowest, where = lane_widths(net_rows(m), LINE, 16.0)
    assert typical == pytest.approx(6.0, abs=0.01)
    assert narrowest == pytest.approx(width - 0.5, abs=0.01)
    if pinch:
        assert 99 <= where[0] <= 105 and 20 + pinch <= where[1] <= 26
    else:
        assert where is None


def test_closed_lane_is_zero_wide():
    m = _lane()
    m[20:26, 150:152] = True  # the rows touch
    assert lane_widths(net_rows(m), LINE, 16.0)[1:] == (0.0, None)


def test_source_finer_than_the_net_grid():
    """The same lane at 4 src px per net px (the lanes 4x wider in src px): the same net px."""
    m = np.repeat(np.repeat(_lane(), 4, axis=0), 4, axis=1)
    m[80:88, 400:416] = True  # a 2 net px jut
    rows = SourceRows(m, 4.0, np.zeros((60, 200), bool))
    typical, narrowest, _ = lane_widths(rows, LINE, 16.0)
    assert typical == pytest.approx(6.0, abs=0.2) and narrowest == pytest.approx(4.0, abs=0.2)


def test_a_pinch_between_corners_is_not_read_wider():
    """Two rows' corners 2 px apart diagonally-free: the width is at most the true gap."""
    m = _lane()
    m[20:23, 90:100] = True  # the upper row's corner at (100, 23)
    m[23:26, 101:112] = True  # the lower row's corner at (101, 23): 1 px apart across x
    narrowest = lane_widths(net_rows(m), LINE, 16.0)[1]
    assert narrowest <= 1.0 + 1e-6


@pytest.mark.parametrize("reason", ["closed; no collision-free path along it keeps the clearance",
                                    "no collision-free path reaches it"])
def test_a_lane_nothing_reaches_is_told_where_it_narrows(reason):
    """A lane whose ends lie in pockets of free space ("no collision-free path reaches it")
    is told its narrowest passage too, as a closed lane is (satellite_curved_dev img141)."""
    from deepway_gis.pipeline import explain_closed
    from deepway_gis.rows.scale import FieldScale
    from deepway_gis.types import OrderedWaypoints, PlannedPath

    m = _lane()
    m[20:24, 100:104] = True  # 2 px left of a 6 px lane: 0.2 m at 0.1 m/px
    wp = OrderedWaypoints(LINE.copy(), np.ones(2), np.array([0, 1]), np.array([0, 0]))
    planned = PlannedPath(np.zeros((0, 2)), wp, 1, 0, [f"lane 0: {reason}"], missed=((0, LINE.copy(), reason),))
    traced = np.array([[0.0, 23.0], [100.0, 23.0], [199.0, 23.0]])  # a corridor's line (two points: a chord)
    told = explain_closed(planned, m, FieldScale(0.1), 0.3, 16.0, {0: traced})
    assert told.left_out[0].startswith(f"lane 0: {reason}: it narrows to 0.15 m at [net ")
    assert told.left_out[0].endswith("under the 0.60 m the vehicle needs (twice --clearance)")
    assert told.missed[0][2] == told.left_out[0].partition(": ")[2]
