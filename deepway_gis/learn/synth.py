"""Synthetic row-crop fields: occupancy masks with ground-truth end-of-row waypoints.

Follows the DeepWay paper's "Dataset Construction" (Mazzia et al. 2021): N rows with angle
alpha in (-pi/2, pi/2), centres on the line perpendicular to alpha through the field centre,
randomly displaced; randomly oriented field borders; random displacement of each row's length
and angle; random holes; rows drawn with a radius of 1 or 2 px; random rescaling (here drawn
directly at the chosen scale: the field's size and row spacing are drawn, so nothing is
resampled). ``curved=True`` bends the rows smoothly, as in the follow-up paper's curved set
(concentric arcs or rows translated along a smooth curve).

Variety beyond the paper, chosen from statistics of the public sets (row spacing, rows per
field and field extent from ``python -m deepway_gis.learn.dataset DIR...``; row width): up to 110
rows and spacings of 7 to 80 px; fields are convex polygons of 4 to 6 sides whose larger side
is 40 % to 100 % of the image (most fill most of it); blocks of short rows give the stepped
borders of real vineyards, and single rows are cut short anywhere; a run of missing rows gives
one wide lane (a track); row edges are roughened as in hand-drawn masks; a fifth of the straight fields get a slight wave (1 to 5 px);
radius 1 is drawn more often than 2 (the public sets' rows are about 3 px wide). Rows never
touch: the spacing is at least two row widths plus one pixel, and the jitters are bounded to
keep a lane.

The waypoints of a lane come from the rows on both sides of it, in field order, whatever their
lengths: beside a shortened row the waypoint sits where the shorter row ends, and a wide lane
gets its waypoints in its middle, as in the public annotations.

Waypoint placement (one A and one B waypoint per lane between two adjacent rows; A = at the
rows' starts, B = at their ends; ``classes`` 0 = A, 1 = B). Let a and b be the extremities of
two adjacent rows on one side, m = (a + b) / 2 their midpoint, d = |a - b|, and u the mean of
the two rows' directions at that end, pointing into the field:

- ``"followup"`` (Salvetti et al. 2022, arXiv:2206.11623; its synthetic test sets and its
  re-annotation of the satellite masks): the lane entrance, i.e. of a and b the end that is
  closer to the other row (the shorter row's end), and w = the midpoint between that end and
  its nearest point on the other row: level with the end of the shorter row, in the middle of
  the lane. Measured from the masks alone (median label depth along the rows past the shorter of
  the two adjacent rows' drawn ends, in row spacings: ``python -m deepway_gis.learn.placement depth
  DATASET [CSV]``): public straight test 0.096, curved test 0.088, satellite re-annotation
  0.134 (the paper's annotation of the same masks: 0.529), whatever the step between the two
  row ends; ours 0.112 (straight) and 0.116 (curved).
  (Session 1 used the paper's circle rule below for the follow-up's straight rows too:
  measured on the public straight set it does not hold, its labels sit 0.3 spacings
  shallower than that rule.)
- ``"paper"`` (DeepWay, its text and Fig. 2, and its generator): w = m + (d / 2) u, the point
  of the circle of radius d / 2 around m in the direction of the rows; u is measured at the
  row ends (over the last few row spacings of each row). That is (sqrt(s^2 + delta^2) -
  delta) / 2 past the shorter row's end (s the lane's width, delta the step between the two
  ends): half a spacing deeper than the follow-up's point where the ends are level. The
  paper's own annotation of the 100 satellite masks follows it: converting the follow-up's
  labels of those masks with ``placement.convert_placement`` lands a median 0.8 px from the
  paper's labels (5.0 px before).

``deepway_gis.learn.placement.convert_placement`` converts one into the other on any mask.

Frames: every coordinate here is in px of the generated mask (x = column, y = row, continuous:
the centre of pixel (i, j) is (i + 0.5, j + 0.5)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..export.preview import cv2_fixed_point

PLACEMENTS = ("paper", "followup")

# Generator ranges. Sources: paper "Dataset Construction" (N 20..50, radius 1..2, angle jitter
# 0.005 rad as in the papers' generators, centre displacement up to a fifth of the spacing);
# the rest measured on the public sets (README "Synthetic data").
ROWS_PAPER = (20, 50)
ROWS_CURVED = (10, 50)  # the follow-up's curved test set: median 22 rows, 5 % at 10
ROWS_WIDE = (8, 110)
P_ROWS_WIDE = 0.3
SPACING_PX = (6.0, 80.0)
MIN_GAP_PX = 1  # spacing >= 2 row widths + this, so jittered rows keep a free lane
P_RADIUS_1 = 0.7  # the public sets' rows are all about 3 px wide (radius 1)
P_MISSING_ROWS = 0.2  # a run of 1 to 3 interior rows is left out: one wide lane (a track)
P_ROUGH = 0.5  # row edges roughened by up to ROUGH_FRAC of their border pixels (hand-drawn)
ROUGH_FRAC = 0.3
ROUGH_MIN_GAP_PX = 4.0  # only where the free lane is this wide at least
FIELD_FRAC = (0.4, 1.0)  # field box side, of the image
FIELD_FRAC_BIAS = 0.3  # frac = lo + (hi - lo) * U ** bias: most fields fill most of the image
FIELD_ASPECT = (0.6, 1.0)  # relative stretch of the field box along x and along y
MARGIN_PX = 10.0
ANGLE_JITTER_RAD = 0.005
CENTRE_JITTER = 0.15  # of the spacing
MAX_END_SHIFT = 0.1  # of the spacing: the angle jitter moves a row end across by at most this
END_JITTER_PX = (0.0, 8.0)
P_SHORT_BLOCK = 0.35  # per side: a block of rows at one edge of the field is shortened
SHORT_BLOCK_CUT = (0.1, 0.4)  # by this fraction of the median row length
# Single rows cut short anywhere in the field (a few missing vines at a row's end): each row end
# is cut with probability P_ROW_CUT (``deepway synth --row-cut-rate``), by ROW_CUT_SPACINGS row
# spacings. Measured with ``python -m deepway_gis.learn.placement steps
# DATASET`` (an interior row whose end lies more than 1 / 1.5 spacings inside both neighbours'
# ends, share of neighbouring lane-end pairs, first 300 fields): public straight test set 0.96 /
# 0.50 %, curved 0.92 / 0.45 %; this generator without these cuts 0.39 / 0.11 %, and the
# network put a waypoint at the longer rows' ends beside such a row, as if it were missing.
# With them: straight 1.94 / 1.08 %, curved 2.14 / 1.16 % (twice the public rate, so the
# network sees the case often enough).
P_ROW_CUT = 0.04
ROW_CUT_SPACINGS = (0.7, 2.7)
HOLE_RATE = (0.0, 1.0 / 200.0)  # holes per px of row
HOLE_LEN_PX = (3, 9)
HOLE_FRAME_PX = 12  # no hole this close to a row end, so the row ends stay where drawn
# Real-like gaps (issue 15, ``deepway synth --gap-rate``): missing plants and dead stretches of
# vine leave gaps of 1-3.5 m in a row, 0.4-1.4 spacings of a 2.5 m vineyard (shorter than
# the 1.5 spacings ``deepway plan`` bridges by default, config.max_gap_spacings); GAP_RATE
# gaps per row spacing of row length (0 by default: the training sets' commands reproduce as
# they were). Gaps are at least GAP_FRAME_SPACINGS from a row end and from each other.
GAP_RATE = 0.0
GAP_SPACINGS = (0.4, 1.4)
GAP_FRAME_SPACINGS = 1.0
MIN_ROW_PX = 24.0
MIN_ROWS = 6  # fewer kept rows: draw again (the public sets have 10 or more)
P_ARC = 0.6  # curved fields: concentric arcs, else rows translated along a wave
ARC_RADIUS_PX = (400.0, 3000.0)  # radius of curvature, and at least the field's width:
# the arcs' centre stays outside the field, as in the follow-up's curved set
WAVE_AMPLITUDE_PX = (10.0, 80.0)
WAVE_LENGTH_PX = (600.0, 2000.0)
P_SLIGHT_WAVE = 0.2  # straight fields: this share gets a slight wave (the satellite set's rows)
SLIGHT_AMPLITUDE_PX = (1.0, 5.0)
CURVE_STEP_PX = 4  # curved rows are drawn as chords of 4 px (error < 0.01 px at R >= 400 px)
TANGENT_SPACINGS = 3.0  # end direction measured over this many row spacings of the row


@dataclass(frozen=True)
class SynthField:
    """One generated field, everything in px of ``mask``.

    mask: (H, W) bool, True = row (occupied). waypoints: (N, 2) float, lane-ordered pairs
    (A of lane 0, B of lane 0, A of lane 1, ...). classes: (N,) int, 0 = A, 1 = B.
    lane: (N,) int, the lane (between rows lane and lane + 1) of each waypoint.
    row_spacing_px: the nominal distance between adjacent row centre lines.
    rows: one (M_i, 2) float centre-line polyline per row, from its start (A side) to its end,
    in field order across the rows. border: (K, 2) float, the convex field polygon.
    """

    mask: np.ndarray
    waypoints: np.ndarray
    classes: np.ndarray
    lane: np.ndarray
    row_spacing_px: float
    row_radius_px: int
    rows: tuple[np.ndarray, ...]
    border: np.ndarray
    curved: bool
    placement: str

    @property
    def n_rows(self) -> int:
        return len(self.rows)


def generate_field(
    seed: int,
    index: int,
    height: int = 800,
    width: int = 800,
    curved: bool = False,
    placement: str = "followup",
    row_cut_rate: float = P_ROW_CUT,
    gap_rate: float = GAP_RATE,
    shapes: bool = False,
) -> SynthField:
    """Field ``index`` of the set ``seed``: always the same field for the same arguments.

    row_cut_rate: the share of row ends cut short by ROW_CUT_SPACINGS (single short rows).
    gap_rate: gaps of GAP_SPACINGS row spacings per spacing of row length (missing plants;
    not row ends: the waypoints stay at the rows' ends). shapes: the rows of real vineyards
    instead of ``curved``'s arcs and waves (``learn.shapes``: L bends, S curves, fans, wavy
    field boundaries)."""
    if placement not in PLACEMENTS:
        raise ValueError(f"placement must be one of {PLACEMENTS}, not {placement!r}")
    if not 0.0 <= row_cut_rate <= 1.0:
        raise ValueError(f"row_cut_rate must lie in [0, 1], not {row_cut_rate}")
    if not gap_rate >= 0.0:
        raise ValueError(f"gap_rate must not be negative, not {gap_rate}")
    rng = np.random.default_rng([seed, index])
    while True:
        field = _try_field(rng, height, width, curved, placement, row_cut_rate, gap_rate, shapes)
        if field is not None:
            return field


def _try_field(rng, height, width, curved, placement, row_cut_rate, gap_rate, shapes=False) -> SynthField | None:
    import cv2

    from . import shapes as shaped

    border = _border(rng, height, width)
    if shapes:
        border = shaped.irregular_border(rng, border)
    centre = border.mean(axis=0)
    alpha = rng.uniform(-np.pi / 2, np.pi / 2)
    u = np.array([np.cos(alpha), np.sin(alpha)])
    n = np.array([-u[1], u[0]])

    across = (border - centre) @ n
    span = across.max() - across.min()
    radius = 1 if rng.random() < P_RADIUS_1 else 2
    lo, hi = ROWS_WIDE if rng.random() < P_ROWS_WIDE else (ROWS_CURVED if curved else ROWS_PAPER)
    n_rows = int(rng.integers(lo, hi + 1))
    min_spacing = max(SPACING_PX[0], 2 * (2 * radius + 1) + MIN_GAP_PX)
    spacing = float(np.clip(span / n_rows, min_spacing, SPACING_PX[1]))
    reach = 1.2 * float(np.max(np.linalg.norm(border - centre, axis=1)))  # covers the field
    shape = shaped.draw_shape(rng, spacing, reach / 1.2) if shapes else None
    if shape is not None:  # the fan narrows the lanes to (1 - fan) of the spacing
        spacing = max(spacing, min_spacing / (1.0 - shape["fan"]))
    n_rows = int(span // spacing)
    if n_rows < MIN_ROWS:
        return None
    bend = ("shaped",) if shapes else _draw_bend(rng, curved, span)
    extra = int(np.ceil((1.3 * reach if shapes else _bend_margin(bend, reach)) / spacing))  # bent rows reach the corners too
    k = np.arange(-extra, n_rows + extra)
    v = across.min() + (k + 0.5) * spacing + (span - n_rows * spacing) / 2
    v = v + rng.uniform(-CENTRE_JITTER, CENTRE_JITTER, len(v)) * spacing
    if bend[0] == "arc":
        v = v[(bend[1] + v) / bend[1] > 0.2]  # no arc around (or through) the arcs' centre

    if shape is not None:
        pts = shaped.row_points(shape, centre, u, n, v, reach)  # (R, T, 2), padded
    else:
        t = np.arange(-reach, reach, 1.0)
        pts = _row_points(rng, bend, centre, u, n, v, t, spacing)  # (R, T, 2)

    inside = _inside_polygon(pts, border, height, width)
    spans = np.array([_longest_run(r) for r in inside], float)
    present = spans[:, 1] > spans[:, 0]
    pts = pts[present]
    starts, ends = _ragged_ends(rng, spans[present, 0], spans[present, 1], int(present.sum()), spacing,
                                row_cut_rate)
    keep = (ends - starts) >= max(MIN_ROW_PX, 2 * spacing)
    if rng.random() < P_MISSING_ROWS and len(keep) > 8:
        first = int(rng.integers(3, len(keep) - 5))
        keep[first : first + int(rng.integers(1, 4))] = False
    if keep.sum() < MIN_ROWS:
        return None
    hole_rate = rng.uniform(*HOLE_RATE)

    rows, segments = [], []
    for r in np.flatnonzero(keep):
        s, e = int(starts[r]), int(ends[r])
        line = pts[r, s : e + 1]
        rows.append(line)
        pieces = _split_holes(rng, line, hole_rate)
        if gap_rate > 0:  # no draws otherwise: the sets made without gaps stay the same
            pieces = [g for piece in pieces for g in _cut_gaps(rng, piece, line, spacing, gap_rate)]
        segments.extend(pieces)

    canvas = np.zeros((height, width), np.uint8)
    # OpenCV's thickness 2r draws a line 2r + 1 px wide: the paper's filled circles of radius r.
    fixed = [cv2_fixed_point(_drawn_vertices(seg, bend[0] != "straight")) for seg in segments]
    cv2.polylines(canvas, fixed, False, 1, thickness=2 * radius, lineType=cv2.LINE_8, shift=4)
    mask = canvas.astype(bool)
    narrowest = spacing * (1.0 - shape["fan"]) if shape is not None else spacing
    free_gap = narrowest * (1 - 2 * CENTRE_JITTER) - (2 * radius + 1)
    if rng.random() < P_ROUGH and free_gap >= ROUGH_MIN_GAP_PX:
        mask = _roughen(rng, mask, rng.uniform(0, ROUGH_FRAC))

    wp, cls, lane = lane_waypoints(rows, spacing, placement)
    if shape is not None and not _lanes_adjacent(rows, spacing * (1.0 + shape["fan"])):
        return None  # two rows in field order whose drawn parts are not neighbours
    return SynthField(
        mask=mask,
        waypoints=wp,
        classes=cls,
        lane=lane,
        row_spacing_px=spacing,
        row_radius_px=radius,
        rows=tuple(rows),
        border=border,
        curved=curved,
        placement=placement,
    )


def lane_waypoints(
    rows: list[np.ndarray], spacing: float, placement: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Waypoints of every lane between adjacent row polylines (px), by ``placement``.

    rows: centre-line polylines in field order, each from its start (A) to its end (B).
    Returns (xy (2L, 2) float, classes (2L,) int, lane (2L,) int) for L = len(rows) - 1.
    """
    if placement not in PLACEMENTS:
        raise ValueError(f"placement must be one of {PLACEMENTS}, not {placement!r}")
    n_lanes = len(rows) - 1
    classes = np.tile([0, 1], n_lanes)
    lane = np.repeat(np.arange(n_lanes), 2)
    if placement == "followup":
        wp = [_lane_entrance(rows[i], rows[i + 1], side) for i in range(n_lanes) for side in (0, -1)]
        return np.array(wp).reshape(-1, 2), classes, lane
    reach = TANGENT_SPACINGS * spacing
    ends = np.array([[r[0], r[-1]] for r in rows])  # (R, 2 sides, 2)
    inward = np.array([[_end_direction(r, reach, 0), _end_direction(r, reach, -1)] for r in rows])
    a, b = ends[:-1], ends[1:]  # (L, 2 sides, 2)
    u = inward[:-1] + inward[1:]
    u /= np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-9)
    wp = (a + b) / 2 + np.linalg.norm(b - a, axis=-1, keepdims=True) / 2 * u
    return wp.reshape(-1, 2), classes, lane


