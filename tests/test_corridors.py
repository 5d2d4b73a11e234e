"""Corridors (lanes of any shape), matching detections to their ends, and the route (issue 16).

Every field is drawn here: rows as polylines offset from a centre curve (pixel frame of the
mask, x = column, y = row, continuous). Each field returns the mask and the expected ends of
every lane (between rows k and k + 1): where the shorter of the two rows ends, on the centre
line between them.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from deepway_gis.order.corridors import (
    CorridorConfig,
    find_corridors,
    match_detections,
    route,
)
from deepway_gis.types import Detections

SHIFT = 4  # cv2 sub-pixel bits
SPACING = 14.0
THICK = 3


def _draw(size: int, rows: list[np.ndarray]) -> np.ndarray:
    mask = np.zeros((size, size), np.uint8)
    for pts in rows:
        fixed = np.round((np.asarray(pts) - 0.5) * (1 << SHIFT)).astype(np.int32)
        cv2.polylines(mask, [fixed], False, 255, THICK, cv2.LINE_8, SHIFT)
    return mask > 0


def _offset_field(centre: np.ndarray, offsets: np.ndarray, spans: list[tuple[float, float]], size: int):
    """Rows offset from a dense centre polyline (N, 2) along its normal; row k covers the
    fraction spans[k] of the curve's length. Returns (mask, expected ends (L, 2, 2))."""
    d = np.gradient(centre, axis=0)
    d /= np.linalg.norm(d, axis=1)[:, None]
    normal = np.stack([-d[:, 1], d[:, 0]], axis=1)
    n = len(centre)
    rows = []
    for o, (f0, f1) in zip(offsets, spans):
        i0, i1 = int(f0 * (n - 1)), int(f1 * (n - 1))
        rows.append(centre[i0 : i1 + 1] + o * normal[i0 : i1 + 1])
    ends = []
    for k in range(len(offsets) - 1):
        mid = 0.5 * (offsets[k] + offsets[k + 1])
        i0 = int(max(spans[k][0], spans[k + 1][0]) * (n - 1))
        i1 = int(min(spans[k][1], spans[k + 1][1]) * (n - 1))
        ends.append([centre[i0] + mid * normal[i0], centre[i1] + mid * normal[i1]])
    return _draw(size, rows), np.array(ends)


def _offsets(n_rows: int, spacing: float = SPACING) -> np.ndarray:
    return (np.arange(n_rows) - (n_rows - 1) / 2) * spacing


def straight(n_rows=8, angle_deg=20.0, size=260, spans=None):
    t = np.radians(angle_deg)
    u = np.array([np.cos(t), np.sin(t)])
    centre = size / 2 + np.linspace(-90, 90, 400)[:, None] * u
    return _offset_field(centre, _offsets(n_rows), spans or [(0.0, 1.0)] * n_rows, size)


def curved(n_rows=8, radius=120.0, size=300):
    a = np.linspace(np.pi, 1.5 * np.pi, 400)
    centre = np.array([size - 40.0, size - 40.0]) + radius * np.stack([np.cos(a), np.sin(a)], axis=1)
    return _offset_field(centre, _offsets(n_rows), [(0.0, 1.0)] * n_rows, size)


def s_shaped(n_rows=5, size=320):
    """A full sine period: two bends of opposite sense, radius 3 spacings at the inner rows."""
    x = np.linspace(30.0, 290.0, 600)
    period, inner = 260.0, 3 * SPACING
    amp = period**2 / (4 * np.pi**2 * (inner + _offsets(n_rows).max()))
    centre = np.stack([x, size / 2 + amp * np.sin(2 * np.pi * (x - 30.0) / period)], axis=1)
    return _offset_field(centre, _offsets(n_rows), [(0.0, 1.0)] * n_rows, size)


def l_shaped(n_rows=7, size=300):
    """Rows turning 90 degrees at a sharp (mitred) corner: right along y, then down."""
    x0, xc, yc, y1 = 30.0, 200.0, 90.0, 270.0
    offs = _offsets(n_rows)
    rows = [np.array([[x0, yc - d], [xc + d, yc - d], [xc + d, y1]]) for d in offs]
    ends = []
    for k in range(n_rows - 1):
        d = 0.5 * (offs[k] + offs[k + 1])
        ends.append([[x0, yc - d], [xc + d, y1]])
    return _draw(size, rows), np.array(ends)


