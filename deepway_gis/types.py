"""Plain domain types exchanged by the stages.

Coordinate frames (see ``georef``): every array of points says its frame in its name or
docstring. ``x`` is the column and ``y`` the row; pixel centres are at +0.5.

- ``net px``: the network's grid after rescaling (what ``detect`` sees),
- ``src px``: the raster's own pixels,
- ``crs``: the raster's CRS units,
- ``lonlat``: WGS84, longitude first.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

GROUP_A = 0  # row starts (class 0 in the public datasets)
GROUP_B = 1  # row ends (class 1)
# Notes for the user that start with this are warnings: the CLI shows them even with --quiet
WARNING = "warning: "


@dataclass(frozen=True)
class Detections:
    """Waypoints found by the network.

    xy: (N, 2) float, net px (x = column, y = row) of the image given to the detector.
    conf: (N,) float in [0, 1], the network's confidence P(u).
    """

    xy: np.ndarray
    conf: np.ndarray

    def __len__(self) -> int:
        return len(self.conf)

    @staticmethod
    def empty() -> "Detections":
        return Detections(np.zeros((0, 2), float), np.zeros(0, float))


@dataclass(frozen=True)
class OrderedWaypoints:
    """Waypoints in driving order (A-B-B-A...), in the frame of the mask they were ordered on.

    xy: (N, 2) float px; conf: (N,) confidence (0 for waypoints inserted by refinement);
    group: (N,) int, GROUP_A or GROUP_B; lane: (N,) int, index of the lane (between two
    rows) each waypoint opens or closes, counted across the field.
    left_out: human-readable notes on waypoints or lanes the ordering could not use.
    ignored: notes on detections that belong to no lane and pair with no other end while
    lanes were found (spurious detections): reported, but not a lane left out (a lane
    corridor of the mask that no waypoint opens is reported in ``left_out``).
    """

    xy: np.ndarray
    conf: np.ndarray
    group: np.ndarray
    lane: np.ndarray
    left_out: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.conf)


@dataclass(frozen=True)
class PlannedPath:
    """A coverage path on one mask.

    xy: (M, 2) float px, the polyline the robot drives, in the same frame as ``waypoints``.
    lanes_total: lanes the ordering found; lanes_planned: lanes the path drives.
    left_out: human-readable notes on what was left out (lanes, blocks), empty when complete.
    driven: the ``waypoints.lane`` ids of the lanes the path drives, sorted.
    """

    xy: np.ndarray
    waypoints: OrderedWaypoints
    lanes_total: int
    lanes_planned: int
    left_out: list[str] = field(default_factory=list)
    driven: tuple[int, ...] = ()
    # the lanes left out that have a place: (lane id, (K >= 2, 2) px from one end to the
    # other, the reason), for the ``left_out`` layer (issue 17)
    missed: tuple[tuple[int, np.ndarray, str], ...] = ()
    # the centre line (K >= 2, 2) px of each lane's corridor, by lane id (None: not known),
    # however the lane bends: the lanes and left_out layers are drawn along it
    corridors: tuple = ()
    # the ordering's waypoints of every lane it found, driven or not (None: ``waypoints`` are)
    ordered: OrderedWaypoints | None = None

    @property
    def complete(self) -> bool:
        return not self.left_out

    def left_out_waypoints(self) -> OrderedWaypoints:
        """The detected waypoints of the lanes left out (those of ``missed``), in the ordering's
        order: lane ends the network found that the path does not drive (the waypoints layer
        keeps them, ``driven`` false: a field's waypoints do not depend on the vehicle). An end
        inferred from the corridor alone (confidence 0) is left out with its lane: no path
        confirms it, and on the dev set most lay where a corridor pinched shut mid-lane (5 of 7
        at 0.3 m clearance; the 41 detected ones all lay within 8 px of a label)."""
        wp = self.ordered if self.ordered is not None else self.waypoints
        lanes = {int(lane) for lane, _, _ in self.missed} - {int(lane) for lane in self.driven}
        keep = np.isin(np.asarray(wp.lane, int), sorted(lanes)) & (np.asarray(wp.conf, float) > 0)
        return OrderedWaypoints(np.asarray(wp.xy, float).reshape(-1, 2)[keep], np.asarray(wp.conf, float)[keep],
                                np.asarray(wp.group)[keep], np.asarray(wp.lane, int)[keep])


@dataclass(frozen=True)
class FieldLine:
    """A georeferenced row or lane centre line (issue 19): lonlat (M >= 2, 2) WGS84 longitude,
    latitude, ordered along the row or in driving order; attrs: its attributes (rows:
    row_id, block, length_m, gaps; lanes: lane_id, order, direction, length_m, width_m,
    block)."""

    lonlat: np.ndarray
    attrs: dict


@dataclass(frozen=True)
class FieldPlan:
    """One planned field, georeferenced: what the exporters write.

    path_lonlat: (M, 2) WGS84 longitude, latitude of the path polyline.
    wp_lonlat: (N, 2) WGS84 longitude, latitude of the ordered waypoints; wp_order (N,) int
    from 0, wp_group (N,) str "A"/"B", wp_lane (N,) int, wp_conf (N,) float.
    length_m: geodesic length of the path. attrs: extra attributes carried into every
    feature (e.g. a parcel's id and name). rows, lanes: the row and planned lane centre
    lines (``rows.rowmap``), empty when not computed. left_out_lanes: the lanes left out, from
    one end to the other, with their reason (the ``left_out`` layer).
    """

    name: str
    field_id: str
    path_lonlat: np.ndarray
    wp_lonlat: np.ndarray
    wp_order: np.ndarray
    wp_group: np.ndarray
    wp_lane: np.ndarray
    wp_conf: np.ndarray
    length_m: float
    lanes_total: int
    lanes_planned: int
    left_out: list[str] = field(default_factory=list)
    attrs: dict = field(default_factory=dict)
    rows: list[FieldLine] = field(default_factory=list)
    lanes: list[FieldLine] = field(default_factory=list)
    left_out_lanes: list[FieldLine] = field(default_factory=list)  # lane_id, reason (``PlannedPath.missed``)
    # the waypoints of the lanes left out (``PlannedPath.left_out_waypoints``): lonlat (K, 2),
    # group "A"/"B", lane, confidence; the waypoints layer holds them with ``driven`` false
    left_out_wp_lonlat: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    left_out_wp_group: np.ndarray = field(default_factory=lambda: np.zeros(0, str))
    left_out_wp_lane: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    left_out_wp_conf: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def status(self) -> str:
        """"complete" (every lane planned, nothing left out) or "incomplete": the path layer's
        ``status`` and the preview's title."""
        return "complete" if int(self.lanes_planned) == int(self.lanes_total) and not self.left_out else "incomplete"


@dataclass(frozen=True)
class FieldInfo:
    """What ``field.open_field`` learns from a GeoTIFF's metadata (no pixel data kept).

    transform: rasterio ``Affine`` from src px (continuous, pixel centre at index + 0.5) to
    crs. crs: rasterio ``CRS``. gsd_x / gsd_y: ground metres per raster px along a column step
    (x) and a row step (y) at the field's centre. ground_jacobian: ((e_x, e_y), (n_x, n_y)),
    metres east and north per src px step along x and y at the centre (for lengths in any
    pixel direction). centre_lonlat: WGS84 (lon, lat) of the raster's centre. gsd_note: a
    sentence on scale distortion (Web Mercator), or None. invert: occupied = zero pixels.
    threshold: occupied = values >= threshold (< with invert), for soft masks; rows_value:
    occupied = values equal to it, for classed masks; both None: occupied = non-zero.
    values_note: how the values were read (soft mask thresholded), or None.
    stretch: (x, y) raster px per src px step when the raster's pixels are not square on the
    ground (a geographic CRS's square degrees): ``src px`` are then the px of a virtual grid
    of square ground px over the same extent (``field.raster`` reads it; ``transform``,
    ``width``, ``height`` and ``ground_jacobian`` are the virtual grid's, ``gsd_x`` and
    ``gsd_y`` the raster's own); (1, 1) else. raster_shape: the raster's own (height, width),
    None when it has no stretch. flip_rows: the raster is mirrored on the ground (south-up, a
    geotransform of positive determinant in east/north): its rows are read in reverse (src
    row r is the file's row height - 1 - r; ``transform`` says so), so that every field is seen
    as from above.
    """

    path: str
    name: str
    width: int
    height: int
    count: int
    dtype: str
    crs: object
    crs_name: str
    epsg: int | None
    transform: object
    nodata: float | None
    gsd_x: float
    gsd_y: float
    ground_jacobian: tuple[tuple[float, float], tuple[float, float]]
    centre_lonlat: tuple[float, float]
    gsd_note: str | None = None
    invert: bool = False
    threshold: float | None = None
    rows_value: float | None = None
    values_note: str | None = None
    stretch: tuple[float, float] = (1.0, 1.0)
    raster_shape: tuple[int, int] | None = None
    flip_rows: bool = False

    def metres_per_px(self, angle: float) -> float:
        """Ground metres of one src px step in direction ``angle`` (radians from +x, y down)."""
        (ex, ey), (nx, ny) = self.ground_jacobian
        c, s = np.cos(angle), np.sin(angle)
        return float(np.hypot(ex * c + ey * s, nx * c + ny * s))


@dataclass(frozen=True)
class Occupancy:
    """Occupied and valid fractions of a field mask, and warnings for the user.

    occupied_fraction: occupied / valid pixels; valid_fraction: valid / all pixels;
    sampled: True when the fractions come from a decimated read of a large raster.
    """

    occupied_fraction: float
    valid_fraction: float
    sampled: bool
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class RowSpacing:
    """Row spacing estimated from a mask, in the mask's own pixel grid.

    spacing_px: centre-to-centre distance between neighbouring rows, px.
    angle: direction of the rows, radians from the +x (column) axis towards +y (rows, i.e.
    down), in [-pi/2, pi/2). quality: in [0, 1], how periodic the rows are (normalised
    autocorrelation at one spacing; below about 0.2 the estimate is not trustworthy).
    """

    spacing_px: float
    angle: float
    quality: float


@dataclass(frozen=True)
class TileWindow:
    """One tile of a grid: columns col_off .. col_off + width, rows row_off .. row_off + height."""

    col_off: int
    row_off: int
    width: int
    height: int


# A position in a note (net px), written ``[net X Y]``: the pipeline, which knows the field's
# georeference, rewrites it in the raster's CRS and in lon/lat (``pipeline.place_positions``);
# ``deepway evaluate``, whose masks have none, as "(X, Y) px".
NET_POSITION = r"\[net (-?[0-9.]+) (-?[0-9.]+)\]"


def net_position(xy) -> str:
    return f"[net {float(xy[0]):.1f} {float(xy[1]):.1f}]"
