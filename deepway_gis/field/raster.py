"""Stage ``field``: open a GeoTIFF occupancy mask, check it, read it by windows.

Frames: windows and arrays are in ``src px`` (the raster's own pixels; rasterio
``Window(col_off, row_off, width, height)``); ``FieldInfo.transform`` maps continuous src px
(pixel centre at index + 0.5) to ``crs``. Occupied = non-zero valid pixels (zero with
``invert``); valid = not nodata and not NaN.

Every problem with the input is an ``InputError`` with one line that names the file.
"""

from __future__ import annotations

import math
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import rasterio
from pyproj.exceptions import ProjError
from rasterio.enums import ColorInterp, MaskFlags, Resampling
from rasterio.errors import NotGeoreferencedWarning, RasterioError, RasterioIOError
from rasterio.transform import Affine
from rasterio.windows import Window

from .. import georef
from ..config import DEFAULT, Config
from ..errors import InputError
from ..options import check_raster_exists, is_gdal_virtual  # (the CLI's too, before rasterio is imported)
from ..types import FieldInfo, Occupancy

MIN_SIDE_PX = 16  # a row-crop mask smaller than this has no room for a few rows
MAX_ABS_LAT = 85.0  # Web Mercator's limit; closer to a pole metres per degree collapse
WEB_MERCATOR_EPSG = (3857, 3785, 900913, 102100, 102113)
STRIP_PIXELS = 1 << 24  # pixels read at once: bounds memory on huge rasters (~16 M)
SAMPLE_MAX_SIDE = 4096  # occupancy of larger rasters is measured on a decimated read
# Mask values (``mask_values``): read on a decimated sample of this side (enough to see the
# grey edges of a JPEG-compressed mask); a mask of 3 to MAX_CLASSES distinct integers is
# classed (0 / 1 / 2 ...), of more, soft (grey levels, probabilities)
VALUES_SAMPLE_SIDE = 1024
MAX_CLASSES = 8
GDAL_CACHE_MB = 128  # GDAL's default (5 % of RAM) doubled the peak memory of a 20k x 20k read
# Pixels whose ground sizes along x and y differ by more than this (a geographic CRS's square
# degrees: 1.41 : 1 at latitude 45) are read on a virtual grid of square ground pixels
# (``FieldInfo.stretch``): the network, the row spacing and the clearance all assume square
# ones (in EPSG:4326 the dev set's spacings came out 3-11 % long, and the clearance was
# 0.21 m along one axis)
ANISOTROPY_TOL = 0.01
# The virtual px is the finer axis's px divided by this (1: the finer axis's own), and the
# rows the grid planner keeps its clearance from cover the raster's px on a grid
# ANISOTROPY_CLEARANCE_REFINE times finer again (``pipeline.grid_source_rows``; a px of that
# grid is a row where it overlaps a raster row px, so the rows are up to one of its px wider
# than the raster's). Measured on the dev set warped to EPSG:4326 at latitude 45 (0.21 x 0.30 m
# px; UTM original 419 of 443 lanes, median 0.29 s a field), 0.3 m clearance, lanes planned /
# found and median seconds a field, (refine, clearance refine): (2, 1) 383 / 446 0.48 s,
# (2, 2) 394 / 446 0.46 s, (2, 4) 393 / 446 0.54 s, (1, 2) 379 / 441 0.32 s, (1, 3) 389 / 441
# 0.36 s, (1, 4) 395 / 441 0.29 s, (1, 6) 390 / 441 0.34 s, (1, 8) 396 / 441 0.37 s
ANISOTROPY_REFINE = 1
ANISOTROPY_CLEARANCE_REFINE = 4


def _fail(path: Path, message: str) -> InputError:
    return InputError(f"{path}: {message}")


def gdal_name(path: Path | str) -> str:
    """The name GDAL opens for ``path``. A virtual name's absolute path loses its second
    slash in a ``Path`` (/vsigzip//data/f.tif.gz becomes /vsigzip/data/f.tif.gz, which GDAL
    reads relative to the working folder): it is put back when only the absolute path exists."""
    name = str(path)
    if not is_gdal_virtual(name):
        return name
    prefix, _, rest = name[1:].partition("/")
    first = rest.split("/", 1)[0]
    if first and not rest.startswith("/") and not Path(first).exists() and Path("/" + first).exists():
        return f"/{prefix}//{rest}"
    return name


def _gzipped(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(2) == b"\x1f\x8b"
    except OSError:
        return False


@contextmanager
def _open(path: Path):
    """rasterio.open with the reasons a file is not a raster turned into InputErrors, and
    GDAL's block cache bounded to GDAL_CACHE_MB while the file is open."""
    virtual = is_gdal_virtual(path)
    check_raster_exists(path)
    if not virtual and path.is_dir():
        raise _fail(path, "is a directory, not a GeoTIFF")
    if not virtual and path.stat().st_size == 0:
        raise _fail(path, "is empty (0 bytes)")
    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB << 20):  # rasterio passes bytes
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", NotGeoreferencedWarning)
                ds = rasterio.open(gdal_name(path))
        except RasterioIOError as exc:
            detail = str(exc).split("\n")[0]
            if virtual and ("No such file" in detail or "does not exist" in detail):
                raise _fail(path, "no such file (GDAL cannot open this virtual file name)") from None
            if not virtual and _gzipped(path):
                raise _fail(path, f"is a gzip file; GDAL reads the raster inside it as /vsigzip/{path}") from None
            if "not recognized as" in detail or "not a supported file format" in detail:
                raise _fail(path, "is not a raster deepway can read (expected a GeoTIFF occupancy mask)") from None
            raise _fail(path, f"cannot be read as a raster (truncated or corrupt?): {detail}") from None
        except (RasterioError, OSError) as exc:
            raise _fail(path, f"cannot be opened: {exc}") from None
        with ds:
            yield ds


def _unit_factor(crs) -> float:
    """Metres per unit of a projected CRS's x axis (1 for metres, 0.3048006 for US feet)."""
    from pyproj import CRS

    return float(CRS.from_user_input(crs).axis_info[0].unit_conversion_factor)