def _lanes_adjacent(rows: list[np.ndarray], widest: float) -> bool:
    """Every two consecutive rows are neighbours at both ends: each end of one lies within
    2.5 spacings (the widest) of the other row. A bent row can leave a convex field and come
    back; only its longest run inside is drawn, and its neighbour's may lie elsewhere."""
    for r1, r2 in zip(rows[:-1], rows[1:]):
        for side in (0, -1):
            d = min(np.linalg.norm(r2 - r1[side], axis=1).min(), np.linalg.norm(r1 - r2[side], axis=1).min())
            if d > 2.5 * widest:
                return False
    return True


def _lane_entrance(row1: np.ndarray, row2: np.ndarray, side: int) -> np.ndarray:
    """The follow-up's waypoint (straight and curved rows): of the two row ends on ``side``, the
    one closer to the other row, and the midpoint between it and its nearest point on that row
    (px)."""
    d1 = np.linalg.norm(row2 - row1[side], axis=1)
    d2 = np.linalg.norm(row1 - row2[side], axis=1)
    k1, k2 = int(np.argmin(d1)), int(np.argmin(d2))
    if d1[k1] <= d2[k2]:
        return (row1[side] + row2[k1]) / 2
    return (row2[side] + row1[k2]) / 2


def _end_direction(line: np.ndarray, reach: float, side: int) -> np.ndarray:
    """Unit direction at one end of a polyline pointing into it (side 0 = start, -1 = end)."""
    k = int(np.clip(round(reach), 1, len(line) - 1))
    vec = line[k] - line[0] if side == 0 else line[-1 - k] - line[-1]
    return vec / max(np.linalg.norm(vec), 1e-9)


