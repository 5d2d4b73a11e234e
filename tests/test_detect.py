"""The runtime detector: decode equation, suppression, the shipped ONNX model and its metadata."""

import numpy as np
import pytest

from deepway_gis.config import DEFAULT, PAPER_CONF_THRESHOLD, PAPER_SUPPRESSION_PX, resolve_thresholds
from deepway_gis.detect.onnx import Detector, default_model_path
from deepway_gis.detect.decode import decode, suppress
from deepway_gis.errors import ModelError
from deepway_gis.types import Detections


def test_decode_equation_on_hand_made_output():
    k = 8
    out = np.zeros((3, 4, 5), np.float32)
    out[0, 1, 2] = 0.95  # cell row 1, column 2
    out[1, 1, 2] = 0.0  # dx = 0: centre of the cell
    out[2, 1, 2] = -1.0  # dy = -1: top edge of the cell
    out[0, 3, 4] = 0.91
    out[1, 3, 4] = 1.0  # right edge
    out[2, 3, 4] = 0.5
    out[0, 0, 0] = 0.5  # below the threshold
    det = decode(out, k, 0.9)
    order = np.argsort(-det.conf)
    xy = det.xy[order]
    # y_O = k (y_U + (Delta + 1) / 2)
    np.testing.assert_allclose(xy[0], [8 * (2 + 0.5), 8 * (1 + 0.0)])
    np.testing.assert_allclose(xy[1], [8 * (4 + 1.0), 8 * (3 + 0.75)])
    np.testing.assert_allclose(det.conf[order], [0.95, 0.91], rtol=1e-6)


def test_suppression_keeps_most_confident_of_close_points():
    xy = np.array([[0.0, 0.0], [5.0, 0.0], [20.0, 0.0], [27.9, 0.0], [40.0, 0.0]])
    conf = np.array([0.5, 0.9, 0.8, 0.95, 0.7])
    kept = suppress(Detections(xy, conf), 8.0)
    np.testing.assert_allclose(sorted(kept.xy[:, 0]), [5.0, 27.9, 40.0])


def test_suppression_then_threshold_equals_threshold_then_suppression():
    rng = np.random.default_rng(0)
    det = Detections(rng.uniform(0, 100, (300, 2)), rng.uniform(0, 1, 300))
    for t in (0.3, 0.6, 0.9):
        a = suppress(det, 8.0)
        a_xy = a.xy[a.conf > t]
        sel = det.conf > t
        b = suppress(Detections(det.xy[sel], det.conf[sel]), 8.0)
        assert {tuple(p) for p in a_xy} == {tuple(p) for p in b.xy}


def test_missing_model_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        Detector(tmp_path / "nope.onnx")


def test_not_an_onnx_file_is_a_model_error(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_text("not a model")
    with pytest.raises(ModelError, match="cannot load model"):
        Detector(bad)


@pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model yet")
def test_shipped_model_loads_with_metadata():
    det = Detector()
    meta = det.metadata
    for key in ("deepway.k", "deepway.placement", "deepway.row_spacing_px_median", "deepway.input",
                "deepway.train_data", "deepway.code_version", "deepway.val_ap"):
        assert key in meta, key
    assert det.k == 8
    assert det.placement in ("paper", "followup")
    out = det.raw(np.zeros((120, 200), bool))
    assert out.shape == (3, 15, 25)
    cfg = det.thresholds(DEFAULT)
    assert len(det.detect(np.zeros((120, 200), bool), cfg.conf_threshold, cfg.suppression_px)) == 0


def test_thresholds_follow_one_rule():
    """t_c and d_c: an explicit option > the model's metadata > the paper's defaults."""
    paper = resolve_thresholds(DEFAULT)
    assert (paper.conf_threshold, paper.suppression_px) == (PAPER_CONF_THRESHOLD, PAPER_SUPPRESSION_PX)
    model = resolve_thresholds(DEFAULT, 0.1, 6.0)
    assert (model.conf_threshold, model.suppression_px) == (0.1, 6.0)
    explicit = resolve_thresholds(DEFAULT.with_(conf_threshold=0.5, suppression_px=4.0), 0.1, 6.0)
    assert (explicit.conf_threshold, explicit.suppression_px) == (0.5, 4.0)
    if default_model_path().is_file():  # the shipped model records its t_c (0.1), not the paper's
        det = Detector()
        assert det.thresholds(DEFAULT).conf_threshold == float(det.metadata["deepway.conf_threshold"])


@pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model yet")
def test_the_network_sees_the_occupied_box_and_finds_the_same_waypoints():
    """Issue 20: a field in a corner of a large empty mask is detected on its bounding box plus
    a margin; the waypoints are those of the whole mask (the cells outside are P = 0)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from rowfields import straight_field

    field, _, _ = straight_field(angle_deg=20)
    mask = np.zeros((900, 1000), bool)
    mask[37 : 37 + field.shape[0], 51 : 51 + field.shape[1]] = field
    det = Detector()
    cropped, whole = det.raw(mask), det.raw(mask, crop_margin=0)
    assert cropped.shape == whole.shape
    a, b = decode(cropped, det.k, 0.5), decode(whole, det.k, 0.5)
    assert len(a) == len(b) > 0
    assert np.abs(np.sort(a.xy, axis=0) - np.sort(b.xy, axis=0)).max() < 0.5


def test_thin_rows_are_widened_to_the_training_width():
    """Rows 1 px wide (a field of thin rows brought down to the network's spacing) are detected
    as rows 3 px wide; rows as wide as the training rows are left alone."""
    from deepway_gis.detect.tiles import row_width_px, widen_thin_rows

    thin = np.zeros((120, 160), bool)
    thin[20:100:12, 20:140] = True
    assert abs(row_width_px(thin) - 1.0) < 0.3
    wide = widen_thin_rows(thin)
    assert abs(row_width_px(wide) - 3.0) < 0.3
    assert wide[thin].all() and wide.sum() > 2.5 * thin.sum()
    three = np.zeros((120, 160), bool)
    for r in range(20, 100, 12):
        three[r - 1 : r + 2, 20:140] = True
    assert widen_thin_rows(three) is three
    assert row_width_px(np.zeros((8, 8), bool)) is None
