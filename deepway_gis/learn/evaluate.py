"""Evaluate a detector (and a planner) on a dataset in the public format: AP and CS.

A dataset is a folder of ``imgN.png`` masks and a waypoint CSV (``deepway_gis.learn.dataset``). The
masks are the network's input as they are (800 x 800 in the public sets), so every point here
is in ``net px`` = the PNG's continuous pixel coordinates (x = column, y = row, pixel centre
at index + 0.5).

Waypoint placement. The two public annotations of the satellite masks place waypoints
differently (the DeepWay paper's sit deeper inside the field than the follow-up paper's), and
a model learns the placement of its training data. When the model's placement (its ONNX
metadata) differs from the annotation's, the detections are converted to the annotation's
placement (``deepway_gis.learn.placement.convert_placement``) before matching, so AP measures
detection, not the convention. The annotation's placement is "paper" for a file named like
``waypoints_deepway_paper.csv`` and "followup" otherwise, unless given.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import DEFAULT, PAPER_CONF_THRESHOLD, PUBLIC_SET_M_PER_PX, Config, resolve_thresholds
from .dataset import DEFAULT_ANNOTATION, image_names, read_dataset
from ..detect.decode import suppress
from ..errors import DeepwayError, InputError
from .metrics import APAccumulator, APResult, coverage_score, rows_between_lanes
from .placement import convert_placement
from ..rows.spacing import estimate_row_spacing
from .synth import PLACEMENTS
from ..types import Detections, PlannedPath

RAW_CONF = 0.1  # detections are taken above the lowest t_c of the AP curve (paper)

Detector = Callable[[np.ndarray], Detections]
Planner = Callable[[np.ndarray, Detections], PlannedPath]


def annotation_placement(annotation: str | Path | None) -> str:
    """The placement convention of an annotation file, from its name (see module docstring)."""
    stem = Path(annotation or DEFAULT_ANNOTATION).stem.lower()
    return "paper" if "deepway_paper" in stem or stem.endswith("_paper") else "followup"


def ground_truth_as_prediction(gt_xy: np.ndarray) -> Detections:
    """The ground truth as detections with confidence 1.0 (the evaluator's sanity check:
    every AP must then be 1.0). gt_xy (G, 2) net px."""
    gt_xy = np.asarray(gt_xy, float).reshape(-1, 2)
    return Detections(gt_xy.copy(), np.ones(len(gt_xy)))


@dataclass(frozen=True)
class EvalResult:
    """What ``evaluate_dataset`` measured.

    ap: AP at every r_c, with the precision/recall curves (``metrics.APResult``).
    coverage: mean CS over the images (None without a planner); coverage_lenient the same
    with the original DeepWay code's rule; coverage_per_image by image name.
    seconds_per_image: mean wall time of the pipeline per image (detect + placement
    conversion + plan), and its median; stage_seconds, stage_seconds_median: mean and median
    seconds per image of every stage, including reading the PNG and computing the metrics;
    stage_seconds_max: the slowest image's seconds of every stage.
    model_placement: the detector's placement (None for ground truth as prediction);
    annotation_placement: the annotation's; converted: whether detections were converted.
    plan_failures: images whose planning raised a deepway error (CS 0 for them);
    plan_incomplete: images planned with lanes left out, with the planner's first note.
    """

    n_images: int
    ap: APResult
    coverage: float | None
    coverage_lenient: float | None
    seconds_per_image: float
    seconds_per_image_median: float
    stage_seconds: dict[str, float]
    stage_seconds_median: dict[str, float]
    annotation: str
    annotation_placement: str
    model_placement: str | None
    converted: bool
    detector: str
    coverage_per_image: dict[str, float] = field(default_factory=dict)
    plan_failures: dict[str, str] = field(default_factory=dict)
    plan_incomplete: dict[str, str] = field(default_factory=dict)
    conf_threshold: float = PAPER_CONF_THRESHOLD
    stage_seconds_max: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        """The issue's summary keys (n_images, ap, coverage, seconds_per_image) plus details."""
        ap = self.ap
        tc = self.conf_threshold
        worst = sorted(self.coverage_per_image.items(), key=lambda kv: kv[1])[:5]
        return {
            "n_images": self.n_images,
            "ap": {_key(r): v for r, v in ap.ap.items()},
            "coverage": self.coverage,
            "seconds_per_image": self.seconds_per_image,
            "ap_voc": {_key(r): v for r, v in ap.ap_voc.items()},
            "thresholds": list(ap.thresholds),
            "precision": {_key(r): ap.precision[i].tolist() for i, r in enumerate(ap.radii)},
            "recall": {_key(r): ap.recall[i].tolist() for i, r in enumerate(ap.radii)},
            "tc": tc,
            "recall_at_tc": {_key(r): ap.at(r, tc)[1] for r in ap.radii},
            "coverage_lenient": self.coverage_lenient,
            "coverage_worst": dict(worst),
            "coverage_per_image": self.coverage_per_image,
            "plan_failures": self.plan_failures,
            "plan_incomplete": self.plan_incomplete,
            "seconds_per_image_median": self.seconds_per_image_median,
            "stage_seconds": self.stage_seconds,
            "stage_seconds_median": self.stage_seconds_median,
            "stage_seconds_max": self.stage_seconds_max,
            "annotation": self.annotation,
            "annotation_placement": self.annotation_placement,
            "model_placement": self.model_placement,
            "converted": self.converted,
            "detector": self.detector,
        }