def _border(rng, height: int, width: int) -> np.ndarray:
    """A random convex field polygon (4 to 6 vertices, counter-clockwise in px).

    Built in a unit box (a quadrilateral with one vertex on each side of the box, or the box
    with its corners pushed in, then 0 to 2 corners cut), then rescaled so its larger side is
    the drawn field extent, and placed at random in the image.
    """
    if rng.random() < 0.5:
        f = rng.uniform(0.05, 0.95, 4)
        poly = np.array([[f[0], 0.0], [0.0, f[1]], [f[2], 1.0], [1.0, f[3]]])
    else:
        inward = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], float)
        poly = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
        poly = poly + rng.uniform(0.0, 0.25, (4, 2)) * inward
    for _ in range(int(rng.integers(0, 3))):
        poly = _cut_corner(rng, poly)
    poly = (poly - poly.min(axis=0)) * [rng.uniform(*FIELD_ASPECT), rng.uniform(*FIELD_ASPECT)]
    room = np.array([width, height], float) - 2 * MARGIN_PX
    frac = FIELD_FRAC[0] + (FIELD_FRAC[1] - FIELD_FRAC[0]) * rng.random() ** FIELD_FRAC_BIAS
    poly = poly * (frac * room.min() / np.ptp(poly, axis=0).max())
    poly = poly + MARGIN_PX + rng.uniform(0, 1, 2) * (room - np.ptp(poly, axis=0))
    if _signed_area(poly) < 0:
        poly = poly[::-1]
    return poly