def _ground_jacobian(transform, crs, centre_src: np.ndarray) -> np.ndarray:
    """Metres (east, north) per src px step along x and along y, at ``centre_src``.

    Geodesic: the centre and its neighbours one column and one row away are mapped to lonlat,
    and the WGS84 geodesic between them (distance, azimuth) gives the step on the ground.
    J[:, 0] is the x step and J[:, 1] the y step.
    """
    pts = np.array([centre_src, centre_src + [1.0, 0.0], centre_src + [0.0, 1.0]])
    ll = georef.src_to_lonlat(pts, transform, crs)
    az, dist = georef.geodesic_steps(ll[[0, 0]], ll[[1, 2]])
    az = np.radians(az)
    return np.array([dist * np.sin(az), dist * np.cos(az)])


def _nominal_jacobian(transform, crs) -> np.ndarray:
    """Metres (east, north) per src px step from the affine alone (projected CRSs, grid north
    = north; its lengths are what is used)."""
    k = _unit_factor(crs)
    return k * np.array([[transform.a, transform.b], [transform.d, transform.e]])


def resampled_length(n_in: int, ratio: float) -> int:
    """Output length along an axis of n_in src px when one output px spans ``ratio`` src px."""
    if ratio > 1.0:
        return math.floor((n_in - 0.5) / ratio) + 1
    return max(1, math.ceil(n_in / ratio - 0.5))


def _shrink_starts(n_in: int, ratio: float, n_out: int) -> np.ndarray:
    """First input index of each output pixel when shrinking: input pixel i belongs to the
    output pixel r whose span [r * ratio, (r + 1) * ratio) holds its centre i + 0.5."""
    return np.clip(np.ceil(np.arange(n_out) * ratio - 0.5).astype(np.int64), 0, n_in - 1)


def _or_segments(a: np.ndarray, axis: int, starts: np.ndarray) -> np.ndarray:
    """Logical OR of each segment [starts[r], starts[r + 1]) (the last ends at the array's
    end) along ``axis``. One whole-array gather per position inside a segment: several times
    faster than ``np.logical_or.reduceat``, which reduces segment by segment."""
    if axis == 1 and a.ndim == 2 and a.dtype == bool and a.shape[0] >= 64 and a.size >= 1 << 16:
        # along columns: transposed (OpenCV), shrunk along rows as below, transposed back
        # (13 -> 8 ms on a 2048 x 6400 mask)
        import cv2  # here: this module is imported before every command, cv2 is not needed by most

        flip = cv2.transpose(np.ascontiguousarray(a).view(np.uint8)).view(bool)
        return cv2.transpose(_or_segments(flip, 0, starts).view(np.uint8)).view(bool)
    last = np.maximum(np.append(starts[1:], a.shape[axis]) - 1, starts)
    if axis == 0 and a.ndim == 2 and a.dtype == bool and a.shape[1] >= 64 and a.strides[1] == 1:
        # whole rows: OR-ed 8 px at a time, as uint64 (4x faster on a 41 M px mask); the
        # columns past the last multiple of 8 as bool
        w8 = a.shape[1] - a.shape[1] % 8
        out = np.empty((len(starts), a.shape[1]), bool)
        out[:, :w8] = _or_gathers(a[:, :w8].view(np.uint64), 0, starts, last).view(bool)
        if w8 < a.shape[1]:
            out[:, w8:] = _or_gathers(a[:, w8:], 0, starts, last)
        return out
    return _or_gathers(a, axis, starts, last)


def _or_gathers(a: np.ndarray, axis: int, starts: np.ndarray, last: np.ndarray) -> np.ndarray:
    """``_or_segments``' OR of the segments [starts, last] (inclusive) along ``axis``, one
    whole-array gather per position inside a segment (a bool or uint64 array)."""
    out = np.take(a, starts, axis=axis)
    for k in range(1, int((last - starts).max()) + 1):
        # Shorter segments repeat their last element: OR-ing it again changes nothing.
        out |= np.take(a, np.minimum(starts + k, last), axis=axis)
    return out


def resample_axis(a: np.ndarray, axis: int, ratio: float, n_out: int | None = None) -> np.ndarray:
    """Resample a bool array along one axis; one output px spans ``ratio`` input px.

    Continuous coordinates (pixel centre at index + 0.5) map as ``out = in / ratio``.
    ratio > 1 (shrinking): output pixel r is True if any input pixel whose centre falls in
    [r * ratio, (r + 1) * ratio) is True (a max rule: one-pixel rows survive).
    ratio <= 1 (growing): nearest neighbour, output r takes input floor((r + 0.5) * ratio).
    n_out: the output length (default: every output pixel that input pixels reach).
    """
    n_in = a.shape[axis]
    n_out = resampled_length(n_in, ratio) if n_out is None else int(n_out)
    if ratio > 1.0:
        return _or_segments(a, axis, _shrink_starts(n_in, ratio, n_out))
    idx = np.clip(np.floor((np.arange(n_out) + 0.5) * ratio).astype(np.int64), 0, n_in - 1)
    return np.take(a, idx, axis=axis)


