"""Conversion between the paper and follow-up waypoint placements, on generated fields."""

from __future__ import annotations

import numpy as np
import pytest

from deepway_gis.learn.placement import convert_placement
from deepway_gis.learn.synth import generate_field


@pytest.mark.slow
@pytest.mark.parametrize("curved", [False, True])
def test_converted_labels_land_on_the_other_convention(curved):
    errors, raw = [], []
    for i in range(12):
        follow = generate_field(21, i, curved=curved)
        paper = generate_field(21, i, curved=curved, placement="paper")
        to_paper = convert_placement(follow.waypoints, follow.mask, "followup", "paper")
        to_follow = convert_placement(paper.waypoints, paper.mask, "paper", "followup")
        errors += [np.linalg.norm(to_paper - paper.waypoints, axis=1), np.linalg.norm(to_follow - follow.waypoints, axis=1)]
        raw.append(np.linalg.norm(follow.waypoints - paper.waypoints, axis=1))
    errors, raw = np.concatenate(errors), np.concatenate(raw)
    assert np.median(errors) < 1.5  # px, against a median difference of a third of a spacing
    assert np.median(errors) < 0.3 * np.median(raw)
    assert np.percentile(errors, 90) < 3.0


def test_given_spacing_moves_by_half_of_it_into_the_field():
    mask = np.zeros((100, 100), bool)
    for x in range(20, 81, 10):
        mask[30:90, x - 1 : x + 2] = True  # vertical rows from y = 30 to 90, the field below
    xy = np.array([[25.5, 35.5], [45.5, 84.5]])
    out = convert_placement(xy, mask, "followup", "paper", row_spacing_px=10.0)
    assert np.allclose(out, [[25.5, 40.5], [45.5, 79.5]], atol=0.4)
    back = convert_placement(out, mask, "paper", "followup", row_spacing_px=10.0)
    assert np.allclose(back, xy, atol=0.4)


def test_a_row_sticking_out_shortens_the_step():
    """Paper point = (sqrt(s^2 + delta^2) - delta) / 2 past the shorter row's end."""
    mask = np.zeros((120, 100), bool)
    mask[30:110, 39:42] = True  # row at x = 40 starts at y = 30
    mask[45:110, 59:62] = True  # row at x = 60 starts 15 px further in (delta = 15)
    mask[30:110, 79:82] = True
    xy = np.array([[50.5, 45.5]])  # follow-up: level with the shorter row's end, mid-lane
    out = convert_placement(xy, mask, "followup", "paper", row_spacing_px=20.0)
    depth = (np.hypot(20.0, 15.0) - 15.0) / 2  # 2.5 px
    assert np.allclose(out, [[50.5, 45.5 + depth]], atol=0.6)


def test_no_op_cases():
    mask = np.zeros((10, 10), bool)
    xy = np.array([[1.0, 2.0]])
    assert np.array_equal(convert_placement(xy, mask, "paper", "paper"), xy)
    assert convert_placement(np.zeros((0, 2)), mask, "paper", "followup").shape == (0, 2)
    with pytest.raises(ValueError):
        convert_placement(xy, mask, "paper", "other")


def test_annotation_gap_between_two_csvs_of_one_dataset(tmp_path):
    from deepway_gis.learn.dataset import write_waypoints_csv
    from deepway_gis.learn.placement import annotation_gap
    from deepway_gis.learn.synth_files import SynthOptions, write_dataset

    write_dataset(tmp_path, 3, seed=2, options=SynthOptions(size=400), workers=1)
    paper = [(f"img{i}", generate_field(2, i, 400, 400, placement="paper").waypoints, None) for i in range(3)]
    write_waypoints_csv(tmp_path / "paper.csv", paper, with_class=False)
    raw, converted = annotation_gap(tmp_path, "paper.csv", "waypoints.csv", "paper", "followup")
    assert len(raw) == len(converted) == sum(len(p[1]) for p in paper)
    assert np.median(converted) < 0.5 * np.median(raw)


def test_single_row_steps_finds_a_short_row_between_long_ones():
    from deepway_gis.learn.placement import single_row_steps

    mask = np.zeros((200, 160), bool)
    for k, x in enumerate(range(20, 141, 20)):
        top = 70 if k == 3 else 30  # the fourth row (x = 80) starts 2 spacings further in
        mask[top:180, x - 1 : x + 2] = True
    # lane entrances: level with the shorter row's end, mid-lane, at both ends
    tops = [30, 30, 70, 70, 30, 30]
    xy = np.array([[x + 10.5, t + 0.5] for x, t in zip(range(20, 121, 20), tops)]
                  + [[x + 10.5, 179.5] for x in range(20, 121, 20)])
    steps = single_row_steps(mask, xy)
    assert len(steps) == 10  # 5 pairs of neighbouring lanes at each end
    assert np.sum(steps > 1.5) == 1 and np.max(steps) == pytest.approx(2.0, abs=0.15)
    assert np.sum(np.abs(steps) > 0.5) == 1
