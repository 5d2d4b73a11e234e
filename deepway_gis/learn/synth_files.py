"""Synthetic fields as files: the public dataset format (imgN.png masks + waypoints.csv) and
georeferenced GeoTIFFs, written by ``deepway synth`` (the fields come from ``synth``)."""

from __future__ import annotations

import math

from dataclasses import dataclass

import numpy as np

from .synth import GAP_RATE, P_ROW_CUT, PLACEMENTS, generate_field

# Plausible vineyard locations (lon, lat, WGS84) to place a georeferenced field in a CRS: the
# first one inside the CRS's area of use is taken (Piedmont, Livermore Valley, Napa, Bordeaux,
# Rioja, Douro, Mosel, Mendoza, Barossa, Yarra Valley, Marlborough, Stellenbosch).
VINEYARDS_LONLAT = (
    (8.05, 44.70),
    (-121.77, 37.66),
    (-122.30, 38.40),
    (-0.50, 44.90),
    (-2.45, 42.45),
    (-7.80, 41.15),
    (6.95, 49.95),
    (-68.85, -33.00),
    (138.95, -34.50),
    (145.50, -37.70),
    (173.90, -41.50),
    (18.86, -33.93),
)


def field_location(crs: str) -> tuple[float, float]:
    """A plausible vineyard (lon, lat) inside the area of use of ``crs`` (any pyproj string)."""
    from pyproj import CRS

    aou = _parse_crs(crs, CRS).area_of_use
    if aou is None:
        return VINEYARDS_LONLAT[0]
    for lon, lat in VINEYARDS_LONLAT:
        if aou.west <= lon <= aou.east and aou.south <= lat <= aou.north:
            return lon, lat
    return (aou.west + aou.east) / 2, (aou.south + aou.north) / 2


SCALE_TOLERANCE = 0.01  # a projection's scale at the field beyond 1 +- this is corrected for


def geotiff_transform(crs: str, gsd_m: float, height: int, width: int, centre_lonlat=None):
    """(rasterio Affine, (lon, lat)) putting a ``height`` x ``width`` raster of ``gsd_m`` m px
    centred on ``centre_lonlat`` (WGS84; default ``field_location(crs)``) in ``crs``.

    Projected CRSs get square pixels of gsd_m metres in the CRS's own unit (US survey feet
    included); a geographic CRS gets degrees, one gsd_m east and one north at the centre.
    """
    from pyproj import CRS, Geod, Transformer
    from rasterio.transform import Affine

    crs_obj = _parse_crs(crs, CRS)
    lon, lat = centre_lonlat if centre_lonlat is not None else field_location(crs)
    if crs_obj.is_geographic:
        geod = Geod(ellps="WGS84")
        east_lon, _, _ = geod.fwd(lon, lat, 90.0, gsd_m)
        _, north_lat, _ = geod.fwd(lon, lat, 0.0, gsd_m)
        px_x, px_y = east_lon - lon, north_lat - lat
    else:
        from pyproj import Proj

        unit_m = crs_obj.axis_info[0].unit_conversion_factor
        px_x = px_y = gsd_m / unit_m
        # a projection whose scale at the field is far from 1 (Web Mercator: 1 / cos(lat), 1.41
        # at 45 deg) gets px of gsd_m on the ground, not in its units (it wrote 0.178 m px for
        # --gsd 0.25); UTM and other map grids (within 0.1 %) keep gsd_m in their units
        try:
            k = math.sqrt(Proj(crs_obj).get_factors(lon, lat).areal_scale)
        except Exception:  # noqa: BLE001 (a projection pyproj cannot give factors for)
            k = 1.0
        if math.isfinite(k) and k > 0 and abs(k - 1.0) > SCALE_TOLERANCE:
            px_x = px_y = px_x * k
    cx, cy = Transformer.from_crs("EPSG:4326", crs_obj, always_xy=True).transform(lon, lat)
    affine = Affine(px_x, 0.0, cx - width / 2 * px_x, 0.0, -px_y, cy + height / 2 * px_y)
    return affine, (lon, lat)


def write_geotiff(
    path,
    mask: np.ndarray,
    crs: str = "EPSG:32632",
    gsd_m: float = 0.25,
    centre_lonlat: tuple[float, float] | None = None,
    overwrite: bool = False,
) -> None:
    """Write a mask (bool, True = row) as a georeferenced single-band uint8 GeoTIFF: 1 = row,
    0 = background, DEFLATE, tiled 256 x 256, centred on ``centre_lonlat`` (WGS84) in ``crs``."""
    import rasterio

    from ..atomic import atomic_path

    height, width = mask.shape
    affine, _ = geotiff_transform(crs, gsd_m, height, width, centre_lonlat)
    profile = dict(
        driver="GTiff", height=height, width=width, count=1, dtype="uint8", crs=crs,
        transform=affine, compress="deflate", tiled=True, blockxsize=256, blockysize=256,
    )
    with atomic_path(path, overwrite) as tmp, rasterio.open(tmp, "w", **profile) as dst:
        dst.write(mask.astype(np.uint8)[None])