def open_field(path, invert: bool = False, threshold: float | None = None,
               rows_value: float | None = None) -> FieldInfo:
    """Open a GeoTIFF occupancy mask and check what its metadata can tell, and how its values
    say "row" (``mask_values`` on a decimated read: binary, soft, or classed).

    threshold: a soft mask's rows are the values >= it (``--threshold``); rows_value: a
    classed mask's rows are the values equal to it (``--rows-value``).

    Raises InputError for a missing file, a directory, a file that is not a raster, a
    truncated one, an image without georeference, more than one band, a raster without CRS,
    a degenerate geotransform, a raster near a pole, or one smaller than MIN_SIDE_PX.
    """
    path = Path(path)
    with _open(path) as ds:
        width, height, count = ds.width, ds.height, ds.count
        if width < MIN_SIDE_PX or height < MIN_SIDE_PX:
            raise _fail(path, f"is only {width} x {height} px; a field mask needs at least "
                        f"{MIN_SIDE_PX} x {MIN_SIDE_PX} px")
        # a grey band with an alpha band (``gdalwarp -dstalpha``, a clip with an alpha band):
        # the alpha is the mask of valid px (``_classify`` reads it as GDAL's mask band)
        grey_alpha = count == 2 and ds.colorinterp[1] == ColorInterp.alpha
        if count != 1 and not grey_alpha:
            hint = " (an RGB image?)" if count in (3, 4) else ""
            raise _fail(path, f"deepway needs a single-band occupancy mask; {path.name} has "
                        f"{count} bands{hint}")
        crs, transform = ds.crs, ds.transform
        if transform.is_identity and ds.gcps[0]:
            # (gdal_edit.py -a_ullr, the advice below, throws the control points away)
            raise _fail(path, f"is georeferenced by {len(ds.gcps[0])} ground control points, not a "
                        f"geotransform: warp it first (gdalwarp -t_srs EPSG:326NN {path.name} warped.tif, "
                        "the UTM zone of the field)")
        if crs is None:
            what = "has no georeference" if transform.is_identity else "has no CRS"
            raise _fail(path, f"{what}; deepway needs a GeoTIFF with a CRS and a geotransform "
                        "(assign one, e.g. gdal_edit.py -a_srs EPSG:32632 -a_ullr ...)")
        if (why := horizontal_crs_problem(crs)) is not None:
            article = "an" if why[0] in "aeiou" else "a"
            raise _fail(path, f"has {article} {why}; deepway needs a projected or geographic CRS of the ground "
                        "(assign the right one, e.g. gdal_edit.py -a_srs EPSG:32632)")
        if transform.is_identity or not math.isfinite(transform.determinant) or abs(transform.determinant) < 1e-30:
            raise _fail(path, f"has a degenerate geotransform {tuple(transform)[:6]} (zero pixel "
                        "size or no geotransform); deepway needs a valid one")
        try:
            ds.read(1, window=Window(width - 1, height - 1, 1, 1))
        except RasterioError as exc:
            missing = [f for f in list(ds.files)[1:] if not f.startswith("/vsi") and not Path(f).exists()]
            if missing:  # (a VRT whose source is gone said only "See previous exception"; a QA review)
                raise _fail(path, f"reads {len(missing)} source file{'s' if len(missing) > 1 else ''} that "
                            f"{'do' if len(missing) > 1 else 'does'} not exist: {', '.join(missing[:3])}"
                            + (" ..." if len(missing) > 3 else "")) from None
            raise _fail(path, f"cannot be read (truncated or corrupt?): {str(exc).splitlines()[0]}") from None
        nodata = ds.nodata
        dtype = ds.dtypes[0]
        rule = mask_values(path, ds, threshold, rows_value, invert)
        epsg = crs.to_epsg()
        crs_name = _crs_name(crs)

    corners = np.array([[0, 0], [width, 0], [0, height], [width, height], [width / 2, height / 2]], float)
    try:
        ll = georef.src_to_lonlat(corners, transform, crs)
    except ProjError as exc:  # or inf, for coordinates a projection cannot take
        raise _fail(path, f"its coordinates cannot be converted to longitude/latitude ({exc})") from None
    if not np.all(np.isfinite(ll)) or np.any(np.abs(ll[:, 1]) > 90.0):
        raise _fail(path, "its coordinates fall outside the globe: check the CRS and geotransform")
    lat_max = float(np.max(np.abs(ll[:, 1])))
    if lat_max > MAX_ABS_LAT:
        raise _fail(path, f"is near a pole (latitude {lat_max:.2f} deg); deepway supports fields "
                    f"between {MAX_ABS_LAT:g} S and {MAX_ABS_LAT:g} N")

    centre = np.array([width / 2.0, height / 2.0])
    jac = _ground_jacobian(transform, crs, centre)
    # a mirrored raster (south-up: rows run north, or any geotransform of positive
    # determinant on the ground) is read with its rows in reverse, so the network and the
    # planner see the field as from above, as in a north-up raster of the same ground (the
    # network is not mirror-symmetric: a south-up copy planned 6 of 443 lanes fewer)
    flip_rows = bool(jac[0, 0] * jac[1, 1] - jac[0, 1] * jac[1, 0] > 0.0)
    if flip_rows:
        transform = transform @ Affine(1.0, 0.0, 0.0, 0.0, -1.0, float(height))
        jac = jac * np.array([1.0, -1.0])[None, :]
    note = None
    if crs.is_projected:
        nominal = _nominal_jacobian(transform, crs)
        n_x, n_y = np.hypot(*nominal[:, 0]), np.hypot(*nominal[:, 1])
        g_x, g_y = np.hypot(*jac[:, 0]), np.hypot(*jac[:, 1])
        k = n_x / g_x
        if abs(k - 1.0) <= 0.01:
            # the nominal lengths along the geodesic directions (true north: the affine's own
            # axes are grid north, and its y step was read northward, which mirrored the
            # rows' bearing in deepway info: 10.4 deg for the sample's 169.6)
            jac = jac * np.array([n_x / g_x, n_y / g_y])[None, :]
        else:
            which = "Web Mercator" if epsg in WEB_MERCATOR_EPSG else "this projection"
            note = (f"{which} exaggerates lengths by {k:.3f}x at latitude {ll[4, 1]:.2f}: nominal "
                    f"{n_x:.4g} x {n_y:.4g} m/px, true {g_x:.4g} x {g_y:.4g} m/px on the ground (used)")
    gsd_x, gsd_y = float(np.hypot(*jac[:, 0])), float(np.hypot(*jac[:, 1]))
    stretch, raster_shape = (1.0, 1.0), None
    if abs(gsd_x / gsd_y - 1.0) > ANISOTROPY_TOL:
        # square px of the finer axis's size (over ANISOTROPY_REFINE)
        g = min(gsd_x, gsd_y) / ANISOTROPY_REFINE
        kx, ky = gsd_x / g, gsd_y / g  # virtual px per raster px
        raster_shape = (height, width)
        stretch = (1.0 / kx, 1.0 / ky)
        # rounded up: the last raster row and column keep a virtual px's centre (the virtual
        # grid reaches past the raster by less than one px, read as its last px)
        width, height = max(1, math.ceil(width * kx - 1e-6)), max(1, math.ceil(height * ky - 1e-6))
        transform = transform @ Affine.scale(stretch[0], stretch[1])
        jac = jac * np.array([stretch[0], stretch[1]])[None, :]
        pixel_note = (f"pixels {gsd_x:.4g} x {gsd_y:.4g} m on the ground (not square); read as {g:.4g} m squares, "
                      f"{raster_shape[1]} x {raster_shape[0]} -> {width} x {height} px")
        note = pixel_note if note is None else f"{note}; {pixel_note}"
    return FieldInfo(
        path=str(path),
        name=path.stem,
        width=width,
        height=height,
        count=count,
        dtype=dtype,
        crs=crs,
        crs_name=crs_name,
        epsg=epsg,
        transform=transform,
        nodata=None if nodata is None else float(nodata),
        gsd_x=gsd_x,
        gsd_y=gsd_y,
        ground_jacobian=((float(jac[0, 0]), float(jac[0, 1])), (float(jac[1, 0]), float(jac[1, 1]))),
        centre_lonlat=(float(ll[4, 0]), float(ll[4, 1])),
        gsd_note=note,
        invert=invert,
        stretch=stretch,
        raster_shape=raster_shape,
        flip_rows=flip_rows,
        **rule,
    )


