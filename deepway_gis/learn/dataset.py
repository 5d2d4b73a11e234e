"""The public dataset format of the DeepWay / follow-up papers: read and write.

A dataset is a folder of ``imgN.png`` masks (8-bit, one channel, rows = 0 black, background =
255) and a CSV ``waypoints.csv`` with the columns ``N_img,x_wp,y_wp[,class]``: one waypoint a
line, ``N_img`` the image's name (``img7``), x = column and y = row as integer pixel indices of
the PNG, ``class`` 0 = A (one end of the rows), 1 = B (the other end), optional.

Frames: records hold continuous px of the PNG (the centre of pixel index i is i + 0.5), so
reading adds 0.5 to the CSV's integers and writing takes the floor.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, write_text
from ..errors import InputError, OutputError

DEFAULT_ANNOTATION = "waypoints.csv"
_IMG = re.compile(r"^img(\d+)\.png$")


@dataclass(frozen=True)
class DatasetRecord:
    """One image of a dataset.

    mask: (H, W) bool, True = row (occupied). xy: (N, 2) float, continuous px of the PNG.
    classes: (N,) int (0 = A, 1 = B), or None when the annotation has no ``class`` column.
    """

    name: str
    mask: np.ndarray
    xy: np.ndarray
    classes: np.ndarray | None


def image_names(directory: Path | str) -> list[str]:
    """The ``imgN`` names of a dataset folder in natural order (img0, img1, ..., img10)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory} is not a folder")
    found = [(int(m.group(1)), m.group(0)[:-4]) for p in directory.iterdir() if (m := _IMG.match(p.name))]
    return [name for _, name in sorted(found)]


def read_waypoints_csv(path: Path | str) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
    """Waypoints of a ``N_img,x_wp,y_wp[,class]`` CSV, by image name.

    Returns (xy by name: (N, 2) float continuous px = index + 0.5, classes by name or None
    when the file has no ``class`` column).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"cannot read annotation {path}: {exc.strerror or exc}") from None
    reader = csv.reader(io.StringIO(text))
    header = [h.strip() for h in next(reader, [])]
    if header[:3] != ["N_img", "x_wp", "y_wp"]:
        raise InputError(f"{path} is not a waypoint CSV (expected columns N_img,x_wp,y_wp[,class])")
    has_class = len(header) > 3 and header[3] == "class"
    names, values = [], []
    for line_no, row in enumerate(reader, start=2):
        if not row:
            continue
        try:
            names.append(row[0].strip())
            values.append([float(row[1]), float(row[2]), float(row[3]) if has_class else 0.0])
        except (ValueError, IndexError):
            raise InputError(f"{path}, line {line_no}: not N_img,x_wp,y_wp[,class]: {','.join(row)}") from None
        # (nan, inf and class 7 were read as waypoints; training then learned from a NaN target)
        if not all(np.isfinite(values[-1][:2])):
            raise InputError(f"{path}, line {line_no}: waypoint coordinates must be finite: {','.join(row)}")
        if has_class and values[-1][2] not in (0.0, 1.0):
            raise InputError(f"{path}, line {line_no}: class must be 0 or 1: {','.join(row)}")
    arr = np.asarray(values, float).reshape(-1, 3)
    names_arr = np.asarray(names)
    xy_by, cls_by = {}, {}
    for name in dict.fromkeys(names):
        sel = names_arr == name
        xy_by[name] = arr[sel, :2] + 0.5
        cls_by[name] = arr[sel, 2].astype(int)
    return xy_by, (cls_by if has_class else None)


def read_mask_png(path: Path | str) -> np.ndarray:
    """(H, W) bool, True = row, from a PNG with rows dark (< 128) and background light."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"cannot read image {path}")
    return img < 128