def _parse_crs(crs: str, crs_class):
    from pyproj.exceptions import CRSError

    from ..errors import InputError

    try:
        parsed = crs_class.from_user_input(crs)
    except CRSError:
        raise InputError(f"unknown CRS {crs!r} (give e.g. EPSG:32632)") from None
    if not (parsed.is_projected or parsed.is_geographic):  # (EPSG:4978 wrote X, Y as map coordinates)
        raise InputError(f"--crs {crs} is a {parsed.type_name}, not a projected or geographic CRS (give e.g. EPSG:32632)")
    return parsed


@dataclass(frozen=True)
class SynthOptions:
    """What ``write_dataset`` writes besides the public format's PNGs and waypoints.csv."""

    size: int = 800
    curved: bool = False
    placement: str = "followup"
    geotiff: bool = False
    preview: bool = False
    crs: str = "EPSG:32632"
    gsd_m: float = 0.25
    row_cut_rate: float = P_ROW_CUT
    gap_rate: float = GAP_RATE
    shapes: bool = False


# A field image's side: 64 px holds a few rows; at 30,000 px the generator used 13 GB (about
# 15 bytes per px), so 8,192 px (about 1 GB) is the largest.
MIN_SIZE_PX, MAX_SIZE_PX = 64, 8192


def write_dataset(
    out_dir,
    n: int,
    seed: int,
    options: SynthOptions = SynthOptions(),
    overwrite: bool = False,
    workers: int = 2,
    progress=None,
) -> float:
    """Generate fields 0 .. n-1 of ``seed`` into ``out_dir`` in the public dataset format.

    Writes imgN.png (rows 0, background 255), waypoints.csv and synth.json (the arguments,
    so the set can be regenerated); with ``options.geotiff``
    imgN.tif (see ``write_geotiff``), with ``options.preview`` preview/imgN.png. Refuses a
    non-empty folder unless ``overwrite`` (then the earlier dataset's images this one does not
    rewrite are removed, ``_remove_stale``, so the folder stays one consistent dataset). ``progress(done)`` is called after each field. Returns the
    seconds it took.
    """
    import json
    import os
    import time
    from dataclasses import asdict
    from multiprocessing import get_context
    from pathlib import Path

    from ..atomic import write_text
    from .dataset import write_waypoints_csv
    from ..errors import OutputError

    if options.placement not in PLACEMENTS:
        raise OutputError(f"placement must be one of {', '.join(PLACEMENTS)}")
    if n < 1:
        raise OutputError(f"--n must be at least 1, got {n}")
    if not MIN_SIZE_PX <= options.size <= MAX_SIZE_PX:
        raise OutputError(f"--size must be {MIN_SIZE_PX} to {MAX_SIZE_PX} px, got {options.size}")
    if seed < 0:
        raise OutputError(f"--seed must be 0 or more, got {seed}")
    if not 0.0 <= options.row_cut_rate <= 1.0:
        raise OutputError(f"--row-cut-rate must be at least 0 and at most 1, got {options.row_cut_rate}")
    if not (math.isfinite(options.gap_rate) and 0.0 <= options.gap_rate <= MAX_GAP_RATE):
        # (inf and 1e12 were internal errors, 1e5 ran 27 s a field: a QA review)
        raise OutputError(f"--gap-rate must be at least 0 and at most {MAX_GAP_RATE:g} (gaps per row spacing "
                          f"of row), got {options.gap_rate}")
    if options.geotiff:
        _parse_crs(options.crs, __import__("pyproj").CRS)
    out = Path(os.path.abspath(out_dir))  # "." has a name and a parent (it was an internal error)
    if out.is_symlink() and not out.exists():
        raise OutputError(f"{out} is a symbolic link to {os.readlink(out)}, which does not exist")
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out} exists and is not a folder")
    existing = out.is_dir()
    if existing and any(out.iterdir()) and not overwrite:
        raise OutputError(f"{out} is not empty; pass --overwrite to write the dataset into it")
    # The dataset is written into a hidden folder beside ``out`` and moved into place when
    # complete, so an interrupted or failed run leaves no half dataset (Ctrl-C left 61 images
    # and no waypoints.csv). Into an existing folder (empty, or with --overwrite) its files are
    # moved in with Ctrl-C and SIGTERM held, and the earlier dataset's files it does not
    # replace are then removed: the folder keeps its permissions and is never half one
    # dataset and half another (--overwrite used to write in place: interrupted, it left new
    # images beside the old labels; a QA review).
    try:
        from ..atomic import temporary_folder

        out.parent.mkdir(parents=True, exist_ok=True)
        work = temporary_folder(out.parent, out.name)
        if options.preview:
            (work / "preview").mkdir(exist_ok=True)
    except OSError as exc:  # a read-only or full folder: the user's environment (was exit 3)
        raise OutputError(f"cannot create the output folder {out}: {exc.strerror}") from None

    start = time.perf_counter()
    try:
        jobs = [(work, seed, i, options) for i in range(n)]
        records = []
        workers = min(workers, n)  # (each worker costs a second to start, however few the fields)
        if workers <= 1:
            results = map(_write_one, jobs)
            for done, rec in enumerate(results, 1):
                records.append(rec)
                if progress:
                    progress(done)
        else:
            # the workers leave a Ctrl-C to this process, which ends them (each printed a
            # KeyboardInterrupt traceback); SIGINT stays blocked while they start, until they
            # ignore it (one still starting printed its traceback: a QA review)
            import signal
            from multiprocessing import resource_tracker

            # (started first: launching it unblocks SIGINT, and the pool's locks launch it)
            resource_tracker.ensure_running()
            old = signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGINT])
            try:
                pool = get_context("spawn").Pool(workers, initializer=_ignore_sigint)
            except BaseException:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
                raise
            # done, the workers are let go (close, join: each ends at the queue's end); only an
            # error or an interrupt terminates them (``with pool`` terminated them every time:
            # its SIGTERMs once left a worker blocked on the pool's task queue, unended, and the
            # pool's join waited for it for good, in a CI run of the test suite)
            try:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)  # (one held meanwhile raises here: the pool ends)
                for done, rec in enumerate(pool.imap(_write_one, jobs, chunksize=8), 1):
                    records.append(rec)
                    if progress:
                        progress(done)
                pool.close()
            except BaseException:
                pool.terminate()
                raise
            finally:
                pool.join()
        write_waypoints_csv(work / "waypoints.csv", records)
        meta = {"generator": "deepway synth", "n": n, "seed": seed, **asdict(options)}
        write_text(work / "synth.json", json.dumps(meta, indent=1) + "\n")
        _move_into_place(work, out, existing, n, options)
    except OSError as exc:
        raise OutputError(f"cannot write the dataset {out}: {exc.strerror or exc}") from None
    finally:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    return time.perf_counter() - start