def fan(n_rows=8, size=300):
    """Straight rows converging: the spacing goes from 0.5 to 1.5 times SPACING."""
    x0, x1, yc = 40.0, 260.0, 150.0
    offs = _offsets(n_rows)
    rows = [np.array([[x0, yc + 0.5 * o], [x1, yc + 1.5 * o]]) for o in offs]
    ends = []
    for k in range(n_rows - 1):
        m = 0.5 * (offs[k] + offs[k + 1])
        ends.append([[x0, yc + 0.5 * m], [x1, yc + 1.5 * m]])
    return _draw(size, rows), np.array(ends)


def irregular(n_rows=9, size=260, seed=3):
    rng = np.random.default_rng(seed)
    spans = [(float(a), float(b)) for a, b in zip(rng.uniform(0.0, 0.25, n_rows), rng.uniform(0.7, 1.0, n_rows))]
    return straight(n_rows, 0.0, size, spans)


def two_blocks(size=360):
    m1, e1 = straight(6, 0.0, 200)
    m2, e2 = straight(5, 60.0, 200)
    mask = np.zeros((size, size), bool)
    mask[:200, :200] |= m1
    mask[size - 200 :, size - 200 :] |= m2
    return mask, np.concatenate([e1, e2 + (size - 200)]), (len(e1), len(e2))


def _check(mask, ends, tol=0.6 * SPACING):
    """One corridor per lane, each lane's two ends within tol of a corridor's two ends."""
    cs = find_corridors(mask)
    assert len(cs) == len(ends), f"{len(cs)} corridors for {len(ends)} lanes"
    got = np.array([[c.end_a, c.end_b] for c in cs.corridors])
    for a, b in ends:
        d = np.minimum(
            np.linalg.norm(got[:, 0] - a, axis=1) + np.linalg.norm(got[:, 1] - b, axis=1),
            np.linalg.norm(got[:, 0] - b, axis=1) + np.linalg.norm(got[:, 1] - a, axis=1),
        )
        assert d.min() < 2 * tol, f"lane {a} -> {b}: nearest corridor ends {d.min():.1f} px away"
    return cs


@pytest.mark.parametrize("field", [straight, curved, s_shaped, l_shaped, fan, irregular], ids=lambda f: f.__name__)
def test_one_corridor_per_lane_with_its_ends(field):
    mask, ends = field()
    cs = _check(mask, ends)
    assert len({c.block for c in cs.corridors}) == 1
    for c in cs.corridors:
        assert c.row_left != c.row_right
        assert np.allclose(c.xy[0], c.end_a) and np.allclose(c.xy[-1], c.end_b)


def test_l_shaped_corridor_turns_90_degrees():
    mask, ends = l_shaped()
    cs = find_corridors(mask)
    for c in cs.corridors:
        start = c.xy[min(3, len(c.xy) - 1)] - c.xy[0]
        stop = c.xy[-1] - c.xy[max(-4, -len(c.xy))]
        cos = start @ stop / (np.linalg.norm(start) * np.linalg.norm(stop))
        assert abs(cos) < 0.2  # the two ends leave at right angles


def test_fan_widths_follow_the_spacing():
    mask, _ = fan()
    cs = find_corridors(mask)
    w = np.array([c.width_px for c in cs.corridors])
    assert w.min() > 0.4 * SPACING and w.max() < 1.2 * SPACING


def test_neighbouring_corridors_share_a_row_and_a_sense():
    mask, ends = straight()
    cs = find_corridors(mask)
    a = np.array([c.end_a for c in cs.corridors])
    # every end_a on the same side of the block (the A group)
    u = np.array([np.cos(np.radians(20.0)), np.sin(np.radians(20.0))])
    side = np.sign((a - np.array([130.0, 130.0])) @ u)
    assert len(set(side)) == 1


def test_two_blocks_are_two_blocks():
    mask, ends, sizes = two_blocks()
    cs = _check(mask, ends)
    blocks = np.array([c.block for c in cs.corridors])
    assert sorted(np.bincount(blocks)) == sorted(sizes)


