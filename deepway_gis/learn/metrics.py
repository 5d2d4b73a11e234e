"""The paper's metrics: waypoint Average Precision (AP) and the coverage score (CS).

Paper, "Experiments and Results". Every coordinate array here is in the frame of the mask the
points belong to (``net px`` for the evaluation datasets: continuous pixel coordinates,
x = column, y = row, the centre of pixel index i at i + 0.5).

AP at a distance r_c (``average_precision``): for each confidence threshold t_c in 0.1 ... 0.9
the detections above t_c (after suppression at d_c) are matched to the ground truth
(``match_points``); true/false positives and false negatives are summed over the whole dataset,
and AP is the mean of the nine precisions. This is how the paper's published figures were
computed (the original DeepWay code, run with its released weights on the satellite masks,
gives 0.939 / 0.911 / 0.666 at 8 / 4 / 2 px). A VOC-style interpolated AP over the same
nine points is reported beside it, labelled as such. Two details differ from that code: the
matching is greedy by increasing distance (it took, for each ground truth in file order, the
first unmatched prediction in range; both agree wherever no two candidates compete), and
points stay continuous (it rounded decoded positions to whole pixels).

Precision when a threshold keeps no prediction anywhere in the dataset (TP + FP = 0): the
original code divides by zero there, so its figures never include the case. We define it as
0 when there is ground truth to find (a silent detector must not raise AP) and 1 when there
is none (nothing to find, nothing wrong). Recall with no ground truth is 1 for the same reason.

CS (``coverage_score``): see its docstring.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..config import PAPER_SUPPRESSION_PX
from ..detect.decode import suppress
from ..rows.geometry import count_crossings, nearest_on_polyline
from ..types import Detections

RADII_PX = (2, 3, 4, 6, 8)  # r_c of the paper's AP figures (net px)
THRESHOLDS = tuple(round(0.1 * i, 1) for i in range(1, 10))  # t_c = 0.1 ... 0.9 (paper)
CS_POINTS = 4  # paper: four equally spaced points on each lane of the path
REACH_PX = 1.0  # a path vertex (cell centre) this close to a waypoint is where the path reaches it
REACH_WINDOW = 2048  # path vertices searched first for the next waypoint
# rows are dotted (a segment crossing one obliquely reads "#.##.###"); a lane is wider


def _candidates(pred_xy: np.ndarray, gt_xy: np.ndarray, radius: float):
    """Pairs (gt index, pred index, distance) strictly closer than radius, sorted by
    increasing distance (ties: lower gt index, then lower pred index)."""
    pred_xy = np.asarray(pred_xy, float).reshape(-1, 2)
    gt_xy = np.asarray(gt_xy, float).reshape(-1, 2)
    diff = gt_xy[:, None, :] - pred_xy[None, :, :]
    dist = np.sqrt(np.einsum("gpk,gpk->gp", diff, diff))
    gi, pi = np.nonzero(dist < radius)
    d = dist[gi, pi]
    order = np.lexsort((pi, gi, d))
    return gi[order], pi[order], d[order]


def _greedy(gi: np.ndarray, pi: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distances of the pairs a greedy one-to-one matching keeps, from sorted candidates.

    Pairs are taken in order; a pair is kept when neither point is matched yet. A pair whose
    two points appear in no other candidate is always kept, so only the contested pairs are
    walked one by one. Because short pairs come first, the matching at a smaller radius is
    this one restricted to its shorter pairs: one matching serves every r_c.
    """
    if len(d) == 0:
        return d
    alone = (np.bincount(gi)[gi] == 1) & (np.bincount(pi)[pi] == 1)
    kept = [d[alone]]
    gt_used, pred_used = set(), set()
    for g, p, dd in zip(gi[~alone].tolist(), pi[~alone].tolist(), d[~alone].tolist()):
        if g not in gt_used and p not in pred_used:
            gt_used.add(g)
            pred_used.add(p)
            kept.append(np.array([dd]))
    return np.concatenate(kept)


