"""Stage ``detect``: the ONNX waypoint network, the paper's decode equation, suppression.

Frames: the detector takes a mask in ``net px`` and returns ``Detections`` in continuous net
px coordinates (x = column, y = row; the centre of pixel (i, j) is at (i + 0.5, j + 0.5)).
"""

from __future__ import annotations

import numpy as np

from .types import Detections


def decode(output: np.ndarray, k: int, conf_threshold: float) -> Detections:
    """Turn a network output (3, U_h, U_w) = [P, dx, dy] into waypoints.

    Paper eq. 1: y_O = k (y_U + (Delta + 1) / 2), with y_U the integer cell index and
    Delta in [-1, 1]: Delta = -1 is the cell's left/top edge, +1 its right/bottom edge.
    Cells with P > conf_threshold are kept.
    """
    prob, dx, dy = output[0], output[1], output[2]
    rows, cols = np.nonzero(prob > conf_threshold)
    x = k * (cols + (dx[rows, cols] + 1.0) / 2.0)
    y = k * (rows + (dy[rows, cols] + 1.0) / 2.0)
    return Detections(np.stack([x, y], axis=1).astype(float), prob[rows, cols].astype(float))


def suppress(det: Detections, min_dist: float) -> Detections:
    """Greedy suppression: keep the most confident point of every group closer than min_dist.

    (Paper, "Waypoint estimation": couples closer than d_c are reduced to the one with the
    highest P(u).) Vectorised per kept point with a KD-tree-free sweep over a confidence-sorted
    array; O(N * kept), fine for the few thousand detections of a field.
    """
    n = len(det)
    if n == 0 or min_dist <= 0:
        return det
    order = np.argsort(-det.conf, kind="stable")
    xy = det.xy[order]
    alive = np.ones(n, bool)
    keep = []
    d2 = min_dist * min_dist
    for i in range(n):
        if not alive[i]:
            continue
        keep.append(i)
        dist2 = np.sum((xy[i + 1 :] - xy[i]) ** 2, axis=1)
        alive[i + 1 :] &= dist2 >= d2
    idx = order[np.asarray(keep, int)]
    return Detections(det.xy[idx], det.conf[idx])


def default_model_path():
    """The shipped model (``models/deepway.onnx``, installed as ``deepway_gis.models``), or
    the file named by the DEEPWAY_MODEL environment variable."""
    import os
    from importlib import resources
    from pathlib import Path

    env = os.environ.get("DEEPWAY_MODEL")
    if env:
        return Path(env)
    return Path(str(resources.files("deepway_gis.models") / "deepway.onnx"))


class Detector:
    """The ONNX waypoint network. ``detect`` takes a bool mask in net px (True = row).

    The model's metadata (written by ``deepway train``) gives k, the input convention, the
    waypoint placement it was trained on and the row spacing range (px) it saw in training.
    """

    def __init__(self, model_path=None, threads: int | None = None):
        from pathlib import Path

        from .errors import ModelError

        path = Path(model_path) if model_path else default_model_path()
        if not path.is_file():
            raise ModelError(f"model {path} not found (train one with `deepway train`, or set DEEPWAY_MODEL)")
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads or min(2, _cpu_count())
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own untyped errors
            raise ModelError(f"cannot load model {path}: {exc}") from None
        self.path = path
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        if "deepway.k" not in self.metadata:
            raise ModelError(f"model {path} has no deepway metadata (not made by `deepway train`)")
        self.k = int(self.metadata["deepway.k"])
        self.placement = self.metadata.get("deepway.placement", "followup")
        self.row_spacing_px = float(self.metadata.get("deepway.row_spacing_px_median", "nan"))
        self.row_spacing_range = (  # the 5th and 95th percentiles of the training fields' spacing
            float(self.metadata.get("deepway.row_spacing_px_min", self.row_spacing_px)),
            float(self.metadata.get("deepway.row_spacing_px_max", self.row_spacing_px)),
        )
        # the row spacing (net px) at which the model is most accurate (measured when it was
        # shipped, README "Model card"); None: pipeline.target_spacing_px falls back on config
        target = self.metadata.get("deepway.target_spacing_px")
        self.target_spacing_px = float(target) if target else None
        from .config import PAPER_CONF_THRESHOLD

        self.conf_threshold = float(self.metadata.get("deepway.conf_threshold", PAPER_CONF_THRESHOLD))
        self.input_name = self.session.get_inputs()[0].name

    def raw(self, mask: np.ndarray) -> np.ndarray:
        """The network's output (3, ceil(H/k), ceil(W/k)) = [P, dx, dy] for a (H, W) mask."""
        h, w = mask.shape
        ph, pw = -(-h // 16) * 16, -(-w // 16) * 16
        x = np.zeros((1, 1, ph, pw), np.float32)
        x[0, 0, :h, :w] = mask
        out = self.session.run(None, {self.input_name: x})[0][0]
        return out[:, : -(-h // self.k), : -(-w // self.k)]

    def detect(self, mask: np.ndarray, conf_threshold: float = 0.9, suppression_px: float = 8.0) -> Detections:
        """Waypoints of a mask (net px): decode above ``conf_threshold``, then suppression."""
        return suppress(decode(self.raw(mask), self.k, conf_threshold), suppression_px)


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