def _cut_corner(rng, poly: np.ndarray) -> np.ndarray:
    """Replace one vertex by two points on its edges: still convex, one side more."""
    k = int(rng.integers(len(poly)))
    p, prev, nxt = poly[k], poly[k - 1], poly[(k + 1) % len(poly)]
    a = p + (prev - p) * rng.uniform(0.1, 0.4)
    b = p + (nxt - p) * rng.uniform(0.1, 0.4)
    return np.concatenate([poly[:k], [a, b], poly[k + 1 :]])


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _inside_polygon(pts: np.ndarray, poly: np.ndarray, height: int, width: int) -> np.ndarray:
    """(...) bool: which points (..., 2) px fall in the polygon (rasterised, then looked up)."""
    import cv2

    region = np.zeros((height, width), np.uint8)
    cv2.fillPoly(region, [cv2_fixed_point(poly)], 1, cv2.LINE_8, shift=4)
    col = np.floor(pts[..., 0]).astype(np.int64)
    row = np.floor(pts[..., 1]).astype(np.int64)
    ok = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    inside = np.zeros(pts.shape[:-1], bool)
    inside[ok] = region[row[ok], col[ok]].astype(bool)
    return inside


def _draw_bend(rng, curved: bool, span: float) -> tuple:
    """How the rows bend: ("straight",), ("arc", signed radius px) for concentric arcs, or
    ("wave", amplitude px, wavelength px, phase) for rows translated along one smooth wave."""
    if not curved:
        if rng.random() < P_SLIGHT_WAVE:  # hand-drawn real rows are seldom perfectly straight
            return ("wave", rng.uniform(*SLIGHT_AMPLITUDE_PX), rng.uniform(*WAVE_LENGTH_PX), rng.uniform(0, 2 * np.pi))
        return ("straight",)
    if rng.random() < P_ARC:
        low = max(ARC_RADIUS_PX[0], span)
        return ("arc", rng.uniform(low, max(low, ARC_RADIUS_PX[1])) * rng.choice([-1.0, 1.0]))
    return ("wave", rng.uniform(*WAVE_AMPLITUDE_PX), rng.uniform(*WAVE_LENGTH_PX), rng.uniform(0, 2 * np.pi))