def match_points(pred_xy: np.ndarray, gt_xy: np.ndarray, radius: float) -> tuple[int, int, int]:
    """(tp, fp, fn) of predictions against ground truth at distance ``radius``.

    pred_xy (P, 2), gt_xy (G, 2): the same pixel frame. Each ground truth is matched to at
    most one prediction strictly closer than ``radius``, greedily by increasing distance
    (``_greedy``); matched pairs are true positives, the other predictions false positives,
    the other ground truths false negatives.
    """
    tp = len(_greedy(*_candidates(pred_xy, gt_xy, radius)))
    return tp, len(np.reshape(pred_xy, (-1, 2))) - tp, len(np.reshape(gt_xy, (-1, 2))) - tp


def f1_score(tp: int, fp: int, fn: int) -> float:
    """F1 of a matching (``match_points``): 1.0 when there is nothing to find and nothing was found."""
    return 1.0 if tp + fp + fn == 0 else 2 * tp / (2 * tp + fp + fn)


def _precision(tp: np.ndarray, fp: np.ndarray, fn: np.ndarray) -> np.ndarray:
    n_pred = tp + fp
    n_gt = tp + fn
    empty = np.where(n_gt > 0, 0.0, 1.0)  # no prediction: see the module docstring
    return np.where(n_pred > 0, tp / np.maximum(n_pred, 1), empty)


def _recall(tp: np.ndarray, fn: np.ndarray) -> np.ndarray:
    n_gt = tp + fn
    return np.where(n_gt > 0, tp / np.maximum(n_gt, 1), 1.0)


def voc_ap(recall: np.ndarray, precision: np.ndarray) -> float:
    """VOC-style all-point interpolated AP of a precision/recall curve.

    The points are sorted by recall; precision is replaced by its running maximum from the
    right (the best precision at that recall or more) and integrated over recall from 0 to 1,
    with zero precision beyond the largest recall reached.
    """
    order = np.argsort(recall, kind="stable")
    rec = np.concatenate([[0.0], np.asarray(recall, float)[order], [1.0]])
    pre = np.concatenate([[0.0], np.asarray(precision, float)[order], [0.0]])
    pre = np.maximum.accumulate(pre[::-1])[::-1]
    return float(np.sum((rec[1:] - rec[:-1]) * pre[1:]))


@dataclass(frozen=True)
class APResult:
    """AP over a dataset. Arrays are indexed [radius, threshold].

    radii (R,) px, thresholds (T,); tp, fp, fn (R, T) int, summed over the dataset;
    precision, recall (R, T). ``ap`` maps each r_c to the paper's AP (mean precision over
    the thresholds), ``ap_voc`` to the VOC-style interpolated AP.
    """

    radii: tuple[float, ...]
    thresholds: tuple[float, ...]
    tp: np.ndarray
    fp: np.ndarray
    fn: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    ap: dict[float, float]
    ap_voc: dict[float, float]

    def at(self, radius: float, threshold: float) -> tuple[float, float]:
        """(precision, recall) at one r_c and one t_c."""
        i = self.radii.index(radius)
        j = int(np.argmin(np.abs(np.asarray(self.thresholds) - threshold)))
        return float(self.precision[i, j]), float(self.recall[i, j])


class APAccumulator:
    """Counts TP / FP / FN image by image, so a long evaluation needs no list of all images."""

    def __init__(
        self,
        radii: Sequence[float] = RADII_PX,
        thresholds: Sequence[float] = THRESHOLDS,
        suppression_px: float = PAPER_SUPPRESSION_PX,
    ):
        self.radii = tuple(radii)
        self.thresholds = tuple(thresholds)
        self.suppression_px = suppression_px
        shape = (len(self.radii), len(self.thresholds))
        self.tp = np.zeros(shape, int)
        self.n_pred = np.zeros(len(self.thresholds), int)
        self.n_gt = 0

    def add(self, pred_xy: np.ndarray, pred_conf: np.ndarray, gt_xy: np.ndarray) -> None:
        """One image. pred_xy (P, 2) raw detections (at least those above the lowest t_c),
        pred_conf (P,), gt_xy (G, 2), all in the same pixel frame.

        Greedy suppression by confidence keeps, among the detections above t_c, exactly the
        points it keeps when run on those alone (they are a prefix of the confidence order),
        so suppressing once and then thresholding equals the paper's threshold-then-suppress.
        """
        det = suppress(
            Detections(np.asarray(pred_xy, float).reshape(-1, 2), np.asarray(pred_conf, float)),
            self.suppression_px,
        )
        gt_xy = np.asarray(gt_xy, float).reshape(-1, 2)
        radii = np.asarray(self.radii, float)
        self.n_gt += len(gt_xy)
        order = np.argsort(-det.conf, kind="stable")  # each t_c keeps a prefix of this order
        conf = det.conf[order]
        gi, pi, d = _candidates(det.xy[order], gt_xy, float(radii.max()))
        for j, t in enumerate(self.thresholds):
            n_kept = int(np.sum(conf > t))
            self.n_pred[j] += n_kept
            sel = pi < n_kept
            kept = _greedy(gi[sel], pi[sel], d[sel])
            self.tp[:, j] += np.sum(kept[None, :] < radii[:, None], axis=1)

    def result(self) -> APResult:
        tp = self.tp
        fp = self.n_pred[None, :] - tp
        fn = self.n_gt - tp
        precision = _precision(tp, fp, fn)
        recall = _recall(tp, fn)
        return APResult(
            radii=self.radii,
            thresholds=self.thresholds,
            tp=tp,
            fp=fp,
            fn=fn,
            precision=precision,
            recall=recall,
            ap={r: float(precision[i].mean()) for i, r in enumerate(self.radii)},
            ap_voc={r: voc_ap(recall[i], precision[i]) for i, r in enumerate(self.radii)},
        )