def _distinct(values: np.ndarray) -> np.ndarray:
    """The sorted distinct values, as ``np.unique`` gives them: by counting for 8-bit integers
    (0.3 ms against 5 on a 1024 px sample), else ``np.unique``."""
    if values.dtype in (np.uint8, np.int8):
        offset = 128 if values.dtype == np.int8 else 0
        counts = np.bincount((values.astype(np.int16) + offset).ravel() if offset else values.ravel(), minlength=256)
        return (np.flatnonzero(counts) - offset).astype(values.dtype)
    return np.unique(values)


def mask_values(path: Path, ds, threshold: float | None, rows_value: float | None, invert: bool) -> dict:
    """How the values of a mask say "row": the ``threshold`` / ``rows_value`` / ``values_note``
    fields of its FieldInfo, from the distinct valid values of a decimated read (at most
    VALUES_SAMPLE_SIDE px a side, nearest neighbour).

    Binary (two values at most, e.g. 0 / 1 or 0 / 255): occupied = non-zero, as always; two
    values neither of which is zero (20 / 220, 0.1 / 0.9): the larger, half way between
    them, with a note (non-zero was every px: "every valid pixel is occupied"). Soft
    (float values between the integers, or more than MAX_CLASSES distinct values: a
    probability map, a JPEG-compressed mask with grey edges): occupied = values >= the
    threshold, by default half way between the smallest and largest value, with a note.
    Classed (3 to MAX_CLASSES distinct integers, e.g. 0 / 1 / 2): an InputError naming the
    values and ``--rows-value``. An explicit ``rows_value`` (it must occur) or ``threshold``
    is taken as given.
    """
    f = max(ds.width, ds.height) / VALUES_SAMPLE_SIDE
    shape = (max(1, round(ds.height / f)), max(1, round(ds.width / f))) if f > 1 else (ds.height, ds.width)
    data = ds.read(1, out_shape=shape, resampling=Resampling.nearest)
    valid = np.ones(data.shape, bool) if not np.issubdtype(data.dtype, np.floating) else ~np.isnan(data)
    if ds.nodata is not None and not math.isnan(ds.nodata):
        valid &= data != ds.nodata
    if MaskFlags.per_dataset in ds.mask_flag_enums[0]:  # an alpha or internal mask band
        valid &= ds.read_masks(1, out_shape=shape, resampling=Resampling.nearest) > 0
    values = _distinct(data[valid] if not valid.all() else data.ravel())
    shown = ", ".join(f"{v:g}" for v in values[:MAX_CLASSES])
    if rows_value is not None:
        if not np.any(values == rows_value):
            raise _fail(path, f"no pixel has the value {rows_value:g} of --rows-value (values found: {shown}"
                        f"{', ...' if len(values) > MAX_CLASSES else ''})")
        return {"rows_value": float(rows_value)}
    if threshold is not None:
        return {"threshold": float(threshold), "values_note": f"rows = values {'<' if invert else '>='} "
                f"{threshold:g} (--threshold)"}
    if len(values) == 2 and values[0] != 0 and values[1] != 0:
        # two values and neither is zero (20 / 220, a float 0.1 / 0.9): non-zero would be every
        # px; the rows are the larger value, half way as for a soft mask (--invert: the smaller)
        t = float(values[0] + values[1]) / 2
        return {"threshold": t, "values_note": f"two values, {values[0]:g} and {values[1]:g}, neither zero: rows = "
                f"the {'smaller' if invert else 'larger'} (values {'<' if invert else '>='} {t:g}; set --threshold T "
                "or --rows-value V)"}
    if len(values) <= 2:
        return {}
    fractional = np.issubdtype(values.dtype, np.floating) and np.any(values != np.round(values))
    if not fractional and len(values) <= MAX_CLASSES:
        raise _fail(path, f"has {len(values)} distinct values ({shown}), not two: a classed mask? Say which "
                    "value is the rows with --rows-value V (or --threshold T for a soft mask)")
    t = float(values[0] + values[-1]) / 2
    return {"threshold": t, "values_note": f"soft mask ({len(values)} distinct values from {values[0]:g} to "
            f"{values[-1]:g}): rows = values {'<' if invert else '>='} {t:g}, half way (set --threshold T)"}


