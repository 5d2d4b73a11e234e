"""The grid planner's clearance is a guarantee to the source raster's row pixel edges, and its
path is straightened (issue 17): measured as a user's simulator would, on the written path."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import rasterio

from deepway_gis.config import DEFAULT
from deepway_gis.pipeline import plan_field
from deepway_gis.plan.astar import grow_rows
from deepway_gis.plan.smooth import SourceRows, shortcut

SAMPLE = Path(__file__).resolve().parents[1] / "sample_fields" / "straight_utm32n.tif"


def test_rows_grow_to_their_pixel_edges():
    rows = np.zeros((9, 9), bool)
    rows[4, 4] = True
    # 1.2 px from the square: its 8 neighbours (0.5 and 0.71 px from it) are blocked; (2, 0)
    # is 1.5 px away, (2, 1) 1.58: free. Between pixel centres the diagonal ones were free.
    blocked = grow_rows(rows, 1.2)
    assert blocked.sum() == 9 and blocked[3:6, 3:6].all()
    assert not grow_rows(rows, 0.0)[3, 4]


def test_segment_checks_against_source_squares():
    src = np.zeros((20, 20), bool)
    src[10, :] = True  # a row along y in [10, 11) src px
    rows = SourceRows(src, 0.5, np.zeros((40, 40), bool))  # 2 net px per src px
    # a segment at y = 9.7 src px (0.3 from the edge) keeps 0.25 src px = 0.5 net px, not 0.3 src px
    a, b = np.array([2.0, 19.4]), np.array([30.0, 19.4])
    assert rows.segment_ok(a, b, 0.4)
    assert not rows.segment_ok(a, b, 0.7)
    # a staircase beside the row is straightened into one segment
    stairs = np.array([[x, 16.0 + (x % 2)] for x in range(2, 31)], float)
    assert list(shortcut(stairs, np.array([], int), rows, 0.4)) == [0, len(stairs) - 1]


def test_default_plan_keeps_the_clearance_to_the_source_rows():
    res = plan_field(SAMPLE, DEFAULT, lines=False)
    with rasterio.open(SAMPLE) as ds:
        rows = ds.read(1) > 0
        res_m = ds.res[0]
    f = 8  # the exact distance to row pixel squares, on 1/8 px sub-cells
    fine = np.kron(rows.astype(np.uint8), np.ones((f, f), np.uint8))
    dist = cv2.distanceTransform(1 - fine, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) / f - 0.5 / f
    path = res.vehicle.xy  # net px: what the missions drive
    seg = [np.linspace(a, b, max(2, int(np.hypot(*(b - a)) * 8))) for a, b in zip(path[:-1], path[1:])]
    pts = np.concatenate(seg) / res.grid.scale  # src px
    d = dist[(pts[:, 1] * f).astype(int), (pts[:, 0] * f).astype(int)] * res_m
    clearance = DEFAULT.robot.clearance
    assert d.min() >= clearance - 1.0 / f * res_m  # within the check's sub-cell
    # straight lanes are a few segments, not staircases: about 2 vertices a lane plus the turns
    assert len(path) < 12 * res.planned.lanes_planned


def test_preview_draws_the_lanes_left_out():
    from deepway_gis.export.preview import LEFT_OUT, render_preview

    mask = np.zeros((60, 60), bool)
    img = render_preview(mask, left_out=[np.array([[10.0, 5.0], [10.0, 55.0]])])
    red = np.all(img == LEFT_OUT, axis=2)
    assert red[5:56, 8:13].any() and not red[:, 20:].any()
    assert 0.3 < red[5:56, 8:13].any(axis=1).mean() < 0.8  # dashed


def test_preview_has_a_title_a_legend_and_left_out_lane_ids():
    """A preview said nothing of what its colours are, and its numbers were waypoint indices
    (a QA review): a title strip with the legend, lane ids, "lane N" on the lanes left out,
    and a small field drawn at least ``min_side`` px a side."""
    from deepway_gis.export.preview import LEFT_OUT, render_preview

    mask = np.zeros((60, 60), bool)
    plain = render_preview(mask, left_out=[np.array([[10.0, 5.0], [10.0, 55.0]])])
    titled = render_preview(mask, left_out=[np.array([[10.0, 5.0], [10.0, 55.0]])], left_out_ids=[4],
                            title="f: incomplete, 0 of 1 lanes planned", min_side=300)
    assert plain.shape == (60, 60, 3)
    assert titled.shape[1] == 300 and titled.shape[0] > 300  # 5x, and the strip above it
    strip = titled[: titled.shape[0] - 300]
    assert (strip != 255).any() and np.all(strip == LEFT_OUT, axis=2).any()  # text, and the legend's colour
    body = titled[titled.shape[0] - 300:]
    label = np.all(body == LEFT_OUT, axis=2)[:, 60:]  # right of the dashes (x 50 at 5x): the "lane 4" text
    assert label.any()


def test_planner_grid_given_wins_over_the_vehicle_options(tmp_path, monkeypatch):
    """``--planner grid --clearance C`` plans with the grid planner at C (it used to switch to
    the vehicle planner whenever a vehicle option was given); what the grid planner cannot do
    (a turning radius, reversing, a headland band) is refused in one line."""
    from typer.testing import CliRunner

    import deepway_gis.pipeline as pipeline
    from deepway_gis.cli.app import app

    seen = []
    real = pipeline.plan_vehicle

    def spy(mask, det, config, *a, **k):
        seen.append((config.planner, config.robot.clearance))
        return real(mask, det, config, *a, **k)

    monkeypatch.setattr(pipeline, "plan_vehicle", spy)
    res = CliRunner().invoke(app, ["plan", str(SAMPLE), "-o", str(tmp_path / "p.geojson"), "--planner", "grid",
                                   "--clearance", "0.2", "-q"])
    assert res.exit_code in (0, 1), res.output
    assert seen == [("grid", 0.2)]
    res = CliRunner().invoke(app, ["plan", str(SAMPLE), "-o", str(tmp_path / "q.geojson"), "--planner", "grid",
                                   "--turning-radius", "2"])
    assert res.exit_code == 2 and "need --planner vehicle" in res.output and not (tmp_path / "q.geojson").exists()


def test_a_move_that_grazes_a_corner_is_forbidden():
    """Two free cell centres can both keep the clearance while the step between them passes
    a row pixel's corner closer: the search may not make that move."""
    from deepway_gis.plan.smooth import MOVE_DX, MOVE_DY

    src = np.zeros((12, 12), bool)
    src[5, 5] = True
    rows = SourceRows(src, 1.0, np.zeros((12, 12), bool))
    near = np.zeros((12, 12), np.float32)  # no cell is taken as far from the rows
    c = 1.2  # the diagonal neighbours (0.71 px at their centres) have points 1.27 px away
    blocked, vertex, band = rows.blocked(c, near)
    forbid = rows.forbidden(c, blocked, vertex, band)
    assert (vertex > 0).any()  # cells whose centre is too near, with another point that is not
    # every allowed move between free cells keeps c, vertex to vertex, checked on 200 points
    for i, j in zip(*np.nonzero(~blocked)):
        a = rows.vertices(np.array([[i, j]]), vertex)[0]
        for k in range(8):
            ni, nj = i + MOVE_DY[k], j + MOVE_DX[k]
            if not (0 <= ni < 12 and 0 <= nj < 12) or blocked[ni, nj] or (forbid[i, j] >> k) & 1:
                continue
            b = rows.vertices(np.array([[ni, nj]]), vertex)[0]
            t = np.linspace(0, 1, 200)[:, None]
            pts = a + t * (b - a)
            dx = np.maximum(np.maximum(5 - pts[:, 0], pts[:, 0] - 6), 0)
            dy = np.maximum(np.maximum(5 - pts[:, 1], pts[:, 1] - 6), 0)
            assert np.hypot(dx, dy).min() >= c - 1e-9, (i, j, k)
    assert forbid.any()  # some moves between free cells do graze the corner


