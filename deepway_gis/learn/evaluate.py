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

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from ..config import DEFAULT, PAPER_CONF_THRESHOLD, PUBLIC_SET_M_PER_PX, Config, resolve_thresholds
from .dataset import DEFAULT_ANNOTATION, image_names, read_dataset
from ..detect.decode import suppress
from ..errors import DeepwayError, InputError
from ..plan.smooth import SourceRows
from ..rows.gaps import bridge_gaps
from .metrics import APAccumulator, APResult, coverage_score, f1_score, match_points, rows_between_lanes
from .placement import convert_placement
from ..rows.scale import NO_RESAMPLE_TOLERANCE, resample_mask
from ..rows.spacing import estimate_row_spacing
from .synth import PLACEMENTS
from ..types import NET_POSITION, Detections, PlannedPath

RAW_CONF = 0.1  # detections are taken above the lowest t_c of the AP curve (paper)

Detector = Callable[[np.ndarray], Detections]


@dataclass(frozen=True)
class PlanSource:
    """What a net mask was made from, for the planners, which measure their clearance against
    the source rows (as ``deepway plan`` measures it against the raster's pixels):
    source (H, W) bool, the dataset mask after ``--resample`` (True = row); ratio: source px
    per net px (both axes); unbridged: the net mask before gap bridging."""

    source: np.ndarray
    ratio: float
    unbridged: np.ndarray


# mask (net px), detections, metres per net px, row spacing in net px (None: not measured),
# the source the net mask was made from
Planner = Callable[[np.ndarray, Detections, float, float | None, PlanSource], PlannedPath]
Scaler = Callable[[float], float]  # row spacing (px of the pipeline's input) -> net px per input px

# --resample's range: 1/8 makes the public set's 800 px masks 100 px (rows about 1.3 px
# apart, nothing left to detect); 8 makes them 6400 px (0.03 m/px, the finest drones)
MIN_RESAMPLE, MAX_RESAMPLE = 0.125, 8.0
# the stages of the pipeline whose time is the per-image time: not reading, resampling the
# dataset mask to simulate another resolution, bringing it to net px (what deepway plan's
# decimated read does, so it counts with the read) or scoring
PIPELINE_STAGES = ("spacing", "bridge", "detect", "placement", "plan")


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
    seconds_per_image: mean wall time of the pipeline per image (PIPELINE_STAGES: row
    spacing, gap bridging, detect, placement conversion, plan), and its median; stage_seconds, stage_seconds_median: mean and median
    seconds per image of every stage, including reading the PNG and computing the metrics;
    stage_seconds_max: the slowest image's seconds of every stage. cpu_*: the same medians in
    CPU seconds of this process (all its threads): comparable between runs on a loaded machine.
    model_placement: the detector's placement (None for ground truth as prediction);
    annotation_placement: the annotation's; converted: whether detections were converted.
    plan_failures: images whose planning raised a deepway error (CS 0 for them);
    plan_incomplete: images planned with lanes left out, with the planner's first note.
    resample: the factor every mask was resampled by first; spacing_px: the row spacing
    measured on each resampled mask (px of it; None: not measurable); factor: net px per
    px of the resampled mask (the scale rule's factor), by image.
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
    cpu_seconds_per_image_median: float = 0.0
    cpu_stage_seconds_median: dict[str, float] = field(default_factory=dict)
    resample: float = 1.0
    spacing_px: dict[str, float | None] = field(default_factory=dict)
    factor: dict[str, float] = field(default_factory=dict)
    inverted: list[str] = field(default_factory=list)  # masks whose rows cover most of the image
    # the plan's own waypoints (those the waypoints layer holds: the lanes driven and the ends of
    # the lanes left out) against the labels, by image: (tp, fp, fn) at r_c = PLAN_RADII_PX
    plan_matches: dict[str, dict[float, tuple[int, int, int]]] = field(default_factory=dict)
    # lanes the plan drives and lanes the labels hold (their waypoints // 2), by image
    lanes_driven: dict[str, tuple[int, int]] = field(default_factory=dict)

    def plan_f1(self, radius: float) -> float | None:
        """Mean over the images of the plan's waypoint F1 at ``radius`` (None: no planning)."""
        if not self.plan_matches:
            return None
        return float(np.mean([f1_score(*m[radius]) for m in self.plan_matches.values()]))

    def lanes_driven_share(self) -> float | None:
        """Lanes driven over lanes labelled, over all images, each image's lanes driven counted
        up to its lanes labelled (a lane the labels do not hold, such as a pass along the outside
        of an outer row, makes up for none left out); None: no planning."""
        if not self.lanes_driven:
            return None
        labelled = sum(n for _, n in self.lanes_driven.values())
        return sum(min(d, n) for d, n in self.lanes_driven.values()) / labelled if labelled else 1.0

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
            "cpu_seconds_per_image_median": self.cpu_seconds_per_image_median,
            "cpu_stage_seconds_median": self.cpu_stage_seconds_median,
            "resample": self.resample,
            "spacing_px_per_image": self.spacing_px,
            "spacing_dataset_px_per_image": {k: None if v is None else v / self.resample
                                             for k, v in self.spacing_px.items()},
            "net_factor_per_image": self.factor,
            "masks_look_inverted": self.inverted,
            "plan_waypoint_f1": {_key(r): self.plan_f1(r) for r in PLAN_RADII_PX} if self.plan_matches else None,
            "plan_waypoint_f1_per_image": {k: {_key(r): f1_score(*m[r]) for r in PLAN_RADII_PX}
                                           for k, m in self.plan_matches.items()},
            "lanes_driven": self.lanes_driven_share(),
            "lanes_driven_per_image": {k: list(v) for k, v in self.lanes_driven.items()},
        }


