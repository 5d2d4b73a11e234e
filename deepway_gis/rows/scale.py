"""The field's scale: the resample factor from src px to the network's net px, and the one
value per field through which every metric option is converted to net px (``FieldScale``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import DEFAULT, Config
from ..errors import InputError
from ..field.raster import resample_axis
from ..types import WARNING, FieldInfo, RowSpacing


@dataclass(frozen=True)
class FieldScale:
    """Ground metres per net px of one field: the one value through which every option in
    metres (clearance, row spacing, robot width, turning radius) becomes net px."""

    m_per_px: float

    def __post_init__(self):
        if not (math.isfinite(self.m_per_px) and self.m_per_px > 0):
            raise InputError(f"the ground resolution must be a positive number of metres per px, got {self.m_per_px}")

    def px(self, metres: float) -> float:
        """``metres`` on the ground, in net px."""
        return float(metres) / self.m_per_px

    def metres(self, px: float) -> float:
        """``px`` net px, in metres on the ground."""
        return float(px) * self.m_per_px

    @staticmethod
    def of(spacing: RowSpacing, spacing_m: float, factor: float) -> "FieldScale":
        """The scale of a field whose rows are ``spacing`` src px = ``spacing_m`` metres apart,
        resampled by ``factor`` net px per src px."""
        return FieldScale(spacing_m / (spacing.spacing_px * factor))

def resample_factor(spacing_px: float, target_px: float) -> float:
    """Net px per src px that brings a row spacing of ``spacing_px`` src px to ``target_px``."""
    if not (spacing_px > 0 and target_px > 0):
        raise ValueError(f"row spacings must be positive (got {spacing_px}, {target_px})")
    return float(target_px) / float(spacing_px)


def resample_mask(mask: np.ndarray, factor: float) -> np.ndarray:
    """Resample an (H, W) bool mask from src px to net px: ``net = src * factor`` in
    continuous coordinates (``georef.NetGrid(scale=factor)``), both axes.

    factor < 1 shrinks with a max rule (any occupied src pixel whose centre falls in a net
    pixel makes it occupied, so one-pixel rows survive); factor > 1 grows with nearest
    neighbour. The output has every net pixel that src pixels reach.
    """
    if not factor > 0:
        raise ValueError(f"resample factor must be positive, got {factor}")
    ratio = 1.0 / factor
    out = np.asarray(mask, bool)
    for axis in (0, 1):
        out = resample_axis(out, axis, ratio)
    return out


# One field (a raster of one block, or one block or parcel) larger than this at the network's
# scale is refused: planning it whole takes about PLAN_BYTES_PER_PX (plan.Grid's distance,
# cost and search arrays, order's gradients) on top of the process's PROCESS_MB. Measured
# with /usr/bin/time -v on one-block fields of straight rows: 18.4 M px peak 1417 MB, 24.9 M
# px peak 1729 MB, so 25 M px (5,000 px a side) stay under 2 GB. Larger rasters are planned
# block by block (blocks.find_blocks) or parcel by parcel.
MAX_NET_PIXELS = 25_000_000
PLAN_BYTES_PER_PX = 56
PROCESS_MB = 450


# Rescaling is refused beyond these factors: the mask's rows are then not resolvable (finer)
# or the field holds too few pixels per row spacing to be a mask of rows (coarser).
MAX_UPSCALE = 8.0
MIN_DOWNSCALE = 1 / 32
NO_RESAMPLE_TOLERANCE = 0.02  # a factor within 2 % of 1: the field is used at its own resolution


def field_spacing(info: FieldInfo, config: Config,
                  estimated: RowSpacing | None = None) -> tuple[RowSpacing, float, str]:
    """The field's row spacing: (src px and angle, metres, a note saying where it came from).

    The one place ``--row-spacing`` (``config.row_spacing_m``) is honoured: it wins over the
    estimate (``spacing.estimate_field_row_spacing``, or ``estimated`` when the part planned
    was measured already), whose angle is kept. Every stage that needs a spacing gets it
    from here (the scale, the blocks, the ordering)."""
    from .spacing import estimate_field_row_spacing, given_row_spacing, row_spacing_m

    if estimated is None:
        estimated = estimate_field_row_spacing(info)
    if config.row_spacing_m is None:
        spacing_m = row_spacing_m(info, estimated)
        return estimated, spacing_m, (f"row spacing {spacing_m:.2f} m = {estimated.spacing_px:.1f} px "
                                      "(estimated from the mask)")
    spacing_m = float(config.row_spacing_m)
    return (given_row_spacing(info, estimated, config), spacing_m,
            f"row spacing {spacing_m:.2f} m (--row-spacing; estimated {row_spacing_m(info, estimated):.2f} m)")


def _refuse_resampling(info: FieldInfo, spacing_px: float, target_px: float, finer: str | None = None,
                       coarser: str | None = None) -> None:
    """InputError when rows ``spacing_px`` src px apart need more upsampling than MAX_UPSCALE
    (checked when ``finer``, the hint the message ends with, is given) or more downsampling
    than MIN_DOWNSCALE (when ``coarser`` is)."""
    factor = resample_factor(spacing_px, target_px)
    if finer is not None and factor > MAX_UPSCALE:
        raise InputError(f"{info.path}: rows are {spacing_px:.1f} px apart, much finer than the network's "
                         f"{target_px:.0f} px; refusing to upsample {factor:.0f}x ({finer})")
    if coarser is not None and factor < MIN_DOWNSCALE:
        raise InputError(f"{info.path}: rows are {spacing_px:.0f} px apart, much coarser than the network's "
                         f"{target_px:.0f} px; refusing to downsample {1 / factor:.0f}x ({coarser})")


def check_given_spacing(info: FieldInfo, config: Config) -> None:
    """Before a raster is split into its blocks: a ``--row-spacing`` (config.row_spacing_m)
    that puts the rows beyond the resampling's limits (``choose_scale``) is refused once, for
    the raster, not once per block (a 0.3 m spacing on the sample field gave 23 errors, one a
    block, exit 1), with ``config.target_spacing_px`` as the target."""
    if config.row_spacing_m is None:
        return
    # refused only when beyond the limits whichever way across the rows they run (the most px
    # they can be apart for the upsampling, the fewest for the downsampling)
    hint = f"--row-spacing {config.row_spacing_m:g}: is it in metres?"
    _refuse_resampling(info, config.row_spacing_m / min(info.gsd_x, info.gsd_y), config.target_spacing_px,
                       finer=hint)
    _refuse_resampling(info, config.row_spacing_m / max(info.gsd_x, info.gsd_y), config.target_spacing_px,
                       coarser=hint)


def target_spacing_px(detector, config: Config = DEFAULT) -> float:
    """The row spacing (net px) every field is brought to: the model's own
    (``deepway.target_spacing_px`` in its ONNX metadata), else ``config.target_spacing_px``."""
    return detector.target_spacing_px or config.target_spacing_px


def scale_rule(spacing_px: float, detector, config: Config = DEFAULT) -> float:
    """Net px per src px for rows ``spacing_px`` src px apart: target / measured spacing, for
    every field whatever its resolution (issue 15), the target being the spacing at which the
    model is most accurate (``target_spacing_px``). ``deepway evaluate --scale auto`` calls it
    too."""
    return resample_factor(spacing_px, target_spacing_px(detector, config))


# Rows closer than this in the raster (src px) are warned about: the sample field shrunk to 1 m/px
# (rows 2.9 px apart, broken into dashes) was planned as 185 "lanes" for its 35 without a word
# (a QA review); the public sets' masks are 9-12 px apart, at F = 0.5 about 5.5
COARSE_SPACING_PX = 5.0


def coarse_warning(spacing_px: float, spacing_m: float) -> str | None:
    """A warning for rows fewer than COARSE_SPACING_PX raster px apart (``deepway plan`` and
    ``deepway info``), else None."""
    if spacing_px >= COARSE_SPACING_PX:
        return None
    return (f"rows only {spacing_px:.1f} px apart in the raster ({spacing_m:.2f} m at {spacing_m / spacing_px:.2f} "
            f"m/px): too coarse to tell rows from lanes reliably, the plan may hold lanes that are not there; "
            f"a raster of {spacing_m / COARSE_SPACING_PX:.2f} m/px or finer resolves them")


def choose_scale(info: FieldInfo, detector, config: Config,
                 estimated: RowSpacing | None = None,
                 shape: tuple[int, int] | None = None) -> tuple[RowSpacing, float, float, list[str]]:
    """Row spacing (src px), in metres, and the resample factor (net px per src px).

    Every field is resampled so its rows are ``target_spacing_px(detector)`` net px apart
    (``scale_rule``); within 2 % of 1 the field is used as it is. A spacing in metres outside
    ``config.row_spacing_warn_m`` gets a warning note (``WARNING``).

    estimated: the row spacing measured on the part planned (default: on the whole field);
    shape: (rows, cols) src px of that part (default: the whole field)."""
    spacing, spacing_m, note = field_spacing(info, config, estimated)
    notes = [note]
    lo_m, hi_m = config.row_spacing_warn_m
    if not lo_m <= spacing_m <= hi_m:
        notes.append(f"{WARNING}{info.name}: rows {spacing_m:.2f} m apart, outside the {lo_m:g}-{hi_m:g} m of "
                     "vineyards and orchards: " + ("is --row-spacing right?" if config.row_spacing_m is not None
                                                   else "is the georeference right? (--row-spacing M sets it)"))
    if (coarse := coarse_warning(spacing.spacing_px, spacing_m)) is not None:
        notes.append(f"{WARNING}{info.name}: {coarse}")
    target_px = target_spacing_px(detector, config)
    factor = scale_rule(spacing.spacing_px, detector, config)
    _refuse_resampling(info, spacing.spacing_px, target_px, finer="is --row-spacing right, or is this a mask of rows?",
                       coarser="use --row-spacing")
    lo_m, hi_m = config.row_spacing_refuse_m  # (after the px checks: their message is the one for a raster's px)
    if config.row_spacing_m is None and not lo_m <= spacing_m <= hi_m:
        raise InputError(f"{info.path}: rows {spacing_m:.3g} m apart by its georeference ({spacing_m / spacing.spacing_px:.3g} "
                         f"m/px), outside the {lo_m:g}-{hi_m:g} m any row crop is planted at: is the georeference "
                         "right? (--row-spacing M sets the spacing)")
    height, width = shape or (info.height, info.width)
    net_pixels = width * height * factor * factor
    if net_pixels > MAX_NET_PIXELS:
        def gb(px: float) -> float:
            return (PROCESS_MB * 2**20 + px * PLAN_BYTES_PER_PX) / 2**30

        raise InputError(f"{info.path}: at the network's scale the field is {net_pixels / 1e6:.0f} M px; planning "
                         f"it whole would need about {gb(net_pixels):.1f} GB of memory (deepway plans at most "
                         f"{MAX_NET_PIXELS / 1e6:.0f} M px, {gb(MAX_NET_PIXELS):.1f} GB, at once); split it into "
                         "fields (--fields PARCELS) or crop it")
    if abs(factor - 1) > NO_RESAMPLE_TOLERANCE:
        notes.append(f"rescaled by {factor:.3f} so rows are {target_px:.1f} px apart, the network's most "
                     "accurate spacing")
    else:
        factor = 1.0
    return spacing, spacing_m, factor, notes
