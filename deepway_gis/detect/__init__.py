"""Stage ``detect``: waypoints from a net px mask.

``onnx``: the shipped network (``Detector``), its metadata and the t_c / d_c it was shipped
with; ``decode``: the paper's decoding and distance suppression; ``tiles``: masks of any size in
overlapping tiles, merged across seams. Any object with the ``WaypointDetector`` shape can
stand in for the ONNX one (tests, other models).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..config import Config
from ..types import Detections


class WaypointDetector(Protocol):
    """What the pipeline needs of a detector: waypoints of a bool net px mask above t_c after
    suppression at d_c, and its training row-spacing range and thresholds."""

    row_spacing_range: tuple[float, float]

    def thresholds(self, config: Config) -> Config: ...

    def detect(self, mask: np.ndarray, conf_threshold: float, suppression_px: float) -> Detections: ...