def _key(r: float) -> str:
    return str(int(r)) if float(r).is_integer() else str(r)


def count_images(directory: Path | str, limit: int | None = None) -> int:
    """How many images ``evaluate_dataset`` will read (for a progress bar)."""
    n = len(image_names(directory))
    return n if limit is None else min(n, limit)


def evaluate_dataset(
    directory: Path | str,
    detector: Detector | None,
    annotation: str | Path | None = None,
    placement: str | None = None,
    planner: Planner | None = None,
    limit: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    model_placement: str | None = None,
    config: Config = DEFAULT,
    model_thresholds: tuple[float | None, float | None] = (None, None),
) -> EvalResult:
    """AP (and, with a planner, CS) of a detector on a dataset folder.

    detector: mask (H, W) bool -> raw Detections in net px (conf above 0.1, before
    suppression); None evaluates the ground truth as prediction. annotation: CSV name in the
    folder or a path (default waypoints.csv); placement: the annotation's convention
    ("paper" / "followup"), default from its name; model_placement: the detector's (e.g.
    ``Detector.metadata["placement"]``). planner: mask, Detections -> PlannedPath, called with
    the detections above t_c = ``config.conf_threshold`` after suppression at d_c; CS is
    scored against the rows of the ground truth. progress(done, total) after each image.
    model_thresholds: the model's own (t_c, d_c) from its metadata (``Detector.conf_threshold``,
    ``Detector.suppression_px``); t_c and d_c follow ``config.resolve_thresholds``.
    """
    config = resolve_thresholds(config, *model_thresholds)
    ann_placement = placement or annotation_placement(annotation)
    if ann_placement not in PLACEMENTS:
        raise InputError(f"placement must be one of {', '.join(PLACEMENTS)}, not {ann_placement!r}")
    if model_placement is not None and model_placement not in PLACEMENTS:
        raise InputError(f"the model's placement {model_placement!r} is not one of {', '.join(PLACEMENTS)}")
    tc = config.conf_threshold
    convert = detector is not None and model_placement is not None and model_placement != ann_placement
    total = count_images(directory, limit)
    acc = APAccumulator(suppression_px=config.suppression_px)
    stages: dict[str, list[float]] = {k: [] for k in ("read", "detect", "placement", "plan", "metrics")}
    cs, cs_lenient, failures, incomplete = {}, {}, {}, {}
    n = 0
    t = time.perf_counter()
    for rec in read_dataset(directory, None if annotation is None else str(annotation), limit):
        for times in stages.values():
            times.append(0.0)
        t = _lap(stages, "read", t)
        det = ground_truth_as_prediction(rec.xy) if detector is None else detector(rec.mask)
        t = _lap(stages, "detect", t)
        if convert and len(det):
            det = _converted(det, rec.mask, model_placement, ann_placement)
            t = _lap(stages, "placement", t)
        path = None
        if planner is not None:
            kept = suppress(_above(det, tc), config.suppression_px)
            try:
                path = planner(rec.mask, kept)
            except DeepwayError as exc:
                failures[rec.name] = str(exc)
            if path is not None and path.left_out:
                incomplete[rec.name] = path.left_out[0]
            t = _lap(stages, "plan", t)
        acc.add(det.xy, det.conf, rec.xy)
        if planner is not None:
            score, lenient = _coverage(rec.mask, path, len(rec.xy))
            cs[rec.name], cs_lenient[rec.name] = score, lenient
        t = _lap(stages, "metrics", t)
        n += 1
        if progress is not None:
            progress(n, total)
    per_image = {k: float(np.mean(v)) if v else 0.0 for k, v in stages.items()}
    pipeline = np.sum([stages[k] for k in ("detect", "placement", "plan")], axis=0)
    return EvalResult(
        n_images=n,
        ap=acc.result(),
        coverage=float(np.mean(list(cs.values()))) if cs else None,
        coverage_lenient=float(np.mean(list(cs_lenient.values()))) if cs_lenient else None,
        seconds_per_image=float(np.mean(pipeline)) if n else 0.0,
        seconds_per_image_median=float(np.median(pipeline)) if n else 0.0,
        stage_seconds=per_image,
        stage_seconds_median={k: float(np.median(v)) if v else 0.0 for k, v in stages.items()},
        annotation=Path(annotation or DEFAULT_ANNOTATION).name,
        annotation_placement=ann_placement,
        model_placement=model_placement,
        converted=convert,
        detector="ground truth" if detector is None else "model",
        coverage_per_image=cs,
        plan_failures=failures,
        plan_incomplete=incomplete,
        conf_threshold=tc,
        stage_seconds_max={k: float(np.max(v)) if v else 0.0 for k, v in stages.items()},
    )