def _crs_name(crs) -> str:
    """The CRS's name ("WGS 84 / UTM zone 32N"), or for an unnamed one its PROJ string: a
    CRS without an EPSG code was given as its whole WKT, a 3,900-character "one line" in
    messages (a compound CRS, custom units; a QA review)."""
    from pyproj import CRS

    import warnings

    c = CRS.from_user_input(crs)
    if c.name and c.name.lower() != "unknown":
        return c.name
    with warnings.catch_warnings():  # (pyproj: "you will likely lose important projection information")
        warnings.simplefilter("ignore")
        text = c.to_proj4() or c.to_string()
    return text if len(text) <= 120 else text[:117] + "..."


def crs_label(info) -> str:
    """How messages name a field's CRS: "EPSG:32632", or its name when it has no EPSG code."""
    return f"EPSG:{info.epsg}" if info.epsg else info.crs_name


def crs_decimals(info) -> int:
    """Decimals of a position in the field's CRS in messages: 6 in degrees, else to 0.1 m (4
    in km: "424.8, 4950.1" was 100 m)."""
    if getattr(info.crs, "is_geographic", False):
        return 6
    try:
        k = _unit_factor(info.crs)
    except Exception:  # noqa: BLE001 - a unit we cannot read: metres
        k = 1.0
    return max(1, 1 + round(math.log10(k))) if k > 0 else 1


def _classify_values(ds, data: np.ndarray, info: FieldInfo) -> tuple[np.ndarray, np.ndarray]:
    """(occupied, valid) bool arrays from band-1 values: valid = not NaN and not nodata;
    occupied by the field's value rule (FieldInfo: rows_value, threshold, invert)."""
    valid = np.ones(data.shape, bool)
    if np.issubdtype(data.dtype, np.floating):
        valid &= ~np.isnan(data)
    nodata = ds.nodata
    if nodata is not None and not math.isnan(nodata):
        valid &= data != nodata
    if info.rows_value is not None:
        occupied = data == info.rows_value
    elif info.threshold is not None:
        occupied = (data < info.threshold) if info.invert else (data >= info.threshold)
    else:
        occupied = (data == 0) if info.invert else (data != 0)
    return occupied & valid, valid


def _classify(ds, data: np.ndarray, window: Window, info: FieldInfo) -> tuple[np.ndarray, np.ndarray]:
    """(occupied, valid) of one window of band 1, honouring an internal mask band if any."""
    occupied, valid = _classify_values(ds, data, info)
    if MaskFlags.per_dataset in ds.mask_flag_enums[0]:
        valid &= ds.read_masks(1, window=window) > 0
        occupied &= valid
    return occupied, valid


def _read_own(ds, info: FieldInfo, window: Window) -> tuple[np.ndarray, np.ndarray]:
    """(occupied, valid) of ``window`` of the raster's own px (``_classify``), its rows in
    reverse for a mirrored raster (``FieldInfo.flip_rows``: row r is the file's row
    height - 1 - r)."""
    if not info.flip_rows:
        return _classify(ds, ds.read(1, window=window), window, info)
    n = int(window.height)
    flipped = Window(int(window.col_off), ds.height - int(window.row_off) - n, int(window.width), n)
    o, v = _classify(ds, ds.read(1, window=flipped), flipped, info)
    return np.ascontiguousarray(o[::-1]), np.ascontiguousarray(v[::-1])


def _raster_index(info: FieldInfo, window: Window) -> tuple[np.ndarray, np.ndarray]:
    """The raster px under the centre of each src row and column of ``window`` when the
    raster's pixels are not square on the ground (``FieldInfo.stretch``): nearest neighbour."""
    (sx, sy), (h, w) = info.stretch, info.raster_shape

    def axis(start: int, n: int, s: float, size: int) -> np.ndarray:
        i = np.arange(start, start + n, dtype=np.float64)
        return np.clip(np.floor((i + 0.5) * s).astype(np.int64), 0, size - 1)

    return (axis(int(window.row_off), int(window.height), sy, h),
            axis(int(window.col_off), int(window.width), sx, w))


def _read_classified(ds, info: FieldInfo, window: Window) -> tuple[np.ndarray, np.ndarray]:
    """(occupied, valid) of ``window`` (src px) of band 1: read as it is, or on the virtual
    grid of square px when the raster's are not square on the ground (``FieldInfo.stretch``:
    the raster px under each src px's centre; the clearance's rows cover the raster's own px
    instead, ``read_mask_cover``)."""
    if info.raster_shape is None:
        return _read_own(ds, info, window)
    n_r, n_c = int(window.height), int(window.width)
    if n_r <= 0 or n_c <= 0:
        return np.zeros((max(n_r, 0), max(n_c, 0)), bool), np.zeros((max(n_r, 0), max(n_c, 0)), bool)
    rows, cols = _raster_index(info, window)
    src = Window(int(cols[0]), int(rows[0]), int(cols[-1] - cols[0]) + 1, int(rows[-1] - rows[0]) + 1)
    o, v = _read_own(ds, info, src)
    iy, ix = rows - rows[0], cols - cols[0]
    return o[iy][:, ix], v[iy][:, ix]


# A raster of at most this many px is classified once, whole, and kept (the last one): the
# reads of one field (the spacing estimate, the net px mask, the clearance's source rows, the
# vehicle's cover) then slice it instead of opening and decoding the file each time.
FULL_CACHE_PX = 32_000_000
_FULL: dict = {}


def _full_classified(info: FieldInfo):
    """(occupied, valid) of the whole raster (its own px: ``FieldInfo.raster_shape`` when it
    has a stretch), kept for the next call on the same file, version and value rule; None for
    a raster over FULL_CACHE_PX."""
    h, w = (info.height, info.width) if info.raster_shape is None else info.raster_shape
    if w * h > FULL_CACHE_PX:
        return None
    path = Path(info.path)
    if is_gdal_virtual(info.path):  # no local file to stat: keyed by its name
        key = (str(info.path), info.invert, info.threshold, info.rows_value)
    else:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns, info.invert, info.threshold, info.rows_value)
    if key not in _FULL:
        _FULL.clear()
        with _open(path) as ds:
            whole = Window(0, 0, w, h)
            _FULL[key] = _read_own(ds, info, whole)
    return _FULL[key]