def read_dataset(
    directory: Path | str, annotation: str | None = None, limit: int | None = None
) -> Iterator[DatasetRecord]:
    """The records of a dataset folder in natural order; ``annotation`` is a CSV file name in
    the folder or a path (default ``waypoints.csv``). Images without waypoints get empty ones.
    """
    directory = Path(directory)
    names = image_names(directory)
    csv_path = Path(annotation) if annotation else directory / DEFAULT_ANNOTATION
    if annotation and not csv_path.is_absolute() and not csv_path.exists():
        csv_path = directory / annotation
    if not names:
        raise InputError(f"{directory} is not a dataset: no imgN.png masks")
    if not csv_path.is_file():
        raise InputError(f"{directory} is not a dataset: no annotation {csv_path.name}")
    xy_by, cls_by = read_waypoints_csv(csv_path)
    if not any(name in xy_by for name in names):
        # (scored AP 0 with CS 1.0 and exit 0: another set's CSV, or names spelled otherwise)
        shown = ", ".join(list(xy_by)[:3]) or "none"
        raise InputError(f"{csv_path} names none of the images of {directory} ({names[0]}, ...; the CSV names "
                         f"{shown})")
    for name in names[:limit]:
        xy = xy_by.get(name, np.zeros((0, 2), float))
        classes = None if cls_by is None else cls_by.get(name, np.zeros(0, int))
        yield DatasetRecord(name, read_mask_png(directory / f"{name}.png"), xy, classes)


def write_field_png(path: Path | str, mask: np.ndarray, overwrite: bool = False) -> None:
    """Write a mask (bool, True = row) as the public format's PNG: rows 0, background 255."""
    import cv2

    ok, data = cv2.imencode(".png", np.where(mask, 0, 255).astype(np.uint8))
    if not ok:
        raise OutputError(f"cannot encode {path}")
    with atomic_path(path, overwrite) as tmp:
        tmp.write_bytes(data.tobytes())


def waypoints_csv_text(
    records: list[tuple[str, np.ndarray, np.ndarray | None]], with_class: bool = True
) -> str:
    """CSV text for (name, xy continuous px, classes or None) tuples: integer pixel indices."""
    lines = ["N_img,x_wp,y_wp,class" if with_class else "N_img,x_wp,y_wp"]
    for name, xy, classes in records:
        idx = np.floor(np.asarray(xy, float)).astype(int).reshape(-1, 2)
        if with_class:
            cls = np.zeros(len(idx), int) if classes is None else np.asarray(classes, int)
            lines += [f"{name},{x},{y},{c}" for (x, y), c in zip(idx.tolist(), cls.tolist())]
        else:
            lines += [f"{name},{x},{y}" for x, y in idx.tolist()]
    return "\n".join(lines) + "\n"


def write_waypoints_csv(
    path: Path | str,
    records: list[tuple[str, np.ndarray, np.ndarray | None]],
    with_class: bool = True,
    overwrite: bool = False,
) -> None:
    """Write ``waypoints.csv`` for (name, xy continuous px, classes or None) tuples."""
    write_text(path, waypoints_csv_text(records, with_class), overwrite)


@dataclass(frozen=True)
class DatasetStats:
    """Per-image measurements of a dataset (arrays of one value per measured image).

    spacing_px: row spacing by ``scale.estimate_row_spacing`` (images where it fails are left
    out); rows: lanes + 1 from the annotation (waypoints / 2 + 1); extent_px: larger side of
    the occupied pixels' bounding box.
    """

    spacing_px: np.ndarray
    rows: np.ndarray
    extent_px: np.ndarray


def dataset_stats(directory: Path | str, annotation: str | None = None, limit: int | None = None) -> DatasetStats:
    """Row spacing, rows per field and field extent of a dataset in the public format."""
    from ..rows.spacing import estimate_row_spacing

    spacing, rows, extent = [], [], []
    for rec in read_dataset(directory, annotation, limit):
        rows.append(len(rec.xy) // 2 + 1)
        ys, xs = np.nonzero(rec.mask)
        extent.append(max(np.ptp(xs), np.ptp(ys)) + 1 if len(xs) else 0)
        try:
            spacing.append(estimate_row_spacing(rec.mask).spacing_px)
        except InputError:
            continue
    return DatasetStats(np.asarray(spacing, float), np.asarray(rows, int), np.asarray(extent, int))


def _main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description="Percentiles of row spacing, rows and extent of datasets.")
    ap.add_argument("datasets", nargs="+", help="folders with imgN.png and waypoints.csv")
    ap.add_argument("--limit", type=int, default=None)
    args = ap.parse_args(argv)
    pct = (0, 5, 25, 50, 75, 95, 100)
    print("percentiles", "/".join(map(str, pct)))
    for d in args.datasets:
        st = dataset_stats(d, limit=args.limit)
        print(f"{d} ({len(st.rows)} images)")
        for label, values in (("spacing px", st.spacing_px), ("rows", st.rows), ("extent px", st.extent_px)):
            print(f"  {label:11s}", " ".join(f"{v:6.1f}" for v in np.percentile(values, pct)))


if __name__ == "__main__":
    _main()
