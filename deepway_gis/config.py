"""Every tunable of the pipeline, in one place, with where its default comes from.

Paper = DeepWay (Mazzia et al. 2021, ../shared/papers/deepway.tex); follow-up = Salvetti et
al. 2022 (arXiv:2206.11623). "Measured" means chosen from a measurement recorded in the README.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from .robot import Robot


PAPER_CONF_THRESHOLD = 0.9  # paper, "Path Generation Evaluation": t_c = 0.9
PAPER_SUPPRESSION_PX = 8.0  # paper, "Waypoint estimation": d_c = 8 px (net px)
# The public 800 px sets have no georeference: their mean ground resolution (m per px) is the
# satellite set's, 0.243 m (../shared/datasets/README.md), used by ``deepway evaluate`` to plan
# with the same clearance in metres as ``deepway plan``.
PUBLIC_SET_M_PER_PX = 0.243


PLANNERS = ("grid", "vehicle")
ORDERINGS = ("corridors", "clusters")


@dataclass(frozen=True)
class Config:
    # --- detect (paper, "Waypoint estimation" and "Path Generation Evaluation") ---
    # t_c and d_c. None: the model's own, from its ONNX metadata (``deepway.conf_threshold``,
    # measured when the model was shipped: see README "Model card"; ``deepway.suppression_px``),
    # else the paper's (PAPER_CONF_THRESHOLD, PAPER_SUPPRESSION_PX). ``resolve_thresholds`` is the rule.
    conf_threshold: float | None = None
    suppression_px: float | None = None
    k: int = 8  # network stride; paper, 800 px input -> 100 x 100 grid

    # --- scale / tiling (issue 6) ---
    # net px per tile side: the network is fully convolutional, so a tile only bounds memory
    # (about 60 MB of activations at 1024 px); fields up to this size run in one pass
    tile_px: int = 1024
    tile_overlap_px: int = 128  # overlap between tiles: > 2 d_c plus several row spacings of context
    row_spacing_m: float | None = None  # None: estimate from the mask
    # every field is resampled so its rows are this many net px apart, for a model whose ONNX
    # metadata has no deepway.target_spacing_px. Measured for the shipped model (README "Model
    # card"; benchmarks/target_spacing.py on 30 + 30 of our validation fields, seeds 901 / 902):
    # AP at 1/8, 1/4, 1/2 spacing 0.825 / 0.964 / 0.974 at 10 px, 0.887 / 0.963 / 0.965 at 12,
    # 0.883 / 0.947 / 0.950 at 14, 0.847 / 0.909 / 0.914 at 16, 0.671 / 0.724 / 0.736 at 20
    target_spacing_px: float = 12.0
    # a row spacing outside this many metres gets a warning: vineyards are 1.5-3.5 m apart,
    # orchards 3-8 m (issue 15)
    row_spacing_warn_m: tuple[float, float] = (0.8, 12.0)
    # an estimated row spacing outside this many metres is refused (exit 2, before any work):
    # the georeference is wrong (a pixel size of 1e-6 m planned 0.3 m of clearance as 300,000
    # px, a MemoryError of 5.7 TiB; 1e-4 m ran for minutes: a QA review); the upper bound is
    # --row-spacing's own
    row_spacing_refuse_m: tuple[float, float] = (0.1, 50.0)
    # warn "mask looks inverted" above this occupied share of valid pixels; measured: rows
    # are 1.3-22 % of the pixels on the public datasets, their inverse 78-99 %
    inverted_warn_fraction: float = 0.6
    # how mask values say "row" (issue 15; ``field.mask_values``): None = non-zero for a
    # binary mask, half way between the smallest and largest value for a soft one
    # (``--threshold``); rows_value: the rows' value in a classed mask (``--rows-value``)
    mask_threshold: float | None = None
    rows_value: float | None = None

    # --- gaps in rows (issue 15, ``gaps.bridge_gaps``): gaps along a row shorter than max_gap_m
    # (``--max-gap``; None: max_gap_spacings row spacings) are bridged before detection and
    # ordering; longer ones stay row ends (cross-row passages)
    max_gap_m: float | None = None
    max_gap_spacings: float = 1.5
    # measured (README "Any resolution"; deepway evaluate --max-gap-spacings G, F = 1): satellite
    # (30) CS 0.986 at 0 and 0.990 at 1.5; satellite_curved_dev (20) 0.610 at 0, 0.586 at 1.0,
    # 0.541 at 1.5; our generated gaps (up to 1.4 spacings) need 1.5: kept, curved fields pay

    # detections kept per row spacing squared of the field (net px area / spacing^2); more are
    # noise (grey or JPEG-compressed masks): the most confident are kept, with a warning.
    # Measured: 0.014-0.062 on the sample fields and synthetic fields of 300-800 px (issue 18)
    max_detections_per_spacing2: float = 0.25
    min_detections_cap: int = 64  # never fewer than this are kept (fields of a few rows)

    # --- order ---
    # "corridors" (issue 16, order.corridors): lanes are the mask's free corridors between
    # neighbouring rows, detections matched to their ends, driven lane by neighbouring lane.
    # Measured with evaluate's pipeline planner (shipped model), clusters -> corridors:
    # satellite_curved_dev CS 0.571 -> 0.958 (complete plans 4 -> 19 of 20), satellite
    # 0.950 -> 0.993 (70 -> 97 of 100). "clusters": the paper's
    # pipeline below (order.lanes: Hough angle, DBSCAN, A/B groups), also the fallback on a
    # mask with no corridor or no detection at any corridor end.
    ordering: str = "corridors"
    # The planner. "grid": the A* path on the rows grown by the clearance (lanes on their centre
    # line, the clearance never reduced), the default. "vehicle" (issue 17, vehicle.coverage):
    # the drivable path of ``robot`` (smooth lanes, turns of its radius, clearance to row pixel
    # edges), chosen by ``deepway plan`` when any vehicle option is given. Measured with deepway
    # evaluate on satellite_curved_dev (corridors ordering, shipped model, native scale, no gap
    # bridging): grid CS 0.890 (3 of 20 incomplete), vehicle CS 0.757 (10 incomplete: "no centre
    # line keeps the clearance" of a 0.6 m vehicle in the masks' narrowest lanes), and the
    # vehicle planner takes about 7x the grid planner's planning CPU (session 5, the sample field
    # for a 1 m car); so it is not the default yet.
    planner: str = "grid"
    # (paper, "Waypoint Refinement and Path Generation")
    hough_threshold: int = 20  # accumulator votes for cv2.HoughLinesP
    hough_min_line_frac: float = 0.05  # min line length, fraction of the image diagonal
    hough_max_gap_px: int = 10  # max gap bridged inside one row
    dbscan_eps_spacings: float = 2.5  # DBSCAN eps in row spacings (a lane end's neighbours)
    dbscan_min_samples: int = 2

    # --- plan (paper eq. 5 and issue 5) ---
    astar_weight: float = 1.2  # w in f = g + w*h; measured: 1.2 halves planning time vs 1.0, same CS
    # the vehicle (issue 17; defaults and their sources in vehicle/robot.py): its clearance
    # from row pixel edges (0.3 m: half the default 0.6 m width) is a guarantee, and its
    # turning radius shapes the headland turns
    robot: Robot = field(default_factory=Robot)
    centre_cost: float = 4.0  # extra cost near rows, so lanes are driven on their centre line
    # ground within this many metres of the rows that the vehicle may drive although it is
    # nodata or off the raster (or the block's window): the headland the mask does not map
    # (issue 17, ``--headland M``); 0: only mapped ground is drivable. The vehicle planner's.
    headland_m: float = 0.0

    # --- export / missions (issue 6 item 5) ---
    mission_simplify_m: float = 0.1  # Douglas-Peucker tolerance; issue 6: 0.1 m, rows are 2-3 m apart
    # lateral tolerance of a planned field's missions (lanes and turns), issue 17: 0.05 m;
    # the path keeps the clearance plus this on curves, so the simplified mission keeps it
    mission_tolerance_m: float = 0.05
    # most items a mission may hold: MAVLink's mission count is a uint16 (issue 17)
    mission_max_items: int = 65535

    # --- blocks and parcels (issue 9) ---
    # Gaps bridged when merging rows into blocks, in row spacings: across the rows 2.5 bridges
    # one missing row (a 2-spacing gap); along the rows 1.5 bridges missing plants but not a
    # headland (tracks between blocks are >= 4 m, about 2 spacings of 2-2.5 m).
    block_gap_across_spacings: float = 2.5
    block_gap_along_spacings: float = 1.5
    block_min_area_m2: float = 100.0  # smaller blocks are dropped: 4 rows of 10 m at 2.5 m
    block_margin_spacings: float = 1.5  # free space around a block/parcel for turns at the row ends

    # --- row map: row and lane centre lines (issue 19) ---
    # centre lines are sampled every half spacing (1.3-1.5 m on vineyards). Measured on the
    # fields of tests/test_rowmap.py: a quarter spacing leaves lane centres up to 0.45 px off
    # (thin rows drawn at an angle are staircases), a half 0.27 px; one spacing is no better
    # on straight rows and worse on arcs
    rowmap_step_spacings: float = 0.5
    # shorter components (along their axis) are specks, not rows: synth draws no row shorter
    # than MIN_ROW_PX (24 px, about two spacings) and cuts row ends by at most 2.7 spacings
    row_min_length_spacings: float = 1.0
    # guidance lines: a lane whose centre line stays this close to its chord is written as an AB
    # line (two points), else as a curve; issue 19 asks centre lines to 0.1 m
    guidance_straight_tolerance_m: float = 0.1

    def __post_init__(self) -> None:
        # the names the stages branch on (a library caller's "bogus" planner ran the grid
        # planner without a word; a QA review); the numbers are checked before any work, by
        # the CLI's options and by ``options.check_config`` (``plan_field``, ``evaluate_dataset``)
        for name, allowed in (("planner", PLANNERS), ("ordering", ORDERINGS)):
            if getattr(self, name) not in allowed:
                from .errors import InputError

                raise InputError(f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")

    def with_(self, **changes) -> "Config":
        """A copy with some values changed (None values are ignored)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


DEFAULT = Config()


def resolve_thresholds(config: Config, model_conf: float | None = None,
                       model_suppression: float | None = None) -> Config:
    """The one rule for t_c and d_c: an explicit option (``config``) > the model's metadata >
    the paper's default. Returns ``config`` with both set."""

    def pick(option, model, paper):
        return float(option if option is not None else model if model is not None else paper)

    return replace(config, conf_threshold=pick(config.conf_threshold, model_conf, PAPER_CONF_THRESHOLD),
                   suppression_px=pick(config.suppression_px, model_suppression, PAPER_SUPPRESSION_PX))