def test_a_gap_in_a_row_does_not_split_a_lane():
    mask, ends = straight(6, 0.0)
    mask[:, 125:129] = False  # a 4 px hole through every row
    _check(mask, ends)


def test_no_rows_no_corridors():
    assert len(find_corridors(np.zeros((50, 50), bool))) == 0
    assert len(find_corridors(np.ones((50, 50), bool))) == 0
    one_row = np.zeros((60, 60), bool)
    one_row[30:32, 5:55] = True
    assert len(find_corridors(one_row)) == 0


def test_detections_matched_one_missing_lane_inferred_and_flagged():
    mask, ends = straight()
    cs = find_corridors(mask)
    truth = ends.reshape(-1, 2)
    skip = 3  # lane 3 has no detection at either end
    keep = np.ones(len(truth), bool)
    keep[2 * skip : 2 * skip + 2] = False
    det_xy = np.concatenate([truth[keep], [[5.0, 5.0]]])  # plus one spurious, far from every end
    det = Detections(det_xy, np.full(len(det_xy), 0.9))
    le = match_detections(cs, det)
    assert le.n_spurious == 1 and le.spurious.tolist() == [len(det_xy) - 1]
    assert le.inferred.sum() == 2
    lane = np.flatnonzero(le.inferred.any(axis=1))
    assert len(lane) == 1 and le.inferred[lane[0]].all()
    assert np.all(le.conf[le.inferred] == 0) and np.all(le.detection[le.inferred] == -1)
    # the inferred ends are where that lane opens into the headland
    a, b = ends[skip]
    got = le.xy[lane[0]]
    assert min(np.linalg.norm(got[0] - a) + np.linalg.norm(got[1] - b),
               np.linalg.norm(got[0] - b) + np.linalg.norm(got[1] - a)) < SPACING
    # matched ends take the detection's position
    matched = ~le.inferred
    assert np.allclose(le.xy[matched], det_xy[le.detection[matched]])


def test_duplicate_detection_is_spurious_not_a_second_end():
    mask, ends = straight(5, 0.0)
    cs = find_corridors(mask)
    truth = ends.reshape(-1, 2)
    det_xy = np.concatenate([truth, truth[:1] + 1.0])
    le = match_detections(cs, Detections(det_xy, np.ones(len(det_xy))))
    assert le.inferred.sum() == 0 and le.n_spurious == 1


def _serpentine_ok(ends, rt):
    """Consecutive lanes are neighbours, entered on the side the last one was left."""
    xy = np.array([ends[k] if f else ends[k][::-1] for k, f in zip(rt.order, rt.forward)])
    turns = np.linalg.norm(xy[1:, 0] - xy[:-1, 1], axis=1)
    return turns


def test_route_is_a_serpentine_on_one_block():
    mask, ends = straight(10)
    cs = find_corridors(mask)
    le = match_detections(cs, Detections(ends.reshape(-1, 2), np.ones(2 * len(ends))))
    rt = route(cs, le.xy)
    assert sorted(rt.order.tolist()) == list(range(len(cs)))
    turns = _serpentine_ok(le.xy, rt)
    assert np.all(turns < 1.5 * SPACING)  # every turn to the neighbour, never across the block
    assert rt.headland_px == pytest.approx(turns.sum())
    assert rt.headland_px < 1.2 * (len(cs) - 1) * SPACING


def test_route_finishes_a_block_before_the_next():
    mask, ends, sizes = two_blocks()
    cs = find_corridors(mask)
    rt = route(cs)
    blocks = np.array([cs.corridors[k].block for k in rt.order])
    assert np.count_nonzero(np.diff(blocks)) == 1  # one move between the blocks


@pytest.mark.parametrize("field", [irregular, l_shaped, fan, s_shaped], ids=lambda f: f.__name__)
def test_route_goes_lane_by_neighbouring_lane(field):
    mask, _ = field()
    cs = find_corridors(mask)
    rt = route(cs)
    rows = [{cs.corridors[k].row_left, cs.corridors[k].row_right} for k in rt.order]
    assert all(p & q for p, q in zip(rows[:-1], rows[1:]))  # each next lane shares a row
    xy = np.array([cs.ends()[2 * k : 2 * k + 2][:: 1 if f else -1] for k, f in zip(rt.order, rt.forward)])
    turns = np.linalg.norm(xy[1:, 0] - xy[:-1, 1], axis=1)
    assert np.all(turns < 2.5 * SPACING)  # a turn at the same side, never across the field