# r_c (px of the dataset) at which the plan's waypoints are matched to the labels
PLAN_RADII_PX = (4.0, 8.0)


def _key(r: float) -> str:
    return str(int(r)) if float(r).is_integer() else str(r)


def check_not_in_dataset(out: Path | str, directory: Path | str) -> None:
    """InputError when the results file ``out`` is a file of the dataset ``directory`` that
    is not JSON (a mask, an annotation CSV): ``--json syn/waypoints.csv --overwrite`` replaced
    the ground truth with the results."""
    from ..errors import InputError

    out, directory = Path(out), Path(directory)
    try:
        inside = out.resolve().parent == directory.resolve() or directory.resolve() in out.resolve().parents
    except OSError:
        return
    if inside and out.suffix.lower() != ".json":
        # (a new name in it too: --json syn/img99.png was then read as a mask by later runs)
        raise InputError(f"--json {out} is {'a file' if out.exists() else 'a new file'} of the dataset {directory}; "
                         "name a .json file")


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
    resample: float = 1.0,
    scaler: Scaler | None = None,
    max_gap_spacings: float = 0.0,
    m_per_px: float = PUBLIC_SET_M_PER_PX,
) -> EvalResult:
    """AP (and, with a planner, CS) of a detector on a dataset folder.

    detector: mask (H, W) bool -> raw Detections in net px (conf above 0.1, before
    suppression); None evaluates the ground truth as prediction. annotation: CSV name in the
    folder or a path (default waypoints.csv); placement: the annotation's convention
    ("paper" / "followup"), default from its name; model_placement: the detector's (e.g.
    ``Detector.metadata["placement"]``). planner: mask, Detections, metres per net px, row
    spacing (net px), ``PlanSource`` -> PlannedPath, called with
    the detections above t_c = ``config.conf_threshold`` after suppression at d_c; CS is
    scored against the rows of the ground truth. progress(done, total) after each image.
    model_thresholds: the model's own (t_c, d_c) from its metadata (``Detector.conf_threshold``,
    ``Detector.suppression_px``); t_c and d_c follow ``config.resolve_thresholds``.
    resample: each mask is first resampled by this factor (``resample_dataset_mask``: as if
    the field had been drawn at 1 / resample times the dataset's ground resolution), with its
    labels scaled alike; this is the input of the pipeline. scaler: the pipeline's rule,
    row spacing measured on that input (px) -> net px per input px (None: 1, the input as it
    is); the mask is resampled to net px (``scale.resample_mask``), detected and planned
    there. AP and CS are always scored in the dataset's own px (detections and paths mapped
    back), so r_c means the same ground distance at every ``resample``. max_gap_spacings:
    gaps along the rows shorter than this many row spacings are bridged on the net mask
    before detection and planning (``gaps.bridge_gaps``, as ``deepway plan``); 0: none.
    m_per_px: ground metres per dataset px (the public sets have no georeference); the planner
    gets each net mask's own metres per px and row spacing, as ``deepway plan`` plans.
    """
    from ..options import check_config

    check_config(config)
    config = resolve_thresholds(config, *model_thresholds)
    ann_placement = placement or annotation_placement(annotation)
    if ann_placement not in PLACEMENTS:
        raise InputError(f"placement must be one of {', '.join(PLACEMENTS)}, not {ann_placement!r}")
    if model_placement is not None and model_placement not in PLACEMENTS:
        raise InputError(f"the model's placement {model_placement!r} is not one of {', '.join(PLACEMENTS)}")
    if not (math.isfinite(resample) and MIN_RESAMPLE <= resample <= MAX_RESAMPLE):
        raise InputError(f"--resample must be between {MIN_RESAMPLE:g} and {MAX_RESAMPLE:g}, got {resample:g}")
    tc = config.conf_threshold
    convert = detector is not None and model_placement is not None and model_placement != ann_placement
    total = count_images(directory, limit)
    acc = APAccumulator(suppression_px=config.suppression_px)
    stages: dict[str, list[float]] = {k: [] for k in ("read", "resample", "spacing", "to_net", "bridge", "detect",
                                                      "placement", "plan", "metrics")}
    cs, cs_lenient, failures, incomplete = {}, {}, {}, {}
    plan_matches, lanes_driven = {}, {}
    spacing_px, factors, inverted = {}, {}, []
    cpu: dict[str, list[float]] = {k: [] for k in stages}
    n = 0
    t = (time.perf_counter(), time.process_time())
    for rec in read_dataset(directory, None if annotation is None else str(annotation), limit):
        for times in (*stages.values(), *cpu.values()):
            times.append(0.0)
        t = _lap(stages, cpu, "read", t)
        if rec.mask.size and np.count_nonzero(rec.mask) > config.inverted_warn_fraction * rec.mask.size:
            inverted.append(rec.name)  # (the public format draws rows black on white)
        source, fxy = resample_dataset_mask(rec.mask, resample)
        t = _lap(stages, cpu, "resample", t)
        spacing = _spacing_px(source)
        factor = 1.0 if scaler is None or spacing is None else float(scaler(spacing))
        t = _lap(stages, cpu, "spacing", t)
        net = source if abs(factor - 1.0) < NO_RESAMPLE_TOLERANCE else resample_mask(source, factor)
        plan_source = PlanSource(source, 1.0 if net is source else 1.0 / factor, net)
        to_net = fxy * (factor if net is not source else 1.0)  # dataset px -> net px, per axis
        spacing_px[rec.name] = spacing
        factors[rec.name] = float(to_net[0] / fxy[0])
        t = _lap(stages, cpu, "to_net", t)
        if max_gap_spacings > 0 and spacing is not None:
            spacing_net = spacing * factors[rec.name]
            net = bridge_gaps(net, max_gap_spacings * spacing_net, spacing_net)
            t = _lap(stages, cpu, "bridge", t)
        if detector is None:
            det = ground_truth_as_prediction(rec.xy * to_net)
        else:
            det = detector(net)
        t = _lap(stages, cpu, "detect", t)
        det_own = Detections(det.xy / to_net, det.conf)  # dataset px
        if convert and len(det):
            det_own = _converted(det_own, rec.mask, model_placement, ann_placement,
                                 None if spacing is None else spacing / float(fxy.mean()))
            det = Detections(det_own.xy * to_net, det.conf)
            t = _lap(stages, cpu, "placement", t)
        path = None
        if planner is not None:
            kept = suppress(_above(det, tc), config.suppression_px)  # d_c in net px, as deepway plan
            try:
                path = planner(net, kept, m_per_px / float(np.mean(to_net)),
                               None if spacing is None else spacing * factors[rec.name], plan_source)
            except DeepwayError as exc:
                failures[rec.name] = str(exc)
            if path is not None and path.left_out:  # the masks have no georeference: positions in px
                incomplete[rec.name] = re.sub(NET_POSITION, r"(\1, \2) px", path.left_out[0])
            t = _lap(stages, cpu, "plan", t)
        acc.add(det_own.xy, det_own.conf, rec.xy)
        if planner is not None:
            score, lenient = _coverage(rec.mask, None if path is None else _mapped(path, 1.0 / to_net), len(rec.xy))
            cs[rec.name], cs_lenient[rec.name] = score, lenient
            ours = np.zeros((0, 2)) if path is None else np.vstack(
                [np.asarray(path.waypoints.xy, float).reshape(-1, 2), path.left_out_waypoints().xy]) / to_net
            plan_matches[rec.name] = {r: match_points(ours, rec.xy, r) for r in PLAN_RADII_PX}
            lanes_driven[rec.name] = (0 if path is None else int(path.lanes_planned), len(rec.xy) // 2)
        t = _lap(stages, cpu, "metrics", t)
        n += 1
        if progress is not None:
            progress(n, total)
    per_image = {k: float(np.mean(v)) if v else 0.0 for k, v in stages.items()}
    pipeline = np.sum([stages[k] for k in PIPELINE_STAGES], axis=0)
    pipeline_cpu = np.sum([cpu[k] for k in PIPELINE_STAGES], axis=0)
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
        cpu_seconds_per_image_median=float(np.median(pipeline_cpu)) if n else 0.0,
        cpu_stage_seconds_median={k: float(np.median(v)) if v else 0.0 for k, v in cpu.items()},
        resample=float(resample),
        spacing_px=spacing_px,
        factor=factors,
        inverted=inverted,
        plan_matches=plan_matches,
        lanes_driven=lanes_driven,
    )