@contextmanager
def _strips(info: FieldInfo, own_px: bool = False):
    """A function window -> (occupied, valid) of that window of band 1 (fresh arrays): slices
    of ``_full_classified`` for a small raster, else read from the open file (on the virtual
    grid of square px for a raster whose px are not: ``_read_classified``; with ``own_px``,
    windows of the raster's own px, as they are)."""
    stretched = info.raster_shape is not None and not own_px
    full = _full_classified(info)
    if full is not None:
        def cut(w: Window):
            if stretched:
                rows, cols = _raster_index(info, w)
                return full[0][rows][:, cols], full[1][rows][:, cols]
            rows = slice(int(w.row_off), int(w.row_off) + int(w.height))
            cols = slice(int(w.col_off), int(w.col_off) + int(w.width))
            return full[0][rows, cols].copy(), full[1][rows, cols].copy()

        yield cut
        return
    with _open(Path(info.path)) as ds:
        if stretched:
            yield lambda w: _read_classified(ds, info, w)
        else:
            yield lambda w: _read_own(ds, info, w)


def read_mask(info: FieldInfo, window: Window | None = None, out_shape: tuple[int, int] | None = None,
              ratio: float | None = None):
    """Read (occupied, valid) bool arrays of the field, or of ``window`` (src px).

    ratio: src px per output px, the same on both axes (so ``net = src / ratio`` exactly, as
    ``georef.NetGrid(scale=1 / ratio)`` says); the output shape follows from it. Give either
    ``ratio`` or ``out_shape``.

    out_shape (rows, cols): resample the window to that shape (``scale.resample_axis``):
    smaller than the window, an output pixel is occupied if any src pixel whose centre falls
    in it is occupied (a max rule: thin rows survive) and valid if any is valid; larger,
    nearest neighbour. The window is read in strips of at most STRIP_PIXELS pixels (at
    least one output row) and each strip is resampled before the next is read, so memory
    stays bounded by one strip plus the output, whatever the raster's size.
    """
    path = Path(info.path)
    win = Window(0, 0, info.width, info.height) if window is None else window
    col_off, row_off = int(win.col_off), int(win.row_off)
    width, height = int(win.width), int(win.height)
    if ratio is not None:
        out_shape = (resampled_length(height, ratio), resampled_length(width, ratio))
    out_h, out_w = (height, width) if out_shape is None else (int(out_shape[0]), int(out_shape[1]))
    rx, ry = (ratio, ratio) if ratio is not None else (width / out_w, height / out_h)
    shrink_rows = out_h < height
    n_rows = out_h if shrink_rows else height
    # Strips end on output-row boundaries when shrinking, so each strip is shrunk along y
    # (fast, contiguous) before x.
    # src rows by their centres at ry src px per output row: with ``ratio``, the same on both
    # axes as ``scale.resample_mask`` (not height / out_h, which differs from it by up to a
    # fifth of a src px at the far edge and moved rows against the georeference)
    bounds = np.append(_shrink_starts(height, ry, out_h), height) if shrink_rows else np.arange(height + 1)
    occ = np.empty((n_rows, out_w), bool)
    val = np.empty((n_rows, out_w), bool)
    rows_per_strip = max(1, STRIP_PIXELS // max(1, width))
    try:
        with _strips(info) as classified:
            r = 0
            while r < n_rows:
                e = max(r + 1, int(np.searchsorted(bounds, bounds[r] + rows_per_strip, side="right")) - 1)
                e = min(e, n_rows)
                s0, s1 = int(bounds[r]), int(bounds[e])
                strip = Window(col_off, row_off + s0, width, s1 - s0)
                o, v = classified(strip)
                if shrink_rows:
                    o, v = (_or_segments(a, 0, bounds[r:e] - s0) for a in (o, v))
                if out_w != width:
                    o, v = (resample_axis(a, 1, rx, out_w) for a in (o, v))
                occ[r:e], val[r:e] = o, v
                r = e
    except RasterioError as exc:
        raise _fail(path, f"cannot be read (truncated or corrupt?): {str(exc).splitlines()[0]}") from None
    if out_h > height:
        occ, val = (resample_axis(a, 0, ry, out_h) for a in (occ, val))
    return occ, val


def _cover_ranges(n_in: int, ratio: float, n_out: int, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """First and last input pixel that output pixel k overlaps, when output pixel k spans
    the input interval [offset + k * ratio, offset + (k + 1) * ratio) (any ratio)."""
    k = np.arange(n_out, dtype=np.float64)
    lo = np.floor(offset + k * ratio).astype(np.int64)
    hi = np.ceil(offset + (k + 1) * ratio).astype(np.int64) - 1
    lo = np.clip(lo, 0, n_in - 1)
    return lo, np.clip(np.maximum(hi, lo), 0, n_in - 1)


def _or_ranges(a: np.ndarray, axis: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Logical OR of a[lo[k] .. hi[k]] (inclusive) along ``axis``, for each k."""
    out = np.take(a, lo, axis=axis)
    for d in range(1, int((hi - lo).max(initial=0)) + 1):
        out |= np.take(a, np.minimum(lo + d, hi), axis=axis)
    return out


def read_mask_cover(info: FieldInfo, window: Window | None, out_shape: tuple[int, int],
                    ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """(rows, valid) bool arrays of ``out_shape`` on the grid of ``ratio`` src px per pixel
    (any ratio; output pixel (r, c) spans src [c * ratio, (c + 1) * ratio) x [r * ratio,
    (r + 1) * ratio) of ``window``), both conservative for a vehicle: ``rows`` is True where
    the pixel overlaps any occupied (and valid) src px, so every row pixel's square lies
    inside the True pixels; ``valid`` is True where every src px it overlaps is valid.
    Output pixels past the window's edge overlap nothing: rows False, valid False.

    What the vehicle planner's clearance is measured against (issue 17): the ``net px``
    mask resamples rows by their centres (a row can grow or shrink by a pixel), this grid
    covers them. Read in strips like ``read_mask``: memory is one strip plus the output.
    ``mask_cover`` is the same for a mask in memory."""
    path = Path(info.path)
    win = Window(0, 0, info.width, info.height) if window is None else window
    col_off, row_off = int(win.col_off), int(win.row_off)
    width, height = int(win.width), int(win.height)
    # the src px read and covered, or, for a raster whose px are not square on the ground, the
    # raster's own px under the window (the virtual grid's px cover them already: covering
    # those would widen the rows twice): src px [c * ratio, (c + 1) * ratio) of the window is
    # raster px [x0 + c * ratio * sx, ...)
    (sx, sy), stretched = info.stretch, info.raster_shape is not None
    c0, r0, origin, extent = col_off, row_off, (0.0, 0.0), (height, width)
    if stretched:
        (h_r, w_r), y0, x0 = info.raster_shape, row_off * sy, col_off * sx
        r0, c0 = min(h_r - 1, max(0, math.floor(y0))), min(w_r - 1, max(0, math.floor(x0)))
        origin = (y0 - r0, x0 - c0)
        # (past the window's last output px, which reaches under ratio src px beyond it)
        extent = (min(h_r - r0, math.ceil(origin[0] + (height + ratio) * sy) + 1),
                  min(w_r - c0, math.ceil(origin[1] + (width + ratio) * sx) + 1))
    try:
        with _strips(info, own_px=True) as classified:
            def read(s0: int, s1: int) -> tuple[np.ndarray, np.ndarray]:
                return classified(Window(c0, r0 + s0, extent[1], s1 - s0))

            return _cover(read, height, width, out_shape, ratio, (sy, sx), origin, extent)
    except RasterioError as exc:
        raise _fail(path, f"cannot be read (truncated or corrupt?): {str(exc).splitlines()[0]}") from None


def mask_cover(occupied: np.ndarray, valid: np.ndarray | None, out_shape: tuple[int, int],
               ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """``read_mask_cover`` of a src px mask in memory: occupied (H, W) bool, valid (H, W) bool
    or None (every px mapped); the same covering, strip by strip (``deepway evaluate``, whose
    masks are arrays, measures the vehicle's clearance against the rows as ``deepway plan``)."""
    occupied = np.asarray(occupied, bool)
    height, width = occupied.shape

    def read(s0: int, s1: int) -> tuple[np.ndarray, np.ndarray]:
        v = np.ones((s1 - s0, width), bool) if valid is None else np.asarray(valid[s0:s1], bool)
        return occupied[s0:s1], v

    return _cover(read, height, width, out_shape, ratio)


def _cover(read, height: int, width: int, out_shape: tuple[int, int], ratio: float,
           stretch: tuple[float, float] = (1.0, 1.0), origin: tuple[float, float] = (0.0, 0.0),
           extent: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The covering of ``read_mask_cover`` for a src grid of height x width px, read from an
    input grid whose (occupied, valid) rows s0 .. s1 - 1 ``read(s0, s1)`` gives: the src grid
    itself, or (``stretch``, (y, x) input px per src px; ``origin``, the window's corner in
    input px; ``extent``, the input's (rows, cols)) the raster's own px under it."""
    out_h, out_w = int(out_shape[0]), int(out_shape[1])
    (ky, kx), (oy, ox) = stretch, origin
    in_h, in_w = (height, width) if extent is None else extent
    # output pixels that start inside the window (the rest overlap nothing)
    n_h = min(out_h, max(0, math.ceil(height / ratio)))
    n_w = min(out_w, max(0, math.ceil(width / ratio)))
    rows = np.zeros((out_h, out_w), bool)
    valid = np.zeros((out_h, out_w), bool)
    if n_h == 0 or n_w == 0:
        return rows, valid
    rlo, rhi = _cover_ranges(in_h, ratio * ky, n_h, oy)
    clo, chi = _cover_ranges(in_w, ratio * kx, n_w, ox)
    per_strip = max(1, int(STRIP_PIXELS // max(1, in_w) / max(ratio * ky, 1.0)))  # output rows at once
    for k0 in range(0, n_h, per_strip):
        k1 = min(n_h, k0 + per_strip)
        s0, s1 = int(rlo[k0]), int(rhi[k1 - 1]) + 1
        o, v = read(s0, s1)
        o = o & v
        o = _or_ranges(_or_ranges(o, 1, clo, chi), 0, rlo[k0:k1] - s0, rhi[k0:k1] - s0)
        bad = _or_ranges(_or_ranges(~v, 1, clo, chi), 0, rlo[k0:k1] - s0, rhi[k0:k1] - s0)
        rows[k0:k1, :n_w], valid[k0:k1, :n_w] = o, ~bad
    return rows, valid


def sample_shape(info: FieldInfo, max_side: int | None = None) -> tuple[int, int]:
    """(rows, cols) of a decimated read of the whole field whose longer side is <= max_side
    (default SAMPLE_MAX_SIDE)."""
    f = max(info.width, info.height) / (SAMPLE_MAX_SIDE if max_side is None else max_side)
    if f <= 1:
        return info.height, info.width
    return max(1, round(info.height / f)), max(1, round(info.width / f))


# Pixel axes further than this from square on the ground (degrees) are warned about (3 deg: up
# to 2.6 % short, 8 mm of a 0.3 m clearance; LAEA Europe, EPSG:3035, is 1.3 deg off at 25 E 38 N)
SHEAR_WARN_DEG = 3.0


def shear_warning(info: FieldInfo) -> str | None:
    """A warning when the raster's pixel axes are not perpendicular on the ground (a sheared
    geotransform, a rotated one in degrees, or a projection far from conformal there): the
    planner's distances, the clearance's among them, are measured as if they were, and can be
    short by up to 1 - sqrt(1 - sin(shear)) (a 20 deg shear: 0.25 m kept for 0.30; a QA review)."""
    (ex, ey), (nx, ny) = info.ground_jacobian
    cos = (ex * ey + nx * ny) / max(math.hypot(ex, nx) * math.hypot(ey, ny), 1e-300)
    shear = math.degrees(math.asin(min(1.0, abs(cos))))
    if shear <= SHEAR_WARN_DEG:
        return None
    short = 100.0 * (1.0 - math.sqrt(max(0.0, 1.0 - math.sin(math.radians(shear)))))
    return (f"its pixel axes are {90 - shear:.1f} deg apart on the ground, not 90 (a sheared geotransform or a "
            f"projection that is not conformal here): distances, the clearance among them, can be up to "
            f"{short:.0f} % short; warp it first for an exact clearance (gdalwarp -t_srs to a UTM zone)")


def horizontal_crs_problem(crs) -> str | None:
    """None for a CRS that places pixels on the ground (projected or geographic, alone or in
    a compound CRS), else what it is ("geocentric CRS (EPSG:4978)"): a geocentric raster's X
    and Y were read as map coordinates and described in nonsense, a vertical one could not
    be read back (a QA review)."""
    from pyproj import CRS

    try:
        c = CRS.from_user_input(crs)
    except Exception:  # noqa: BLE001 (left to the conversion to lon/lat, which says why)
        return None
    if c.is_projected or c.is_geographic:
        return None
    label = f" (EPSG:{c.to_epsg()})" if c.to_epsg() else f" ({c.name})"
    kind = "geocentric CRS" if c.is_geocentric else "vertical CRS" if c.is_vertical else c.type_name[:1].lower() + c.type_name[1:]
    return kind + label


def _value_rule(info: FieldInfo) -> tuple[str, str, str]:
    """(free, occupied, advice): what a free and an occupied pixel's value is under the way
    the mask is read (non-zero, ``--threshold``, ``--rows-value``), and what to try when it
    looks inverted (``--rows-value`` takes no ``--invert``; a threshold may be wrong)."""
    if info.rows_value is not None:
        return (f"not {info.rows_value:g}", f"{info.rows_value:g}",
                "another --rows-value (the value of the rows' pixels)")
    if info.threshold is not None:
        below, above = f"below {info.threshold:g}", f"{info.threshold:g} or more"
        free, occupied = (above, below) if info.invert else (below, above)
        return free, occupied, "another --threshold, or " + ("no --invert" if info.invert else "--invert")
    free, occupied = ("non-zero", "zero") if info.invert else ("zero", "non-zero")
    return free, occupied, "without --invert" if info.invert else "with --invert"


def check_occupancy(info: FieldInfo, config: Config = DEFAULT) -> Occupancy:
    """Occupied and valid fractions of the whole field, and warnings.

    Rasters up to SAMPLE_MAX_SIDE px a side are counted exactly (read in strips); larger ones
    on a nearest-neighbour decimated read (an unbiased sample of the pixels, used only for
    these fractions, never as the mask). Raises InputError when no pixel is valid, none is
    occupied, or every valid pixel is occupied; warns when occupied pixels are more than
    ``config.inverted_warn_fraction`` of the valid ones (the mask looks inverted).
    """
    path = Path(info.path)
    shape = sample_shape(info)
    sampled = shape != (info.height, info.width)
    n_valid = n_occ = 0
    total = shape[0] * shape[1]
    try:
        with _open(path) as ds:
            if sampled:
                data = ds.read(1, out_shape=shape, resampling=Resampling.nearest)
                o, v = _classify_values(ds, data, info)
                if MaskFlags.per_dataset in ds.mask_flag_enums[0]:
                    v &= ds.read_masks(1, out_shape=shape, resampling=Resampling.nearest) > 0
                    o &= v
                n_valid, n_occ = int(v.sum()), int(o.sum())
            elif (full := _full_classified(info)) is not None:
                n_valid, n_occ = int(np.count_nonzero(full[1])), int(np.count_nonzero(full[0]))
                total = full[1].size  # the raster's own px (not the virtual grid's, if stretched)
            else:
                rows_per_strip = max(1, STRIP_PIXELS // info.width)
                for s0 in range(0, info.height, rows_per_strip):
                    strip = Window(0, s0, info.width, min(info.height, s0 + rows_per_strip) - s0)
                    o, v = _read_classified(ds, info, strip)
                    n_valid += int(v.sum())
                    n_occ += int(o.sum())
    except RasterioError as exc:
        raise _fail(path, f"cannot be read (truncated or corrupt?): {str(exc).splitlines()[0]}") from None
    if n_valid == 0:
        raise _fail(path, "has no valid pixels (every pixel is nodata or NaN)")
    free, occupied, flip = _value_rule(info)
    # one value valid and a nodata declared: the other value may be the nodata (0 / 1 with
    # nodata 0, from gdal_translate -a_nodata 0); --invert then only moves the error, and the
    # two messages sent the user back and forth (a QA review)
    nodata = (f"; the raster declares nodata {info.nodata:g}, which may be the value of the "
              f"{'rows' if n_occ == 0 else 'ground'}: unset it (gdal_edit.py -unsetnodata {path.name})"
              if info.nodata is not None and np.isfinite(info.nodata) else None)
    if n_occ == 0:
        hint = nodata or ("; if rows are 0 and background non-zero, use --invert" if flip == "with --invert" else "")
        raise _fail(path, f"has no occupied pixels (every valid pixel is {free}){hint}")
    if n_occ == n_valid:
        raise _fail(path, f"every valid pixel is occupied ({occupied}); an occupancy mask needs "
                    f"rows and free space between them" + (nodata or f" (inverted? try {flip})"))
    frac = n_occ / n_valid
    warns = []
    if frac > config.inverted_warn_fraction:
        warns.append(f"{info.name}: {frac:.0%} of the valid pixels are occupied; the mask looks "
                     f"inverted (rows should be the minority): try {flip}")
    return Occupancy(occupied_fraction=frac, valid_fraction=n_valid / total, sampled=sampled, warnings=warns)