def _bend_margin(bend: tuple, reach: float) -> float:
    """How far (px, across the rows) a row drifts from its centre within +-reach along it."""
    if bend[0] == "arc":
        r = abs(bend[1])
        return r - np.sqrt(max(r * r - reach * reach, 0.0))
    if bend[0] == "wave":
        return 2 * bend[1]
    return 0.0


def _row_points(rng, bend, centre, u, n, v, t, spacing) -> np.ndarray:
    """(R, T, 2) px: samples of every row's centre line at 1 px steps of the parameter t."""
    if bend[0] == "straight":
        limit = min(2 * ANGLE_JITTER_RAD, MAX_END_SHIFT * spacing / (0.5 * len(t)))
        dtheta = np.clip(rng.normal(0, ANGLE_JITTER_RAD, len(v)), -limit, limit)
        du = np.cos(dtheta)[:, None, None] * u + np.sin(dtheta)[:, None, None] * n
        base = centre + v[:, None, None] * n
        return base + t[None, :, None] * du
    if bend[0] == "arc":
        radius = bend[1]
        origin = centre - radius * n
        r = radius + v[:, None]
        phi = np.arctan2(n[1], n[0]) + t[None, :] / radius
        return origin + r[..., None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    _, amplitude, wavelength, phase = bend
    offset = amplitude * np.sin(2 * np.pi * t / wavelength + phase)
    return centre + t[None, :, None] * u + (v[:, None] + offset[None, :])[..., None] * n


def _longest_run(flags: np.ndarray) -> tuple[int, int]:
    """(first, last) index of the longest run of True; (0, -1) when there is none."""
    padded = np.concatenate([[False], flags, [False]])
    change = np.flatnonzero(np.diff(padded.astype(np.int8)))
    if len(change) == 0:
        return 0, -1
    starts, stops = change[0::2], change[1::2]
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k] - 1)