def _lap(stages: dict[str, list[float]], name: str, t0: float) -> float:
    """Add the time since t0 to this image's entry of a stage; returns the time now."""
    t1 = time.perf_counter()
    stages[name][-1] += t1 - t0
    return t1


def _above(det: Detections, threshold: float) -> Detections:
    keep = det.conf > threshold
    return Detections(det.xy[keep], det.conf[keep])


def _converted(det: Detections, mask: np.ndarray, src: str, dst: str) -> Detections:
    """Detections moved from placement src to dst; the row spacing is measured on the mask
    (raw detections hold near-duplicates that would spoil an estimate from the points)."""
    try:
        spacing = estimate_row_spacing(mask).spacing_px
    except InputError:
        spacing = None  # too few rows to measure: convert_placement estimates it from the points
    return Detections(convert_placement(det.xy, mask, src, dst, spacing), det.conf)


def _coverage(mask: np.ndarray, path: PlannedPath | None, n_gt: int) -> tuple[float, float]:
    """(CS, lenient CS) of one image; 0 when planning failed."""
    if path is None:
        return 0.0, 0.0
    res = coverage_score(mask, path.xy, path.waypoints.xy, path.waypoints.group, rows_between_lanes(n_gt))
    return res.score, res.score_lenient


@dataclass(frozen=True)
class ModelDetector:
    """The shipped (or given) ONNX model as ``evaluate_dataset`` uses it: ``detect`` gives raw
    detections (above RAW_CONF, not suppressed: the AP protocol suppresses at d_c itself) on
    each mask, resampled by the ``scale`` rule; placement and thresholds from its metadata."""

    detect: Detector
    placement: str
    thresholds: tuple[float | None, float | None]


