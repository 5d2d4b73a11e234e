"""``evaluate_dataset`` and ``deepway evaluate`` on a tiny dataset written in tmp_path."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from deepway_gis.cli.app import app
from deepway_gis.learn import evaluate
from deepway_gis.learn.dataset import write_field_png, write_waypoints_csv
from deepway_gis.errors import InputError, PlanIncomplete
from deepway_gis.learn.evaluate import annotation_placement, evaluate_dataset
from deepway_gis.types import GROUP_A, GROUP_B, Detections, OrderedWaypoints, PlannedPath

# Fields of n vertical rows, 3 px wide, every 15 px from x = 10, spanning y = 20 ... 80;
# one lane between two rows, its waypoints at (lane centre, 15) = A and (lane centre, 85) = B
# (integer CSV indices 17, 15 -> continuous 17.5, 15.5).
N_ROWS = (6, 4, 5)


def _field(n_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mask = np.zeros((100, 100), bool)
    xs = 10 + 15 * np.arange(n_rows)
    for x in xs:
        mask[20:81, x - 1 : x + 2] = True
    lanes = (xs[:-1] + xs[1:]) // 2
    xy = np.array([(x + 0.5, y + 0.5) for x in lanes for y in (15, 85)])
    cls = np.array([GROUP_A, GROUP_B] * len(lanes))
    return mask, xy, cls


@pytest.fixture
def dataset(tmp_path):
    records = []
    for i, n in enumerate(N_ROWS):
        mask, xy, cls = _field(n)
        write_field_png(tmp_path / f"img{i}.png", mask)
        records.append((f"img{i}", xy, cls))
    write_waypoints_csv(tmp_path / "waypoints.csv", records)
    write_waypoints_csv(tmp_path / "waypoints_deepway_paper.csv", records, with_class=False)
    return tmp_path


def _n_gt() -> int:
    return sum(2 * (n - 1) for n in N_ROWS)


def test_annotation_placement_from_the_name():
    assert annotation_placement(None) == "followup"
    assert annotation_placement("waypoints.csv") == "followup"
    assert annotation_placement("some/dir/waypoints_deepway_paper.csv") == "paper"


def test_ground_truth_as_prediction_gives_ap_one(dataset):
    seen = []
    res = evaluate_dataset(dataset, None, progress=lambda done, total: seen.append((done, total)))
    assert res.n_images == 3 and seen == [(1, 3), (2, 3), (3, 3)]
    assert res.ap.ap == {r: 1.0 for r in (2, 3, 4, 6, 8)}
    assert np.all(res.ap.recall == 1.0)
    assert res.coverage is None
    out = res.to_json()
    assert {"n_images", "ap", "coverage", "seconds_per_image"} <= out.keys()
    assert out["ap"] == {"2": 1.0, "3": 1.0, "4": 1.0, "6": 1.0, "8": 1.0}
    assert out["n_images"] == 3 and out["coverage"] is None
    json.dumps(out)
    res = evaluate_dataset(dataset, None, annotation="waypoints_deepway_paper.csv", limit=2)
    assert res.n_images == 2 and res.annotation_placement == "paper"
    assert res.ap.ap[2] == 1.0


def _by_order(outputs):
    """A detector returning the given Detections one image after the other."""
    it = iter(outputs)
    return lambda mask: next(it)


def test_a_detector_shifted_beyond_rc_misses(dataset):
    # every detection 2.5 px off its waypoint: a miss at r_c = 2, a hit from r_c = 3
    dets = [Detections(_field(n)[1] + [2.5, 0.0], np.full(2 * (n - 1), 0.95)) for n in N_ROWS]
    res = evaluate_dataset(dataset, _by_order(dets))
    assert res.ap.ap[2] == 0.0 and res.ap.ap[3] == 1.0
    assert res.ap.fn[0, 0] == _n_gt()
    assert res.detector == "model" and not res.converted


def test_the_planner_gets_confident_suppressed_detections_and_cs_is_scored(dataset):
    def serpentine(mask, det):
        # drive the lanes left to right, alternating A->B and B->A
        xy = det.xy[np.lexsort((det.xy[:, 1], det.xy[:, 0]))].reshape(-1, 2, 2)
        xy[1::2] = xy[1::2, ::-1]
        xy = xy.reshape(-1, 2)
        group = np.where(xy[:, 1] < 50, GROUP_A, GROUP_B)
        n = len(xy) // 2
        wp = OrderedWaypoints(xy, np.ones(len(xy)), group, np.repeat(np.arange(n), 2))
        return PlannedPath(xy, wp, n, n)

    received = []

    def planner(mask, det, *_):
        received.append(det)
        if len(received) == 2:
            raise PlanIncomplete("no lanes")
        path = serpentine(mask, det)
        if len(received) == 3:
            path.left_out.append("lane 9: a note")
        return path

    dets = []
    for n in N_ROWS:
        xy = _field(n)[1]
        # the GT at 0.95, plus a 0.5 point (below t_c = 0.9) and a 0.94 one 3 px from a GT
        # point (suppressed at d_c = 8): the planner sees the GT only
        extra = np.array([[50.0, 50.0], xy[0] + [0.0, 3.0]])
        dets.append(Detections(np.vstack([xy, extra]), np.r_[np.full(len(xy), 0.95), 0.5, 0.94]))
    res = evaluate_dataset(dataset, _by_order(dets), planner=planner)
    assert [len(d) for d in received] == [2 * (n - 1) for n in N_ROWS]
    assert res.coverage_per_image == {"img0": 1.0, "img1": 0.0, "img2": 1.0}
    assert res.coverage == pytest.approx(2 / 3)
    assert list(res.plan_failures) == ["img1"]
    assert res.plan_incomplete == {"img2": "lane 9: a note"}
    assert res.to_json()["coverage"] == pytest.approx(2 / 3)
    # the plan's own waypoints against the labels, and the lanes it drives: img1 planned nothing
    out = res.to_json()
    assert out["plan_waypoint_f1_per_image"]["img0"] == {"4": 1.0, "8": 1.0}
    assert out["plan_waypoint_f1_per_image"]["img1"] == {"4": 0.0, "8": 0.0}
    assert out["plan_waypoint_f1"]["8"] == pytest.approx(2 / 3)
    assert out["lanes_driven_per_image"]["img1"][0] == 0
    n_lanes = [n - 1 for n in N_ROWS]
    assert out["lanes_driven"] == pytest.approx((n_lanes[0] + n_lanes[2]) / sum(n_lanes))
    res.lanes_driven["img0"] = (n_lanes[0] + 5, n_lanes[0])  # lanes the labels do not hold count for none
    assert res.lanes_driven_share() == pytest.approx((n_lanes[0] + n_lanes[2]) / sum(n_lanes))


def test_placement_conversion_when_model_and_annotation_differ(dataset, monkeypatch):
    calls = []

    def fake_convert(xy, mask, src, dst, row_spacing_px=None):
        calls.append((src, dst))
        assert row_spacing_px == pytest.approx(15.0, rel=0.1)  # measured on the mask
        return xy - [2.5, 0.0]

    monkeypatch.setattr(evaluate, "convert_placement", fake_convert)
    dets = [Detections(_field(n)[1] + [2.5, 0.0], np.full(2 * (n - 1), 0.95)) for n in N_ROWS]
    res = evaluate_dataset(dataset, _by_order(dets), model_placement="paper")
    assert calls == [("paper", "followup")] * 3
    assert res.converted and res.ap.ap[2] == 1.0
    dets = [Detections(_field(n)[1], np.full(2 * (n - 1), 0.95)) for n in N_ROWS]
    res = evaluate_dataset(dataset, _by_order(dets), model_placement="paper", placement="paper")
    assert not res.converted and len(calls) == 3


def test_bad_inputs_are_input_errors(dataset, tmp_path):
    with pytest.raises(InputError):
        evaluate_dataset(dataset, None, placement="deeper")
    with pytest.raises(InputError):
        evaluate_dataset(tmp_path / "nowhere", None)
    with pytest.raises(InputError):
        evaluate_dataset(dataset, None, annotation="missing.csv")


runner = CliRunner()


def test_cli_gt_as_prediction_writes_the_json(dataset, tmp_path):
    out = tmp_path / "out" / "ev.json"
    out.parent.mkdir()
    args = ["evaluate", str(dataset), "--gt-as-prediction", "--no-plan", "--json", str(out)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "AP (paper)" in res.output and "ground truth as prediction" in res.output
    data = json.loads(out.read_text())
    assert data["n_images"] == 3 and data["ap"]["8"] == 1.0 and data["coverage"] is None
    assert isinstance(data["seconds_per_image"], float)
    # the JSON exists: refused without --overwrite, one line, nothing changed
    res = runner.invoke(app, args)
    assert res.exit_code == 2 and "exists" in res.output
    assert len(res.output.strip().splitlines()) == 1
    res = runner.invoke(app, args + ["--overwrite", "--quiet", "--limit", "1"])
    assert res.exit_code == 0 and json.loads(out.read_text())["n_images"] == 1


def test_cli_json_says_what_was_measured_and_warns_of_inverted_masks(dataset, tmp_path):
    """The JSON names the dataset, the model (path and SHA-256), the gap bridging and
    deepway's version; a dataset whose masks are drawn rows white gets a warning, with -q."""
    import hashlib

    from deepway_gis import __version__
    from deepway_gis.detect.onnx import default_model_path

    out = tmp_path / "ev.json"
    res = runner.invoke(app, ["evaluate", str(dataset), "--no-plan", "--json", str(out), "-q", "--limit", "1"])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    model = default_model_path()
    assert data["dataset"] == str(dataset.resolve()) and data["model"] == str(model.resolve())
    assert data["model_sha256"] == hashlib.sha256(model.read_bytes()).hexdigest()
    assert data["deepway_version"] == __version__ and data["max_gap_spacings"] > 0
    assert data["masks_look_inverted"] == [] and "inverted" not in res.output
    inv = tmp_path / "inv"
    inv.mkdir()
    mask, xy, cls = _field(5)
    write_field_png(inv / "img0.png", ~mask)
    write_waypoints_csv(inv / "waypoints.csv", [("img0", xy, cls)])
    res = runner.invoke(app, ["evaluate", str(inv), "--gt-as-prediction", "--no-plan", "-q"])
    assert res.exit_code == 0 and "1 of 1 masks look inverted" in res.output and "img0" in res.output