def test_row_runs_checks_match_the_pixel_checks():
    """The exact checks along row runs (a source finer than the net grid: ``smooth._runs``)
    give the pixel-by-pixel answers: the distance to the nearest row square, and whether a
    segment comes within the clearance, on random masks and points, touching and inside
    squares included."""
    from deepway_gis.plan import smooth

    rng = np.random.default_rng(11)
    for density in (0.05, 0.3, 0.7):
        src = rng.random((60, 70)) < density
        src[:, 30:34] = True  # a long run
        ptr, starts, ends = smooth._runs(src)
        assert ends.max() <= src.shape[1] and (starts < ends).all()
        pts = np.concatenate([rng.uniform(-2, 72, size=(400, 2)), rng.integers(0, 60, size=(50, 2)).astype(float)])
        for c in (0.0, 0.7, 1.9, 4.5):
            c2 = c * c
            for x, y in pts:
                assert smooth._near_runs(ptr, starts, ends, x, y, c2) == smooth._near_px(src, x, y, c2)
        seg = rng.uniform(-2, 72, size=(300, 4))
        seg[:, 2:] = seg[:, :2] + rng.normal(0, 3, size=(300, 2))
        for c in (0.0, 1.2, 3.0):
            for ax, ay, bx, by in seg:
                assert (smooth._segment_near_runs(ptr, starts, ends, src.shape[1], ax, ay, bx, by, c * c)
                        == smooth._segment_near_px(src, ax, ay, bx, by, c * c))