def _ragged_ends(rng, starts, ends, n_rows, spacing, row_cut_rate):
    """Random row lengths: small jitter on every end, blocks of short rows at the field's edges
    (steps), and single rows cut short anywhere (px along the rows)."""
    jitter = rng.uniform(*END_JITTER_PX) + 1e-9
    starts = starts + np.abs(rng.normal(0, jitter, n_rows))
    ends = ends - np.abs(rng.normal(0, jitter, n_rows))
    length = float(np.median(ends - starts))
    for side in (starts, ends):
        if rng.random() >= P_SHORT_BLOCK:
            continue
        block = int(rng.integers(1, max(2, n_rows // 3)))
        first = 0 if rng.random() < 0.5 else n_rows - block
        sel = slice(first, first + block)
        cut = rng.uniform(*SHORT_BLOCK_CUT) * length
        if side is starts:
            starts[sel] = np.max(starts[sel]) + cut
        else:
            ends[sel] = np.min(ends[sel]) - cut
    for sign, side in ((1.0, starts), (-1.0, ends)):
        cut = rng.random(n_rows) < row_cut_rate
        side[cut] += sign * rng.uniform(*ROW_CUT_SPACINGS, int(cut.sum())) * spacing
    return starts, ends


def _roughen(rng, mask: np.ndarray, frac: float) -> np.ndarray:
    """Add a random ``frac`` of the pixels touching the rows and remove as many edge pixels."""
    import cv2

    kernel = np.ones((3, 3), np.uint8)
    m = mask.astype(np.uint8)
    outer = (cv2.dilate(m, kernel) > 0) & ~mask
    inner = mask & (cv2.erode(m, kernel) == 0)
    out = mask | (outer & (rng.random(mask.shape) < frac))
    return out & ~(inner & (rng.random(mask.shape) < frac / 2))


def _drawn_vertices(segment: np.ndarray, curved: bool) -> np.ndarray:
    """The vertices drawn for a 1 px sampled segment: its ends, or chords of CURVE_STEP_PX."""
    if not curved:
        return segment[[0, -1]]
    return np.concatenate([segment[:-1:CURVE_STEP_PX], segment[-1:]])


def _split_holes(rng, line: np.ndarray, rate: float) -> list[np.ndarray]:
    """Cut random holes into a row polyline (1 px samples); the ends are kept."""
    m = len(line)
    inner = m - 2 * HOLE_FRAME_PX
    n_holes = int(rng.poisson(rate * max(inner, 0)))
    if n_holes == 0:
        return [line]
    keep = np.ones(m, bool)
    at = rng.integers(HOLE_FRAME_PX, HOLE_FRAME_PX + inner, n_holes)
    size = rng.integers(HOLE_LEN_PX[0], HOLE_LEN_PX[1] + 1, n_holes)
    for a, s in zip(at, size):
        keep[a : min(a + s, m - HOLE_FRAME_PX)] = False
    padded = np.concatenate([[False], keep, [False]])
    change = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [line[a:b] for a, b in zip(change[0::2], change[1::2]) if b - a >= 2]


def _cut_gaps(rng, piece: np.ndarray, line: np.ndarray, spacing: float, rate: float) -> list[np.ndarray]:
    """Gaps of GAP_SPACINGS spacings cut into one drawn piece of a row (1 px samples), at
    least GAP_FRAME_SPACINGS from the whole row's ends (``line``) and from each other."""
    frame = GAP_FRAME_SPACINGS * spacing
    t = np.linalg.norm(piece - line[0], axis=1)  # distance from the row's start (straight enough)
    t_end = float(np.linalg.norm(line[-1] - line[0]))
    n_gaps = int(rng.poisson(rate * len(piece) / spacing))
    keep = np.ones(len(piece), bool)
    last = -np.inf
    starts = np.sort(rng.uniform(0, len(piece), n_gaps))
    for at, size in zip(starts, rng.uniform(*GAP_SPACINGS, n_gaps) * spacing):
        a, b = int(at), int(at + size)
        if at - last >= frame and t[min(a, len(t) - 1)] >= frame and t[min(b, len(t) - 1)] <= t_end - frame:
            keep[a:b] = False
            last = at + size
    padded = np.concatenate([[False], keep, [False]])
    change = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [piece[a:b] for a, b in zip(change[0::2], change[1::2]) if b - a >= 2]