def _move_into_place(work, out, existing: bool, n: int, options) -> None:
    """Put the complete dataset in ``work`` at ``out``: a new folder is renamed (with the
    umask's permissions: a temporary folder is private); into an existing one each file is
    moved, then the earlier dataset's files not replaced are removed, Ctrl-C and SIGTERM
    held throughout."""
    import os

    from ..atomic import signals_held

    with signals_held():
        if not existing:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(work, 0o777 & ~umask)
            work.rename(out)
            return
        for sub in ("", "preview"):
            src = work / sub
            if not src.is_dir():
                continue
            (out / sub).mkdir(exist_ok=True)
            for f in src.iterdir():
                if f.is_file():
                    os.replace(f, out / sub / f.name)
        _remove_stale(out, n, options.geotiff, options.preview)


MAX_GAP_RATE = 1.0  # gaps per row spacing of row: at 1, most of a row is gaps (0.4-1.4 spacings each)


def _ignore_sigint() -> None:
    import signal

    from .. import atomic

    atomic.HOLD_SIGNALS[0] = False  # (a worker's files go into the parent's temporary folder: SIGTERM ends it at once)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])  # (blocked by the parent while starting it)


def _write_one(job):
    """One field written into the new dataset's (empty, temporary) folder ``out``."""
    out, seed, index, options = job
    from .dataset import write_field_png

    field = generate_field(seed, index, options.size, options.size, options.curved, options.placement,
                           options.row_cut_rate, options.gap_rate, options.shapes)
    name = f"img{index}"
    write_field_png(out / f"{name}.png", field.mask)
    if options.geotiff:
        write_geotiff(out / f"{name}.tif", field.mask, options.crs, options.gsd_m)
    if options.preview:
        from ..export.preview import render_preview, save_png

        img = render_preview(field.mask, field.waypoints, field.classes, border=field.border)
        save_png(out / "preview" / f"{name}.png", img)
    return name, field.waypoints, field.classes


def _remove_stale(out, n: int, geotiff: bool, preview: bool) -> None:
    """Remove the files of an earlier dataset in ``out`` that this one (``n`` fields, GeoTIFFs
    and previews or not) does not rewrite: images beyond n, GeoTIFFs when none are written,
    previews when none are drawn (an old img3.tif beside a new img3.png is another field)."""
    import re

    pattern = re.compile(r"^img(\d+)\.(png|tif)$")
    for folder in (out, out / "preview"):
        if not folder.is_dir():
            continue
        for p in folder.iterdir():
            m = pattern.match(p.name)
            if not m:
                continue
            stale = (int(m.group(1)) >= n or (m.group(2) == "tif" and not geotiff)
                     or (folder != out and not preview))
            if stale:
                p.unlink()
    if not preview and (out / "preview").is_dir() and not any((out / "preview").iterdir()):
        (out / "preview").rmdir()