def average_precision(
    per_image: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    radii: Sequence[float] = RADII_PX,
    thresholds: Sequence[float] = THRESHOLDS,
    suppression_px: float = PAPER_SUPPRESSION_PX,
) -> APResult:
    """The paper's AP over a dataset.

    per_image: (pred_xy (P, 2), pred_conf (P,), gt_xy (G, 2)) per image, one pixel frame per
    image; the predictions are raw detections (suppression at ``suppression_px`` = d_c is
    applied here). See the module docstring for the definition.
    """
    acc = APAccumulator(radii, thresholds, suppression_px)
    for pred_xy, pred_conf, gt_xy in per_image:
        acc.add(pred_xy, pred_conf, gt_xy)
    return acc.result()


@dataclass(frozen=True)
class CoverageResult:
    """Coverage score of one path.

    score = covered / total (1.0 when total is 0). row_ok (L - 1,) bool: for each pair of
    consecutive lanes the path drives, whether one of its segments crosses exactly one row.
    crossings (L - 1, 4) int: rows crossed by each segment. score_lenient: the same with the
    original DeepWay code's rule, where any non-zero number of crossings covers the row (its
    published CS figures use it; compare like with like).
    """

    score: float
    covered: int
    total: int
    row_ok: np.ndarray
    crossings: np.ndarray
    score_lenient: float


