"""Every tunable of the pipeline, in one place, with where its default comes from.

Paper = DeepWay (Mazzia et al. 2021, ../shared/papers/deepway.tex); follow-up = Salvetti et
al. 2022 (arXiv:2206.11623). "Measured" means chosen from a measurement recorded in the README.
"""

from __future__ import annotations

from dataclasses import dataclass, replace


PAPER_CONF_THRESHOLD = 0.9  # paper, "Path Generation Evaluation": t_c = 0.9


@dataclass(frozen=True)
class Config:
    # --- detect (paper, "Waypoint estimation" and "Path Generation Evaluation") ---
    # t_c. None: the model's own, from its ONNX metadata (``deepway.conf_threshold``, measured when
    # the model was shipped: see README "Model card"), else PAPER_CONF_THRESHOLD
    conf_threshold: float | None = None
    suppression_px: float = 8.0  # d_c: paper, 8 px (net px)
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

    # --- order (paper, "Waypoint Refinement and Path Generation") ---
    hough_threshold: int = 20  # accumulator votes for cv2.HoughLinesP
    hough_min_line_frac: float = 0.05  # min line length, fraction of the image diagonal
    hough_max_gap_px: int = 10  # max gap bridged inside one row
    dbscan_eps_spacings: float = 2.5  # DBSCAN eps in row spacings (a lane end's neighbours)
    dbscan_min_samples: int = 2

    # --- plan (paper eq. 5 and issue 5) ---
    astar_weight: float = 1.2  # w in f = g + w*h; measured: 1.2 halves planning time vs 1.0, same CS
    clearance_m: float = 0.3  # rows are grown by this much: half a typical robot width
    centre_cost: float = 4.0  # extra cost near rows, so lanes are driven on their centre line

    # --- export / missions (issue 6 item 5) ---
    mission_simplify_m: float = 0.1  # Douglas-Peucker tolerance; issue 6: 0.1 m, rows are 2-3 m apart

    # --- blocks and parcels (issue 9) ---
    # Gaps bridged when merging rows into blocks, in row spacings: across the rows 2.5 bridges
    # one missing row (a 2-spacing gap); along the rows 1.5 bridges missing plants but not a
    # headland (tracks between blocks are >= 4 m, about 2 spacings of 2-2.5 m).
    block_gap_across_spacings: float = 2.5
    block_gap_along_spacings: float = 1.5
    block_min_area_m2: float = 100.0  # smaller blocks are dropped: 4 rows of 10 m at 2.5 m
    block_margin_spacings: float = 1.5  # free space around a block/parcel for turns at the row ends

    def with_(self, **changes) -> "Config":
        """A copy with some values changed (None values are ignored)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


DEFAULT = Config()
