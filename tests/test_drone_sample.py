"""The drone-resolution sample field (issue 15): 0.05 m/px, rows 2.4 m apart with gaps of
missing plants, planned complete by the shipped model."""

from pathlib import Path

import pytest

from deepway_gis.detect.onnx import default_model_path
from deepway_gis.learn.dataset import read_waypoints_csv

SAMPLE = Path(__file__).resolve().parents[1] / "sample_fields" / "drone_utm32n.tif"

pytestmark = pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")


@pytest.mark.slow
def test_drone_sample_plans_complete():
    from deepway_gis.pipeline import plan_field

    xy, _ = read_waypoints_csv(SAMPLE.with_name("drone_utm32n_waypoints.csv"))
    lanes = len(xy["img0"]) // 2
    res = plan_field(SAMPLE)
    assert res.info.gsd_x == pytest.approx(0.05)
    assert res.spacing_m == pytest.approx(2.43, rel=0.03)
    # complete: every lane found is driven, and none of the ground truth's is missing (the
    # shipped model adds one spurious lane at the field's right edge: issue 15's report)
    assert res.planned.complete and res.planned.lanes_planned == res.planned.lanes_total >= lanes
