"""The grid planner's search grid and corridors are built in the background (issue 20): while
the network runs in ``deepway plan``, and while the detections are ordered everywhere. The
plan is the one built in sequence, and an error in the background reaches the caller."""

import numpy as np
import pytest

from deepway_gis.config import DEFAULT
from deepway_gis.jit import in_background
from deepway_gis.learn.synth import generate_field
from deepway_gis.order.corridors import find_corridors, prepare_corridors
from deepway_gis.plan.astar import Grid, plan_ordered, plan_path, prepare_path
from deepway_gis.order import order_detections
from deepway_gis.types import Detections


def test_in_background_returns_the_result_or_raises_the_error():
    get = in_background(lambda a, b=0: a + b, 2, b=3)
    assert get() == 5 and get() == 5

    def fail():
        raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        in_background(fail)()


@pytest.fixture(scope="module")
def field():
    f = generate_field(seed=11, index=0, height=320, width=320)
    return f.mask > 0, Detections(np.asarray(f.waypoints, float)[:, :2], np.ones(len(f.waypoints)))


def _same(a, b):
    assert np.array_equal(a.xy, b.xy)
    assert (a.lanes_total, a.lanes_planned, list(a.left_out)) == (b.lanes_total, b.lanes_planned, list(b.left_out))


def test_a_prepared_plan_is_the_sequential_one(field):
    mask, det = field
    # in sequence, as before: order, then the grid
    waypoints, lanes = order_detections(mask, det, DEFAULT)
    grid = Grid(mask, 1.5, DEFAULT.centre_cost, lanes.spacing, None, budget=True)
    sequential = plan_ordered(mask, waypoints, DEFAULT, 1.5, lanes, grid=grid)
    assert sequential.lanes_planned >= 5
    _same(plan_path(mask, det, DEFAULT, clearance_px=1.5), sequential)  # the grid beside the ordering
    prepared = prepare_path(mask, DEFAULT, 1.5, max_detections=len(det))  # and the corridors too
    _same(plan_path(mask, det, DEFAULT, clearance_px=1.5, prepared=prepared), sequential)


def test_prepared_corridors_are_the_corridors_or_none_for_noise(field):
    mask, det = field
    n, cs = prepare_corridors(mask, len(det))
    assert n > 0 and len(cs()) == len(find_corridors(mask))
    n, cs = prepare_corridors(mask, len(det), start=in_background)
    assert len(cs()) == len(find_corridors(mask))
    noise = np.random.default_rng(0).random((300, 300)) < 0.3
    n, cs = prepare_corridors(noise, 10)
    assert cs is None and n > 8 * 10 + 256  # the ordering falls back to the clusters' without them


def test_more_detections_than_prepared_for_fall_back_without_error():
    """A noisy mask prepared for fewer detections than it gets (no corridors prepared) is
    ordered by the clusters' fallback, as without the preparation, and never raises."""
    rng = np.random.default_rng(0)
    noise = rng.random((300, 300)) < 0.3
    det = Detections(rng.random((2000, 2)) * 300, np.ones(2000))
    prepared = prepare_path(noise, DEFAULT, 1.0, max_detections=10)
    assert prepared.corridors[1] is None
    _same(plan_path(noise, det, DEFAULT, clearance_px=1.0, prepared=prepared),
          plan_path(noise, det, DEFAULT, clearance_px=1.0))


def test_no_waypoints_build_no_grid(monkeypatch):
    """A mask without detections asks for no grid (over BACKGROUND_MAX_PX it was built in
    sequence for nothing: 1.6 s on a 5.8 M px mask)."""
    import deepway_gis.plan.astar as astar

    mask = generate_field(seed=3, index=0, height=200, width=200).mask > 0
    monkeypatch.setattr(astar, "BACKGROUND_MAX_PX", 1)
    built = []
    real = astar.Grid
    monkeypatch.setattr(astar, "Grid", lambda *a, **k: built.append(1) or real(*a, **k))
    out = plan_path(mask, Detections.empty(), DEFAULT, clearance_px=1.0)
    assert len(out.xy) == 0 and built == []


def test_a_large_field_is_prepared_in_sequence(field, monkeypatch):
    """Over BACKGROUND_MAX_PX net px nothing runs in the background (the grid beside the
    network's buffers raised an 18.5 M px field's peak memory from 1.73 to 2.41 GB): the
    grid is built when the plan asks for it, and the plan is the same."""
    import deepway_gis.plan.astar as astar

    mask, det = field
    expected = plan_path(mask, det, DEFAULT, clearance_px=1.5)
    monkeypatch.setattr(astar, "BACKGROUND_MAX_PX", mask.size - 1)

    def no_thread(*args, **kwargs):
        raise AssertionError("a thread was started")

    monkeypatch.setattr(astar, "in_background", no_thread)
    prepared = prepare_path(mask, DEFAULT, 1.5, max_detections=len(det))
    assert prepared.corridors is None
    _same(plan_path(mask, det, DEFAULT, clearance_px=1.5, prepared=prepared), expected)
