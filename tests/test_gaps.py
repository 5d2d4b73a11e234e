"""Gaps in rows are not row ends (issue 15): ``gaps.bridge_gaps`` and the pipeline on a field
with 2 m gaps in several rows."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from deepway_gis.rows.gaps import bridge_gaps, row_direction
from rowfields import curved_field, straight_field

GAPS = [(1, 60), (3, 120), (4, 90), (6, 150)]  # (row, px from the row's start) of each 10 px gap


def _gapped(angle_deg=0.0, gap_px=10, spacing=12.0, length=200.0, size=300, n_rows=9):
    """A straight field with a ``gap_px`` gap cut across rows of GAPS; (mask, gapped, gap
    centres (x, y))."""
    mask, a, _ = straight_field(n_rows, spacing, length, angle_deg, size)
    t = np.radians(angle_deg)
    u, n = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])
    c = np.array([size / 2, size / 2])
    offs = (np.arange(n_rows) - (n_rows - 1) / 2) * spacing
    yy, xx = np.mgrid[0:size, 0:size] + 0.5
    gapped = mask.copy()
    centres = []
    for row, at in GAPS:
        centre = c + offs[row] * n + (at - length / 2 + gap_px / 2) * u
        along = (xx - centre[0]) * u[0] + (yy - centre[1]) * u[1]
        across = (xx - centre[0]) * n[0] + (yy - centre[1]) * n[1]
        gapped &= ~((np.abs(along) <= gap_px / 2) & (np.abs(across) <= spacing / 3))
        centres.append(centre)
    return mask, gapped, np.array(centres)


@pytest.mark.parametrize("angle", [0.0, 20.0, 63.0, 90.0, 135.0])
def test_short_gaps_are_bridged_long_ones_and_lanes_kept(angle):
    mask, gapped, _ = _gapped(angle)
    assert (mask & ~gapped).sum() > 4 * 10
    bridged = bridge_gaps(gapped, max_gap_px=18.0, spacing_px=12.0)
    assert not (gapped & ~bridged).any()  # only adds
    # every gap closed: each row one piece again, its gap pixels (nearly all) filled
    assert cv2.connectedComponents(bridged.astype(np.uint8), connectivity=8)[0] - 1 == 9
    assert (mask & ~bridged).sum() <= 0.35 * (mask & ~gapped).sum()
    assert (bridged & ~mask).sum() <= 0.02 * mask.sum()  # nothing else: lanes stay free
    short = bridge_gaps(gapped, max_gap_px=6.0, spacing_px=12.0)  # the 10 px gaps are longer: they stay
    assert cv2.connectedComponents(short.astype(np.uint8), connectivity=8)[0] - 1 == 9 + len(GAPS)



@pytest.mark.parametrize("angle", [0.0, 7.8, 52.0])
def test_thin_rows_off_the_quantised_angles_are_bridged(angle):
    """The drone sample's rows are 2 px thick at 7.8 deg: with 15 deg between the closing's
    angles their gaps stayed row ends."""
    mask, _, _ = straight_field(9, 12.0, 200.0, angle, 300)
    _, gapped, _ = _gapped(angle, gap_px=14)
    gapped &= mask
    bridged = bridge_gaps(gapped, max_gap_px=18.0, spacing_px=12.0)
    assert cv2.connectedComponents(bridged.astype(np.uint8), connectivity=8)[0] - 1 == 9


def test_bends_and_ragged_edges_are_not_thickened():
    """Rows with no gap get no pixel: neither the inside of a bend (a straight line along a
    curved row) nor the notches of a ragged edge (they closed narrow lanes at the clearance)."""
    mask, _, _ = curved_field(n_rows=8, spacing=12.0)
    rng = np.random.default_rng(0)
    rim = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~mask
    ragged = mask | (rim & (rng.random(mask.shape) < 0.3))  # bumps, and notches between them
    assert cv2.connectedComponents(ragged.astype(np.uint8), connectivity=8)[0] - 1 == 8
    bridged = bridge_gaps(ragged, max_gap_px=18.0, spacing_px=12.0)
    assert (bridged & ~ragged).sum() == 0


def test_a_row_tip_is_not_joined_to_its_neighbours_side():
    """Rows converging (a fan, or a row ending against another): the closing's line from a
    tip reaches the neighbour's side; that closes a lane's end and is no gap."""
    mask = np.zeros((120, 200), np.uint8)
    cv2.line(mask, (10, 60), (190, 60), 1, 2)  # a long row
    cv2.line(mask, (10, 40), (100, 56), 1, 2)  # converging on it, its tip 3 px from the side
    mask = mask.astype(bool)
    bridged = bridge_gaps(mask, max_gap_px=18.0, spacing_px=12.0)
    assert (bridged & ~mask).sum() == 0

def test_row_direction_follows_curved_rows():
    mask, _, _ = curved_field(n_rows=8, spacing=12.0)
    d = row_direction(mask, 12.0)
    yy, xx = np.nonzero(mask)
    centre = np.array([270.0, 270.0])
    radial = np.arctan2(yy + 0.5 - centre[1], xx + 0.5 - centre[0])
    tangent = (radial + np.pi / 2) % np.pi
    err = np.abs((d[yy, xx] - tangent + np.pi / 2) % np.pi - np.pi / 2)
    assert np.median(np.degrees(err)) < 5


def test_plan_with_2m_gaps_has_no_extra_lane_and_no_waypoint_at_a_gap(tmp_path):
    from deepway_gis import georef
    from deepway_gis.detect.onnx import default_model_path
    from deepway_gis.pipeline import plan_field
    from deepway_gis.learn.synth_files import write_geotiff

    if not default_model_path().is_file():
        pytest.skip("no shipped model")
    gsd = 0.2  # rows 12 px = 2.4 m apart, gaps 10 px = 2 m
    mask, gapped, centres = _gapped()
    whole, cut = tmp_path / "whole.tif", tmp_path / "gaps.tif"
    write_geotiff(whole, mask, gsd_m=gsd)
    write_geotiff(cut, gapped, gsd_m=gsd)
    ref = plan_field(whole)
    res = plan_field(cut)
    assert ref.planned.lanes_total == 8 and ref.planned.complete
    assert res.planned.lanes_total == 8 and res.planned.complete
    wp_src = georef.net_to_src(res.planned.waypoints.xy, res.grid)
    d = np.linalg.norm(wp_src[:, None, :] - centres[None, :, :], axis=2)
    assert d.min() > 3 * 12  # no waypoint near a gap: they are all at the rows' ends


@pytest.mark.parametrize("angle", [0.0, 20.0, 63.0])
def test_gaps_in_rows_with_ragged_edges_are_bridged(angle):
    """Bumps on the rows' edges: the closings fill the notches between them too, pieces joined
    to a gap's bridge; the gap is still found between its two tips (session 8's review: 39 of
    147 such gaps stayed row ends)."""
    size = 300
    mask, _, _ = straight_field(9, 12.0, 220.0, angle, size)
    rng = np.random.default_rng(1)
    rim = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~mask
    mask |= rim & (rng.random(mask.shape) < 0.3)
    t = np.radians(angle)
    u, n = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])
    yy, xx = np.mgrid[0:size, 0:size] + 0.5
    gapped = mask.copy()
    for row in (1, 3, 5, 7):
        for at in (-60, 0, 60):
            c = np.array([size / 2, size / 2]) + (row - 4) * 12.0 * n + at * u
            along, across = (xx - c[0]) * u[0] + (yy - c[1]) * u[1], (xx - c[0]) * n[0] + (yy - c[1]) * n[1]
            gapped &= ~((np.abs(along) <= 4) & (np.abs(across) <= 4))
    pieces = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)[0]
    assert cv2.connectedComponents(gapped.astype(np.uint8), connectivity=8)[0] >= pieces + 12  # (and bumps cut off)
    bridged = bridge_gaps(gapped, max_gap_px=18.0, spacing_px=12.0)
    assert cv2.connectedComponents(bridged.astype(np.uint8), connectivity=8)[0] == pieces


@pytest.mark.parametrize("gap", [2, 5])
@pytest.mark.parametrize("touch_at", [None, 2, 12])
def test_a_gap_beside_a_row_touching_its_neighbour_is_bridged(gap, touch_at):
    """Rows 14 px apart; the gapped row touches the next one through a short bar ``touch_at``
    px before the gap (or not at all). Within a spacing of the tip the neighbour is not part of
    the row; a 2 px gap is a gap too (its tips 3 px apart)."""
    m = np.zeros((120, 240), bool)
    for y in (30, 44, 58, 72, 86):
        m[y : y + 3, 10:230] = True
    m[58:61, 118 : 118 + gap] = False
    if touch_at is not None:
        m[61:72, 118 - touch_at] = True
    bridged = bridge_gaps(m, max_gap_px=18.0, spacing_px=14.0)
    assert bridged[58:61, 118 : 118 + gap].all()


def test_a_bridge_lies_in_a_rows_line_not_beside_a_row_or_in_a_lane():
    """What the closing adds between two tips is kept only where the gap lies in a row's line,
    free across the rows on both sides: not a sliver beside a row, nor one along a lane (dev
    img130 at 0.03 m/px: a notch of one row joined to the next row's side in a bend, which split
    an L-shaped lane)."""
    from deepway_gis.rows.gaps import _in_a_rows_line

    mask = np.zeros((64, 200), bool)
    for y in (20, 32, 44):  # rows 3 px wide, 12 px apart, along +x
        mask[y - 1 : y + 2, 10:190] = True
    gap = np.zeros_like(mask)
    gap[31:34, 90:100] = True
    mask &= ~gap  # a 10 px gap in the middle row
    along = np.array([1.0, 0.0])
    assert _in_a_rows_line(mask, gap, 0, 0, along, 12.0)
    in_lane = np.zeros_like(mask)
    in_lane[22:25, 60:120] = True  # along the lane between the first two rows, against the first
    assert not _in_a_rows_line(mask, in_lane, 0, 0, along, 12.0)
    beside = np.zeros_like(mask)
    beside[46, 40:80] = True  # a sliver along the last row's outer edge (nothing beyond it)
    assert not _in_a_rows_line(mask, beside, 0, 0, along, 12.0)
    # the window's offset is honoured
    assert _in_a_rows_line(mask, gap[20:50, 80:110], 20, 80, along, 12.0)


def test_the_compiled_tip_test_is_the_numpy_one():
    """``_is_tip`` (a compiled flood fill) answers as ``_is_tip_numpy`` (OpenCV's labels) for
    places at random on ragged random rows, in every direction, near the mask's borders too."""
    from deepway_gis.rows.gaps import _is_tip, _is_tip_numpy

    rng = np.random.default_rng(11)
    mask, _, _ = straight_field(angle_deg=17)
    mask = mask & (rng.random(mask.shape) > 0.15)
    ys, xs = np.nonzero(mask)
    answers = set()
    for reach in (4.0, 9.5, 14.0):
        r = int(np.ceil(reach))
        disc = np.hypot(*np.mgrid[-r : r + 1, -r : r + 1]) <= reach
        for _ in range(150):
            k = rng.integers(len(ys))
            n = int(rng.integers(1, 5))
            cy = np.clip(ys[k] + rng.integers(-1, 2, n), 0, mask.shape[0] - 1)
            cx = np.clip(xs[k] + rng.integers(-1, 2, n), 0, mask.shape[1] - 1)
            at = np.array([cx.mean(), cy.mean()])
            t = rng.uniform(0, 2 * np.pi)
            u = np.array([np.cos(t), np.sin(t)])
            fast = _is_tip(mask, at, cy, cx, u, reach, disc)
            assert fast == _is_tip_numpy(mask, at, cy, cx, u, reach, disc)
            answers.add(fast)
    assert answers == {True, False}
