"""The PyTorch network (skipped when torch, an optional extra, is absent)."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from deepway_gis.learn.network import DeepWayNet, count_parameters, deepway_loss, encode_targets  # noqa: E402


def test_parameter_count_under_paper_budget():
    assert count_parameters(DeepWayNet()) < 60_000


@pytest.mark.parametrize("h,w", [(128, 128), (96, 160)])
def test_output_is_u_by_u_by_3_for_k_u_input(h, w):
    out = DeepWayNet().eval()(torch.zeros(1, 1, h, w))
    assert out.shape == (1, 3, h // 8, w // 8)
    assert float(out[:, 0].min()) >= 0 and float(out[:, 0].max()) <= 1
    assert float(out[:, 1:].abs().max()) <= 1


def test_targets_invert_the_decode_equation():
    from deepway_gis.detect.decode import decode

    xy = np.array([[13.3, 40.9], [100.0, 7.25]])
    t = encode_targets(xy, 128, 128, 8)
    det = decode(t, 8, 0.5)
    got = det.xy[np.lexsort((det.xy[:, 1], det.xy[:, 0]))]
    np.testing.assert_allclose(got, xy[np.lexsort((xy[:, 1], xy[:, 0]))], atol=1e-5)


def test_loss_weights_waypoint_cells():
    target = torch.zeros(1, 3, 4, 4)
    target[0, 0, 1, 1] = 1.0
    pred = torch.zeros(1, 3, 4, 4)
    # the waypoint cell: 0.7 * (1 - 0)^2; the others contribute nothing
    assert float(deepway_loss(pred, target)) == pytest.approx(0.7)
    pred[0, 0, 2, 2] = 0.5  # a false confidence in an empty cell: 0.3 * 0.25
    assert float(deepway_loss(pred, target)) == pytest.approx(0.7 + 0.075)


@pytest.mark.slow
def test_onnx_export_matches_torch(tmp_path):
    pytest.importorskip("onnx")
    import onnxruntime as ort

    from deepway_gis.learn.train import export_onnx

    model = DeepWayNet().eval()
    path = tmp_path / "m.onnx"
    export_onnx(model, path, {"deepway.k": "8"})
    x = (np.random.default_rng(0).random((1, 1, 96, 128)) > 0.8).astype(np.float32)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"mask": x})[0]
    with torch.no_grad():
        want = model(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(got, want, atol=1e-4)
    assert sess.get_modelmeta().custom_metadata_map["deepway.k"] == "8"


def test_onnx_weights_load_back_for_fine_tuning(tmp_path):
    """The shipped model's folded weights go back into the network: in eval mode, and in train
    mode with the normalisation frozen, it computes what the ONNX model computes."""
    import onnxruntime as ort

    from deepway_gis.detect.onnx import default_model_path
    from deepway_gis.learn.train import freeze_batchnorm, load_onnx_weights

    model = DeepWayNet()
    load_onnx_weights(model, default_model_path())
    model.train()
    freeze_batchnorm(model)
    rng = np.random.default_rng(0)
    x = (rng.random((1, 1, 96, 128)) < 0.3).astype(np.float32)
    with torch.no_grad():
        got = model(torch.from_numpy(x)).numpy()
    want = ort.InferenceSession(str(default_model_path())).run(None, {"mask": x})[0]
    assert np.abs(got - want).max() < 1e-4
    assert model.training and not model.stem[1].training


def test_a_fine_tuned_model_inherits_its_thresholds_and_target_spacing(tmp_path):
    from deepway_gis.detect.onnx import default_model_path
    from deepway_gis.learn.train import _inherited

    got = _inherited(str(default_model_path()))
    assert got["deepway.conf_threshold"] and got["deepway.target_spacing_px"]
    assert _inherited(None) == {} and _inherited("run6") == {} and _inherited(str(tmp_path / "no.onnx")) == {}


def test_train_checks_its_options_and_output_before_any_work(tmp_path, monkeypatch):
    """--out replaced an existing model (the shipped one from the repository root) without a
    word, a missing folder failed after the whole run, and bad numbers were tracebacks."""
    from typer.testing import CliRunner

    import deepway_gis.learn.train as train_mod
    from deepway_gis.cli.app import app

    monkeypatch.setattr(train_mod, "CACHE", tmp_path / "cache")
    data = tmp_path / "data"
    data.mkdir()
    model = tmp_path / "m.onnx"
    model.write_bytes(b"a model")

    def run(*args):
        res = CliRunner().invoke(app, ["train", str(data), *map(str, args)])
        assert res.exit_code == 2, res.output
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr
        return res.stderr

    assert "exists; pass --overwrite" in run("--out", model)
    assert "does not exist" in run("--out", tmp_path / "nodir" / "m.onnx")
    assert "training data folder" in run("--out", data / "m.onnx")
    assert "--batch must be at least 1" in run("--out", tmp_path / "n.onnx", "--batch", "0")
    assert "--lr must be a positive number" in run("--out", tmp_path / "n.onnx", "--lr", "nan")
    assert "no such model file" in run("--out", tmp_path / "n.onnx", "--init", tmp_path / "none.onnx")
    (tmp_path / "cache" / "r").mkdir(parents=True)
    (tmp_path / "cache" / "r" / "last.pt").write_bytes(b"")
    assert "--resume to continue it" in run("--out", tmp_path / "n.onnx", "--run", "r")
    assert model.read_bytes() == b"a model"