def rows_between_lanes(n_gt_waypoints: int) -> int:
    """Rows a complete path must cover, from the number of a field's ground-truth waypoints.

    One A and one B waypoint per lane; the rows counted are those between two consecutive
    lanes (the paper's "rows" of CS; the original code's ``len(target_wp) // 2 - 1``).
    """
    return max(int(n_gt_waypoints) // 2 - 1, 0)


def _path_indices(path_xy: np.ndarray, waypoint_xy: np.ndarray) -> np.ndarray:
    """For each waypoint, in order, the path vertex where the path reaches it: the first
    vertex at or after the previous waypoint's within REACH_PX (the path runs through the
    waypoints' cells), else the nearest such vertex (a waypoint the planner had to move).
    The next REACH_WINDOW vertices are searched first, the rest of the path only if needed."""
    idx = np.zeros(len(waypoint_xy), int)
    start = 0
    for k, w in enumerate(waypoint_xy):  # one short search per waypoint
        for stop in (start + REACH_WINDOW, len(path_xy)):
            rel = path_xy[start:stop] - w
            d2 = np.einsum("mk,mk->m", rel, rel)
            near = np.flatnonzero(d2 <= REACH_PX**2)
            if len(near):
                idx[k] = start + int(near[0])
                break
        else:
            idx[k] = start + int(np.argmin(d2))
        start = idx[k]
    return idx


def _points_along(path_xy: np.ndarray, arclen: np.ndarray, i0: int, i1: int) -> np.ndarray:
    """CS_POINTS points equally spaced by arc length on the path between vertices i0 < i1,
    endpoints excluded, in driving order."""
    frac = np.arange(1, CS_POINTS + 1) / (CS_POINTS + 1)
    s = arclen[i0] + frac * (arclen[i1] - arclen[i0])
    x = np.interp(s, arclen[i0 : i1 + 1], path_xy[i0 : i1 + 1, 0])
    y = np.interp(s, arclen[i0 : i1 + 1], path_xy[i0 : i1 + 1, 1])
    return np.stack([x, y], axis=1)


def coverage_score(
    mask: np.ndarray,
    path_xy: np.ndarray,
    waypoint_xy: np.ndarray,
    waypoint_group: np.ndarray,
    n_rows: int | None = None,
) -> CoverageResult:
    """The paper's coverage score CS of one planned path (paper eq. 6 and Fig. "CoverAlgo").

    mask (H, W) bool, True = crop row; path_xy (M, 2) the driven polyline; waypoint_xy (N, 2)
    the ordered waypoints it passes through; waypoint_group (N,) GROUP_A / GROUP_B; all in
    the mask's pixel frame.

    The lanes of the path are its stretches between consecutive waypoints of different
    groups (A -> B or B -> A). For each two lanes driven one after the other, CS_POINTS
    points are taken equally spaced by arc length on the shorter of the two, each is joined
    to the corresponding point of the other lane -- the nearest one, i.e. straight across the
    rows -- and the segments' row crossings are counted on the mask (``count_crossings``).
    The original code pairs points at equal fractions of both lanes instead; where adjacent
    lanes differ in length (ragged field edges) those segments run nearly along the rows and
    cross them several times (on the first 40 satellite masks, with paths planned on the
    ground truth, equal fractions gave a mean CS of 0.989, nearest points 0.997). As the paper states, the row between two consecutively driven
    lanes is correctly covered when at least one segment crosses exactly one row; zero
    crossings (the same lane driven twice) or more (a lane skipped) cover nothing.

    Total rows: ``n_rows`` when given -- pass ``rows_between_lanes`` of the ground truth, so
    a path that leaves lanes out is scored against the whole field -- else the number of
    consecutive lane pairs the path drives. Skipping an outer lane therefore lowers CS by
    1 / rows; skipping an inner lane by 2 / rows (neither row beside it is passed between two
    adjacent lanes). The original DeepWay code differs here: it accepts any non-zero number of
    crossings, so an inner skip costs it 1 / rows; ``score_lenient`` reports that rule too.
    Covered rows are capped at the total.
    """
    path_xy = np.asarray(path_xy, float).reshape(-1, 2)
    waypoint_xy = np.asarray(waypoint_xy, float).reshape(-1, 2)
    group = np.asarray(waypoint_group)
    mask = np.asarray(mask, bool)
    lanes = []  # (first, last) path vertex of each driven lane
    if len(waypoint_xy) >= 2 and len(path_xy) >= 2:
        idx = _path_indices(path_xy, waypoint_xy)
        arclen = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path_xy, axis=0), axis=1))])
        lanes = [(idx[k], idx[k + 1]) for k in np.nonzero(group[1:] != group[:-1])[0] if idx[k + 1] > idx[k]]
    starts, ends = [], []
    for (a0, a1), (b0, b1) in zip(lanes[:-1], lanes[1:]):
        if arclen[a1] - arclen[a0] > arclen[b1] - arclen[b0]:
            (a0, a1), (b0, b1) = (b0, b1), (a0, a1)  # points on the shorter lane
        pts = _points_along(path_xy, arclen, a0, a1)
        starts.append(pts)
        ends.append(nearest_on_polyline(pts, path_xy[b0 : b1 + 1])[0])
    n_pairs = len(starts)
    if n_pairs:
        crossings = count_crossings(mask, np.concatenate(starts), np.concatenate(ends)).reshape(n_pairs, CS_POINTS)
    else:
        crossings = np.zeros((0, CS_POINTS), int)
    row_ok = np.any(crossings == 1, axis=1)
    total = n_pairs if n_rows is None else int(n_rows)
    covered = min(int(row_ok.sum()), total)
    lenient = min(int(np.any(crossings >= 1, axis=1).sum()), total)
    if total == 0:
        return CoverageResult(1.0, covered, total, row_ok, crossings, 1.0)
    return CoverageResult(covered / total, covered, total, row_ok, crossings, lenient / total)