def test_route_senses_are_the_cheapest_for_the_order():
    # staggered ends: the dynamic programme's total equals the best of all 2^n senses
    import itertools

    mask, _ = irregular(n_rows=7)
    cs = find_corridors(mask)
    rt = route(cs)
    ends = cs.ends().reshape(-1, 2, 2)[rt.order]
    best = np.inf
    for senses in itertools.product([True, False], repeat=len(ends)):
        xy = np.array([e if f else e[::-1] for e, f in zip(ends, senses)])
        best = min(best, np.linalg.norm(xy[1:, 0] - xy[:-1, 1], axis=1).sum())
    assert rt.headland_px == pytest.approx(best)


def test_config_is_honoured():
    mask, ends = straight()
    strict = CorridorConfig(min_length_spacings=50.0)
    assert len(find_corridors(mask, strict)) == 0


def test_route_drives_one_side_of_a_hole_then_the_other():
    # a hole in the middle of a block (an interior headland 4 spacings long across 4 rows):
    # the lanes through it are split in two; the route drives the lanes on one side of the
    # hole lane by neighbouring lane, then those on the other, never to and fro across it
    # (satellite img69: levels of the breadth-first chain alternated between the two sides)
    mask, _ = straight(12, angle_deg=90.0, size=260)
    centre = mask.shape[0] // 2
    x0 = int(130 - 2.5 * SPACING)
    mask[centre - 28 : centre + 28, x0 : x0 + int(5 * SPACING)] = False
    cs = find_corridors(mask)
    assert len(cs) > 11  # the lanes through the hole are two corridors each
    rt = route(cs)
    assert sorted(rt.order.tolist()) == list(range(len(cs)))
    rows = [{cs.corridors[k].row_left, cs.corridors[k].row_right} for k in rt.order]
    jumps = sum(not (p & q) for p, q in zip(rows[:-1], rows[1:]))
    assert jumps <= 1  # one move back to the other side of the hole
    side = [(1 if f else 0, 0 if f else 1) for f in rt.forward]  # (exit side, entry side)
    across = sum(a[0] != b[1] for a, b in zip(side[:-1], side[1:]))
    assert across <= 1


def test_lanes_of_rows_converging_to_their_ends_are_found():
    # three rows fanning out of one end of a block (satellite_curved_dev img106): their lanes
    # narrow to 2 px where the rows meet; the headland test ahead of such an end measures the
    # lane's width there, not its median width (3 spacings), whose disc reached the next rows
    mask = np.zeros((260, 360), np.uint8)
    for i in range(5):  # parallel rows, 12 px apart
        cv2.line(mask, (20, 60 + 12 * i), (320, 60 + 12 * i), 1, 3)
    for start, end in [((40, 113), (320, 150)), ((40, 118), (320, 200)), ((30, 124), (320, 240))]:
        cv2.line(mask, start, end, 1, 3)
    cs = find_corridors(mask.astype(bool))
    assert len(cs) == 7  # 8 rows, 7 lanes
    assert max(c.width_px for c in cs.corridors) > 20  # the widest fan lane, 3 spacings wide at its open end


def test_the_shortest_row_of_a_tapering_block_keeps_its_lane():
    # a block whose rows shorten to 1.4 spacings (satellite_curved_dev img118 after the scale
    # rule's 0.26x: rows of 20 px area); the last row is a row, not a speck, and its lane is found
    mask = np.zeros((200, 240), np.uint8)
    for i, length in enumerate([200, 170, 140, 110, 80, 50, 20]):
        cv2.line(mask, (220 - length, 40 + 14 * i), (220, 40 + 14 * i), 1, 3)
    cs = find_corridors(mask.astype(bool))
    assert len(cs) == 6
    assert min(c.length_px for c in cs.corridors) > 10