def resample_dataset_mask(mask: np.ndarray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """A dataset mask as if drawn at ``factor`` times its resolution: (mask, (fx, fy)).

    factor > 1: nearest neighbour (``scale.resample_mask``: out = in * factor exactly);
    factor < 1: the area average of each output pixel (cv2.INTER_AREA), then occupied where
    it is at least 0.5, as a coarser drawing of the same rows would be. (fx, fy): output px
    per input px along x and y (continuous coordinates, pixel centre at index + 0.5), which
    scale the labels.
    """
    mask = np.asarray(mask, bool)
    if abs(factor - 1.0) < 1e-9:
        return mask, np.ones(2)
    if factor > 1.0:
        return resample_mask(mask, factor), np.full(2, float(factor))
    h, w = mask.shape
    oh, ow = max(1, round(h * factor)), max(1, round(w * factor))
    area = cv2.resize(mask.astype(np.float32), (ow, oh), interpolation=cv2.INTER_AREA)
    return area >= 0.5, np.array([ow / w, oh / h])


def _spacing_px(mask: np.ndarray) -> float | None:
    """The row spacing (px) of a mask, None when it cannot be measured (too few rows)."""
    try:
        return float(estimate_row_spacing(mask).spacing_px)
    except InputError:
        return None


def _mapped(path: PlannedPath, s: np.ndarray) -> PlannedPath:
    """A planned path with its points scaled by s (x, y) into another px frame."""
    wp = path.waypoints
    return replace(path, xy=np.asarray(path.xy, float) * s, waypoints=replace(wp, xy=np.asarray(wp.xy, float) * s))


def _lap(stages: dict[str, list[float]], cpu: dict[str, list[float]], name: str,
         t0: tuple[float, float]) -> tuple[float, float]:
    """Add the wall and CPU (this process, all threads) time since t0 to this image's entry of
    a stage; returns the times now."""
    t1 = (time.perf_counter(), time.process_time())
    stages[name][-1] += t1[0] - t0[0]
    cpu[name][-1] += t1[1] - t0[1]
    return t1


def _above(det: Detections, threshold: float) -> Detections:
    keep = det.conf > threshold
    return Detections(det.xy[keep], det.conf[keep])


def _converted(det: Detections, mask: np.ndarray, src: str, dst: str, spacing: float | None) -> Detections:
    """Detections moved from placement src to dst; the row spacing (px of the mask) is the one
    measured on the mask (raw detections hold near-duplicates that would spoil an estimate
    from the points); None (too few rows to measure): convert_placement estimates it from the
    points."""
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
    tiles as ``deepway plan`` (``detect.tiles.detect_tiled``); ``scaler`` is the ``--scale``
    rule (row spacing px -> net px per px; None: the masks as they are); placement and
    thresholds from its metadata."""

    detect: Detector
    scaler: Scaler | None
    placement: str
    thresholds: tuple[float | None, float | None]
    path: str | None = None  # the ONNX file (resolved)


SCALES = ("auto", "native", "network")


def model_detector(model_path=None, scale: str = "auto", target_spacing: float | None = None) -> ModelDetector:
    """``ModelDetector`` of an ONNX model. scale: auto (``deepway plan``'s rule,
    ``rows.scale.scale_rule``), native (the masks as they are) or network (each mask resampled
    so its rows are ``target_spacing`` px apart, default the training median spacing)."""
    from ..detect.onnx import Detector as OnnxDetector
    from ..detect.tiles import detect_tiled
    from ..rows.scale import scale_rule

    if scale not in SCALES:
        raise InputError(f"--scale must be one of {', '.join(SCALES)}, got {scale}")
    det = OnnxDetector(model_path=model_path)
    raw = DEFAULT.with_(conf_threshold=RAW_CONF, suppression_px=0.0)

    def detect(mask: np.ndarray) -> Detections:
        return detect_tiled(det, mask, raw)

    scaler = None
    if scale == "network":
        target = target_spacing or det.row_spacing_px
        scaler = lambda spacing: target / spacing  # noqa: E731
    elif scale == "auto":
        scaler = lambda spacing: scale_rule(spacing, det)  # noqa: E731
    return ModelDetector(detect, scaler, det.placement, (det.conf_threshold, det.suppression_px),
                         None if getattr(det, "path", None) is None else str(Path(det.path).resolve()))


def pipeline_planner(config: Config = DEFAULT) -> Planner:
    """``deepway plan``'s ordering and planning (``pipeline.plan_detections``): each net mask is
    planned at its own metres per px (so the clearance and the vehicle in metres are the ones
    ``deepway plan`` uses) with the row spacing measured once; the vehicle planner
    (``config.planner``) measures its clearance against the source mask's pixels
    (``pipeline.source_fine_rows``), as ``deepway plan`` against the raster's."""
    from ..pipeline import plan_detections, source_fine_rows
    from ..rows.scale import FieldScale

    def planner(mask: np.ndarray, det: Detections, m_per_px: float, spacing_px: float | None,
                source: PlanSource | None = None) -> PlannedPath:
        fine_rows = clear = None
        if source is not None:  # both planners keep their clearance from the source rows
            clear = SourceRows(source.source, source.ratio, mask & ~source.unbridged)
            if config.planner == "vehicle":
                fine_rows = source_fine_rows(source.source, source.ratio, source.unbridged, mask, m_per_px)
        return plan_detections(mask, det, config, FieldScale(m_per_px), spacing_px, fine_rows, clear)

    return planner