SCALES = ("auto", "native", "network")


def model_detector(model_path=None, scale: str = "auto") -> ModelDetector:
    """``ModelDetector`` of an ONNX model. scale: auto (``deepway plan``'s rule), native (the
    masks as they are) or network (each mask resampled to the training median spacing)."""
    from ..detect.onnx import Detector as OnnxDetector

    if scale not in SCALES:
        raise InputError(f"--scale must be one of {', '.join(SCALES)}, got {scale}")
    det = OnnxDetector(model_path=model_path)

    def detect(mask: np.ndarray) -> Detections:
        return det.detect(mask, RAW_CONF, 0.0)

    if scale == "network":
        detect = at_network_scale(detect, det.row_spacing_px)
    elif scale == "auto":
        detect = at_pipeline_scale(detect, det.row_spacing_range)
    return ModelDetector(detect, det.placement, (det.conf_threshold, det.suppression_px))


def pipeline_planner(config: Config = DEFAULT, m_per_px: float = PUBLIC_SET_M_PER_PX) -> Planner:
    """``deepway plan``'s ordering and planning (``pipeline.plan_detections``) on masks of
    ``m_per_px`` metres per px, so the clearance in metres is the one ``deepway plan`` uses."""
    from ..pipeline import plan_detections
    from ..rows.scale import FieldScale

    scale = FieldScale(m_per_px)

    def planner(mask: np.ndarray, det: Detections) -> PlannedPath:
        try:  # measured once, as deepway plan does, and passed to the ordering
            spacing = estimate_row_spacing(mask).spacing_px
        except InputError:
            spacing = None
        return plan_detections(mask, det, config, scale, spacing)

    return planner


def at_network_scale(detect: Callable[[np.ndarray], Detections], target_px: float,
                     max_factor: float = 3.0) -> Callable[[np.ndarray], Detections]:
    """Wrap a detector so it sees each mask resampled so the row spacing
    (``scale.estimate_row_spacing``) is ``target_px`` (e.g. the model's training median; an
    experiment beside ``deepway plan``'s rule, ``at_pipeline_scale``)."""
    return rescaled(detect, lambda spacing: target_px, max_factor)


def at_pipeline_scale(detect: Callable[[np.ndarray], Detections], spacing_range: tuple[float, float],
                      max_factor: float = 3.0) -> Callable[[np.ndarray], Detections]:
    """Wrap a detector with ``deepway plan``'s rule (``pipeline.choose_scale``): a mask whose
    row spacing lies in the model's training range (``Detector.row_spacing_range``) is used as
    it is; another is resampled so its spacing lands on the nearer end of the range."""
    from ..rows.scale import target_spacing_px

    return rescaled(detect, lambda spacing: target_spacing_px(spacing, spacing_range), max_factor)


def rescaled(detect: Callable[[np.ndarray], Detections], target: Callable[[float], float],
             max_factor: float = 3.0) -> Callable[[np.ndarray], Detections]:
    """Wrap a detector so it sees each mask resampled from its row spacing s
    (``scale.estimate_row_spacing``, px) to ``target(s)`` px. Detections come back in the
    mask's own px (continuous: src = net / factor). The factor is kept within
    [1 / max_factor, max_factor]; a mask whose spacing cannot be measured is used as it is."""
    from ..rows.scale import resample_mask

    def scaled(mask: np.ndarray) -> Detections:
        try:
            spacing = estimate_row_spacing(mask).spacing_px
        except InputError:
            return detect(mask)
        factor = float(np.clip(target(spacing) / spacing, 1 / max_factor, max_factor))
        if abs(factor - 1) < 0.02:
            return detect(mask)
        det = detect(resample_mask(mask, factor))
        return Detections(det.xy / factor, det.conf)

    return scaled
