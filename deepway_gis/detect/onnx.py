"""Stage ``detect``: the ONNX waypoint network, the paper's decode equation, suppression.

Frames: the detector takes a mask in ``net px`` and returns ``Detections`` in continuous net
px coordinates (x = column, y = row; the centre of pixel (i, j) is at (i + 0.5, j + 0.5)).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import Config, resolve_thresholds
from ..types import Detections
from .decode import decode, suppress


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


def model_file(model_path=None):
    """The model file to load (``model_path`` or ``default_model_path``); ModelError when it
    is not a file, so a run can refuse a missing --model before any work."""
    from pathlib import Path

    from ..errors import ModelError

    path = Path(model_path) if model_path else default_model_path()
    if path.is_dir():
        raise ModelError(f"model {path} is a folder; name the .onnx file")
    if not path.is_file():
        raise ModelError(f"model {path} not found (train one with `deepway train`, or set DEEPWAY_MODEL)")
    return path


# Margin (px) around the occupied bounding box that the network sees (``Detector.raw``): more
# than its receptive field reaches from the rows into empty ground.
CROP_MARGIN_PX = 128


class Detector:
    """The ONNX waypoint network. ``detect`` takes a bool mask in net px (True = row).

    The model's metadata (written by ``deepway train``) gives k, the input convention, the
    waypoint placement it was trained on and the row spacing range (px) it saw in training.
    """

    def __init__(self, model_path=None, threads: int | None = None):
        from ..errors import ModelError

        path = model_file(model_path)
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads or min(2, _cpu_count())
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        # no busy-waiting of the pool's threads after a run: the grid planner's background
        # work (``plan.astar.prepare_path``) and the main thread use the cores then (spinning,
        # the planning stage of a satellite field took 0.097 s against 0.079, same detect)
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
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
        # t_c and d_c the model was shipped with (None: not recorded); ``thresholds`` applies the rule
        self.conf_threshold = _float_or_none(self.metadata.get("deepway.conf_threshold"))
        self.suppression_px = _float_or_none(self.metadata.get("deepway.suppression_px"))
        # the row spacing (net px) at which the model is most accurate (measured when it was
        # shipped, README "Model card"); None: rows.scale.target_spacing_px falls back on config
        target = self.metadata.get("deepway.target_spacing_px")
        self.target_spacing_px = float(target) if target else None
        self.input_name = self.session.get_inputs()[0].name

    def raw(self, mask: np.ndarray, crop_margin: int = CROP_MARGIN_PX) -> np.ndarray:
        """The network's output (3, ceil(H/k), ceil(W/k)) = [P, dx, dy] for a (H, W) mask.

        The network sees the occupied bounding box plus ``crop_margin`` px (its offsets
        multiples of 16, so the output cells stay aligned); the cells outside are P = 0. On
        the satellite set that is 61 % of the pixels, and AP@2..8 is unchanged to 1e-4 with a
        128 px margin (64 px: within 3e-4); 0 runs the whole mask."""
        h, w = mask.shape
        if crop_margin > 0:
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            if len(rows):
                r0, c0 = max(0, (rows[0] - crop_margin) // 16 * 16), max(0, (cols[0] - crop_margin) // 16 * 16)
                r1, c1 = min(h, rows[-1] + 1 + crop_margin), min(w, cols[-1] + 1 + crop_margin)
                if (r1 - r0) * (c1 - c0) < 0.9 * h * w:
                    sub = self._raw(mask[r0:r1, c0:c1])
                    out = np.zeros((3, -(-h // self.k), -(-w // self.k)), np.float32)
                    y0, x0 = r0 // self.k, c0 // self.k
                    out[:, y0 : y0 + sub.shape[1], x0 : x0 + sub.shape[2]] = sub
                    return out
        return self._raw(mask)

    def _raw(self, mask: np.ndarray) -> np.ndarray:
        """The network run on the whole (H, W) mask, padded to multiples of 16."""
        h, w = mask.shape
        ph, pw = -(-h // 16) * 16, -(-w // 16) * 16
        x = np.zeros((1, 1, ph, pw), np.float32)
        x[0, 0, :h, :w] = mask
        out = self.session.run(None, {self.input_name: x})[0][0]
        return out[:, : -(-h // self.k), : -(-w // self.k)]

    def thresholds(self, config: Config) -> Config:
        """``config`` with t_c and d_c resolved (``config.resolve_thresholds``) for this model."""
        return resolve_thresholds(config, self.conf_threshold, self.suppression_px)

    def detect(self, mask: np.ndarray, conf_threshold: float, suppression_px: float) -> Detections:
        """Waypoints of a mask (net px): decode above ``conf_threshold``, then suppression."""
        return suppress(decode(self.raw(mask), self.k, conf_threshold), suppression_px)


def _float_or_none(value: str | None) -> float | None:
    return None if value is None else float(value)


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


_DETECTORS: dict = {}


def get_detector(model_path=None, threads: int | None = None):
    """One loaded ONNX session per model file and process (batch workers reuse it).
    threads: its intra-op threads when it is loaded (default: ``Detector``'s)."""
    path = Path(model_path or default_model_path())
    try:  # the file itself, as it is now: a path replaced by another model, or relative to another folder,
        st = path.stat()  # was served the session of the first (a QA review)
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    except OSError:
        key = (str(path), None, None)  # Detector says what is wrong with it
    if key not in _DETECTORS:
        _DETECTORS[key] = Detector(model_path, threads)
    return _DETECTORS[key]