def test_cli_errors_are_one_line(dataset, tmp_path):
    for args in (
        ["evaluate", str(tmp_path / "nowhere"), "--gt-as-prediction", "--no-plan"],
        ["evaluate", str(dataset), "--gt-as-prediction", "--no-plan", "--placement", "deeper"],
        ["evaluate", str(dataset), "--gt-as-prediction", "--no-plan", "--annotation", "missing.csv"],
        ["evaluate", str(dataset), "--no-plan", "--model", str(tmp_path / "missing.onnx")],
    ):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, res.output
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("deepway: error:"), res.output


def test_cli_with_a_model_uses_raw_detections_and_reports_the_placement(dataset, tmp_path, monkeypatch):
    import deepway_gis.detect.onnx as detect

    calls = []

    class FakeDetector:
        placement = "followup"
        conf_threshold = 0.9
        suppression_px = None  # not in its metadata: the paper's d_c
        target_spacing_px = 15.0  # the fields' own: --scale auto detects them about as they are

        def __init__(self, model_path=None):
            calls.append(model_path)

        def detect(self, mask, conf_threshold, suppression_px):
            calls.append((conf_threshold, suppression_px))
            n_rows = int(np.sum(mask[50, 1:] & ~mask[50, :-1]))
            xy = _field(n_rows)[1]
            return Detections(xy, np.full(len(xy), 0.95))

    monkeypatch.setattr(detect, "Detector", FakeDetector)
    out = tmp_path / "ev.json"
    res = runner.invoke(app, ["evaluate", str(dataset), "--model", "m.onnx", "--no-plan", "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert calls[0].name == "m.onnx" and calls[1:] == [(0.1, 0.0)] * 3
    assert "model followup (same as the annotation's)" in " ".join(res.output.split())
    data = json.loads(out.read_text())
    assert data["ap"]["2"] == 1.0 and data["model_placement"] == "followup" and not data["converted"]
    assert data["scale"] == "auto"


def _gt_detector(seen):
    """A detector that returns the ground truth of the image it gets, in that mask's px."""
    def detect(mask):
        seen.append(mask.shape)
        y = mask.shape[0] // 2
        n_rows = int(np.sum(mask[y, 1:] & ~mask[y, :-1]))
        xy = _field(n_rows)[1] * np.array([mask.shape[1], mask.shape[0]]) / 100
        return Detections(xy, np.full(len(xy), 0.95))
    return detect


def test_resample_scales_masks_and_labels_and_scores_in_dataset_px(dataset):
    from deepway_gis.learn.evaluate import resample_dataset_mask

    seen = []
    for f in (0.5, 2.0, 3.0):
        res = evaluate_dataset(dataset, _gt_detector(seen), resample=f)
        assert seen[-1] == (round(100 * f), round(100 * f))
        assert res.ap.ap[2] == 1.0 and res.resample == f  # scored in the dataset's px
        assert all(v == pytest.approx(15.0 * f, rel=0.1) for v in res.spacing_px.values())
        assert res.to_json()["spacing_dataset_px_per_image"]["img0"] == pytest.approx(15.0, rel=0.1)
    # a scaler brings every mask to its target spacing; detections come back to dataset px
    res = evaluate_dataset(dataset, _gt_detector(seen), resample=3.0, scaler=lambda s: 15.0 / s)
    assert seen[-1][0] == pytest.approx(100, abs=12) and res.ap.ap[2] == 1.0
    assert res.factor["img0"] == pytest.approx(1 / 3, rel=0.1)
    coarse, fxy = resample_dataset_mask(_field(6)[0], 0.5)  # area then 0.5: 3 px rows stay
    assert coarse.shape == (50, 50) and list(fxy) == [0.5, 0.5]
    assert int(np.sum(coarse[25, 1:] & ~coarse[25, :-1])) == 6
    with pytest.raises(InputError):
        evaluate_dataset(dataset, None, resample=0.0)


def test_the_vehicle_planner_measures_against_the_source_mask_as_deepway_plan(dataset, tmp_path, monkeypatch):
    # deepway evaluate's vehicle planner gets the fine rows deepway plan builds from the raster
    # (pipeline.vehicle_fine_rows): the source mask's px covered on the drivable sub-cells at
    # the same ratio, not the net px mask's
    import rasterio
    from rasterio.transform import from_origin

    from deepway_gis.config import DEFAULT
    from deepway_gis.field.raster import open_field
    from deepway_gis.pipeline import vehicle_fine_rows
    from deepway_gis.rows.scale import resample_mask
    from deepway_gis.vehicle import coverage

    seen = []
    plan_field_path = coverage.plan_field_path

    def spy(mask, det, config, m_per_px, valid=None, spacing_px=None, fine_rows=None, clear=None):
        seen.append((mask, m_per_px, fine_rows, clear))
        return plan_field_path(mask, det, config, m_per_px, valid, spacing_px, fine_rows, clear)

    monkeypatch.setattr(coverage, "plan_field_path", spy)
    config = DEFAULT.with_(planner="vehicle")
    res = evaluate_dataset(dataset, None, planner=evaluate.pipeline_planner(config), config=config,
                           scaler=lambda spacing: 0.8)
    assert len(seen) == 3 and res.coverage > 0.9
    for i, (mask, m_per_px, fine, clear) in enumerate(seen):
        source = _field(N_ROWS[i])[0]
        np.testing.assert_array_equal(mask, resample_mask(source, 0.8))
        assert m_per_px == pytest.approx(0.243 / 0.8)
        tif = tmp_path / f"img{i}.tif"
        with rasterio.open(tif, "w", driver="GTiff", width=100, height=100, count=1, dtype="uint8",
                           crs="EPSG:32632", transform=from_origin(5e5, 5e6, 0.243, 0.243)) as ds:
            ds.write(source.astype(np.uint8)[None])
        want = vehicle_fine_rows(open_field(tif), None, 1.25, mask, mask, m_per_px)
        assert fine is not None and fine.factor == want.factor
        # and the source rows themselves, which a straight lane is checked against exactly
        assert clear is not None and clear.ratio == pytest.approx(1.25)
        np.testing.assert_array_equal(clear.src, source)
        np.testing.assert_array_equal(fine.rows, want.rows)
        assert (fine.valid is None) == (want.valid is None)
        if want.valid is not None:
            np.testing.assert_array_equal(fine.valid, want.valid)
    # the grid planner needs none
    seen.clear()
    evaluate_dataset(dataset, None, planner=evaluate.pipeline_planner(DEFAULT), limit=1)
    assert seen == []


def test_cli_planner_option(dataset, tmp_path):
    out = tmp_path / "ev.json"
    res = runner.invoke(app, ["evaluate", str(dataset), "--gt-as-prediction", "--planner", "vehicle", "--quiet",
                              "--json", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    assert data["planner"] == "vehicle" and data["coverage"] > 0.9
    res = runner.invoke(app, ["evaluate", str(dataset), "--gt-as-prediction", "--planner", "dubins"])
    assert res.exit_code == 2 and "--planner must be grid or vehicle" in res.output
    assert len(res.output.strip().splitlines()) == 1
