"""The generator's real-vineyard shapes (``--shapes``, issue 16): L bends, S curves, fans and
wavy boundaries, labelled one A and one B waypoint per lane, rows that never touch."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from deepway_gis.cli.app import app
from deepway_gis.learn import shapes
from deepway_gis.learn.synth import MIN_ROWS, generate_field

FIELDS = range(10)


@pytest.fixture(scope="module")
def shaped():
    return [generate_field(11, i, shapes=True) for i in FIELDS]


def _turn_deg(row: np.ndarray, step: int) -> float:
    d = np.diff(row[::step], axis=0)
    a = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return float(np.degrees(a.max() - a.min()))


def test_same_arguments_same_field_and_the_other_kinds_unchanged():
    a, b = generate_field(4, 2, shapes=True), generate_field(4, 2, shapes=True)
    assert np.array_equal(a.mask, b.mask) and np.array_equal(a.waypoints, b.waypoints)
    # the flag draws nothing when off: the sets made before it reproduce
    assert np.array_equal(generate_field(4, 2).mask, generate_field(4, 2, shapes=False).mask)


def test_one_a_and_one_b_waypoint_per_lane_inside_the_image(shaped):
    for f in shaped:
        assert f.n_rows >= MIN_ROWS
        assert len(f.waypoints) == 2 * (f.n_rows - 1)
        assert np.array_equal(f.lane, np.repeat(np.arange(f.n_rows - 1), 2))
        h, w = f.mask.shape
        assert np.all((f.waypoints >= 0) & (f.waypoints < [w, h]))
        idx = np.floor(f.waypoints).astype(int)
        assert f.mask[idx[:, 1], idx[:, 0]].mean() <= 0.05  # in the lane, not on a row


def test_a_lane_s_waypoints_are_near_both_of_its_rows(shaped):
    for f in shaped:
        for (x, y), lane in zip(f.waypoints, f.lane):
            for r in (f.rows[lane], f.rows[lane + 1]):
                assert np.min(np.linalg.norm(r - (x, y), axis=1)) < 2.5 * f.row_spacing_px


def test_neighbouring_rows_never_touch(shaped):
    for f in shaped:
        canvas = np.zeros(f.mask.shape, np.int32)
        for k, r in enumerate(f.rows[::2]):  # every other row: each must stay apart from the next
            pts = np.round(r).astype(np.int32)[None]
            cv2.polylines(canvas, pts, False, k + 1, 1)
        odd = np.zeros(f.mask.shape, np.uint8)
        for r in f.rows[1::2]:
            cv2.polylines(odd, np.round(r).astype(np.int32)[None], False, 1, 1)
        # centre lines of neighbouring rows keep at least (1 - fan) of the spacing minus jitter
        dt = cv2.distanceTransform((odd == 0).astype(np.uint8), cv2.DIST_L2, 5)
        assert dt[canvas > 0].min() >= 2.0


def test_the_set_has_bends_fans_and_wavy_borders():
    rng = np.random.default_rng(0)
    drawn = [shapes.draw_shape(rng, 12.0, 300.0) for _ in range(300)]
    bends = np.array([len(s["bends"]) for s in drawn])
    assert {0, 1, 2} <= set(bends)
    angles = np.degrees([abs(a) for s in drawn for a, _ in s["bends"]])
    assert angles.min() >= 20 and angles.max() <= 100 and np.mean(angles > 45) > 0.5
    radii = np.array([r for s in drawn for _, r in s["bends"]]) / 12.0
    assert np.mean(radii < 1) > 0.2 and np.mean((radii >= 3) & (radii <= 12)) > 0.4
    assert 0.2 < np.mean([s["fan"] > 0 for s in drawn]) < 0.7
    poly = np.array([[0.0, 0.0], [0.0, 100.0], [100.0, 100.0], [100.0, 0.0]])
    wavy = [shapes.irregular_border(np.random.default_rng(i), poly) for i in range(20)]
    assert sum(len(p) > 4 for p in wavy) >= 6


def test_shaped_rows_turn_more_than_the_curved_set(shaped):
    turns = [max(_turn_deg(r, 8) for r in f.rows if len(r) > 40) for f in shaped]
    curved = [max(_turn_deg(r, 8) for r in generate_field(11, i, curved=True).rows if len(r) > 40) for i in FIELDS]
    assert np.median(turns) > 30 > np.median(curved)


def test_an_l_bend_keeps_the_spacing_and_sharpens_inside():
    shape = {"bends": [(np.pi / 2, 30.0)], "between": [], "start": 0.0, "fan": 0.0, "fan_sign": 1.0,
             "radius": 200.0}
    v = np.array([-20.0, 0.0, 20.0, 40.0])  # 40 lies inside the bend's radius 30: a sharp corner
    rows = shapes.row_points(shape, np.zeros(2), np.array([1.0, 0.0]), np.array([0.0, 1.0]), v, 200.0)
    lines = [r[r[:, 0] > shapes.FAR / 2] for r in rows]
    for a, b in zip(lines[:-1], lines[1:]):  # no point of a row nearer the next than the offset (20 px)
        d = np.min(np.linalg.norm(a[::5, None] - b[None], axis=2), axis=1)
        assert d.min() > 19.0 and np.median(np.abs(d - 20.0)) < 0.5  # wider only around a sharp corner
    seg = np.diff(lines[-1], axis=0)
    turn = np.degrees(np.abs(np.diff(np.arctan2(seg[:, 1], seg[:, 0]))))
    assert turn.max() > 45  # the inner row turns at one point


def test_cli_shapes_flag(tmp_path):
    out = tmp_path / "s"
    r = CliRunner().invoke(app, ["synth", str(out), "--n", "2", "--seed", "3", "--shapes", "--workers", "1", "-q"])
    assert r.exit_code == 0, r.output
    assert '"shapes": true' in (out / "synth.json").read_text()
    assert (out / "img1.png").is_file()
