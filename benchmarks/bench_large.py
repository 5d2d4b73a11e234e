"""Benchmark of ``deepway plan`` on large rasters (issue 7): wall time, peak memory, throughput.

    python benchmarks/bench_large.py OUT_DIR [--size 20000] [--sizes 5000,10000,20000]
                                      [--model M.onnx] [--gsd 0.15] [--seed 0] [--workers N]

For each side in ``--sizes`` (default: ``--size`` alone) a square GeoTIFF of that many px
(uint8, 1 = row, tiled 256 x 256, DEFLATE, BigTIFF when needed) is made in OUT_DIR, unless
it is there already: a farm of ``synth.generate_field`` fields, one per CELL_PX cell (a
cell-wide road of background between fields), each field with a row spacing in
SPACING_RANGE_PX (a crop at the network's scale). It is written one band of cells at a time,
so making it takes one band's memory (CELL_PX x side bytes), never the whole raster.

Then ``deepway plan RASTER -o OUT_DIR/plan_<side>.gpkg --overwrite --quiet`` runs under
``/usr/bin/time -v`` (as a separate process: its peak RSS is the tool's, not this script's;
a raster of many blocks is planned block by block on a local pool of worker processes), and
a table is printed: side, Mpx, wall s, CPU s, peak RSS MB of the largest process and of all
of them together, Mpx/s (wall), Mpx per CPU s, exit status (1: some fields incomplete). The
lines of the table are also written to OUT_DIR/bench_large.md. Run it as
``nice -n 10 python -m ...`` when the machine is shared (``deepway plan`` inherits it).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CELL_PX = 800  # one generated field per cell
ROAD_PX = 100  # background between neighbouring fields: wider than the block closing (2.5 spacings)
SPACING_RANGE_PX = (10.0, 24.0)  # row spacings drawn: the network's training range (8-27 px)
TIME = "/usr/bin/time"
SAMPLE_S = 0.2  # memory sampling period of the process tree


def farm_fields(seed: int):
    """Generated fields with a row spacing in SPACING_RANGE_PX, in a fixed order (mask (F, F)
    bool, F = CELL_PX - ROAD_PX)."""
    from deepway_gis.learn.synth import generate_field

    side = CELL_PX - ROAD_PX
    index = 0
    while True:
        f = generate_field(seed, index, side, side)
        index += 1
        if SPACING_RANGE_PX[0] <= f.row_spacing_px <= SPACING_RANGE_PX[1]:
            yield f.mask


def write_farm(path: Path, side: int, gsd_m: float = 0.15, seed: int = 0, crs: str = "EPSG:32632") -> None:
    """A ``side`` x ``side`` px farm GeoTIFF (see the module docstring), written by windows."""
    import rasterio
    from rasterio.windows import Window

    from deepway_gis.atomic import atomic_path
    from deepway_gis.learn.synth_files import geotiff_transform

    affine, _ = geotiff_transform(crs, gsd_m, side, side)
    profile = dict(driver="GTiff", height=side, width=side, count=1, dtype="uint8", crs=crs, transform=affine,
                   compress="deflate", tiled=True, blockxsize=256, blockysize=256, BIGTIFF="IF_SAFER")
    fields = farm_fields(seed)
    n_cells = -(-side // CELL_PX)
    half = ROAD_PX // 2
    with atomic_path(path) as tmp, rasterio.open(tmp, "w", **profile) as dst:
        for r in range(n_cells):
            rows = min(CELL_PX, side - r * CELL_PX)
            band = np.zeros((CELL_PX, n_cells * CELL_PX), np.uint8)
            for c in range(n_cells):
                x0 = c * CELL_PX + half
                band[half : CELL_PX - half, x0 : x0 + CELL_PX - ROAD_PX] = next(fields)
            dst.write(band[None, :rows, :side], window=Window(0, r * CELL_PX, side, rows))


def _tree_rss_kb(pid: int) -> int:
    """Resident memory (kB) of a process and all its descendants, from /proc (0 once gone)."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            status = Path(f"/proc/{p}/status").read_text()
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        rss = re.search(r"^VmRSS:\s+(\d+) kB", status, re.M)
        total += int(rss.group(1)) if rss else 0
        todo += [int(c) for c in children]
    return total


def measure(raster: Path, out: Path, model: str | None = None, workers: int | None = None) -> dict:
    """Run ``deepway plan`` on ``raster`` under /usr/bin/time -v: wall s, CPU s (user + system,
    worker processes included: the figure a shared machine's load disturbs least), peak RSS
    MB of the largest process (time -v), peak RSS MB of all its processes together (sampled
    every SAMPLE_S from /proc), exit status and error line."""
    exe = Path(sys.executable).with_name("deepway")
    cmd = [TIME, "-v", str(exe), "plan", str(raster), "-o", str(out), "--overwrite", "--quiet"]
    cmd += ["--model", model] if model else []
    cmd += ["--workers", str(workers)] if workers else []
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, text=True)
        tree = 0
        while proc.poll() is None:
            tree = max(tree, _tree_rss_kb(proc.pid))
            time.sleep(SAMPLE_S)
        err.seek(0)
        stderr = err.read()
    wall = re.search(r"Elapsed \(wall clock\) time .*: (?:(\d+):)?(\d+):([\d.]+)", stderr)
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", stderr)
    if wall is None or rss is None:
        raise SystemExit(f"{TIME} -v gave no measurement:\n{stderr}")
    h, m, s = wall.groups()
    seconds = int(h or 0) * 3600 + int(m) * 60 + float(s)
    cpu = sum(float(x) for x in re.findall(r"(?:User|System) time \(seconds\): ([\d.]+)", stderr))
    errors = [ln for ln in stderr.splitlines() if ln.startswith("deepway: error")]
    return {"wall_s": seconds, "cpu_s": cpu, "rss_mb": int(rss.group(1)) / 1024, "tree_mb": tree / 1024,
            "status": proc.returncode, "message": errors[-1] if errors else ""}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--size", type=int, default=20000, help="raster side, px")
    ap.add_argument("--sizes", default=None, help="several sides, comma-separated (e.g. 5000,10000,20000)")
    ap.add_argument("--model", default=None, help="ONNX model (default: the shipped one)")
    ap.add_argument("--gsd", type=float, default=0.15, help="ground resolution, m/px")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None, help="deepway plan --workers (default: its own)")
    a = ap.parse_args(argv)
    sides = [int(s) for s in a.sizes.split(",")] if a.sizes else [a.size]
    a.out_dir.mkdir(parents=True, exist_ok=True)
    lines = ["| side (px) | Mpx | wall (s) | CPU (s) | peak RSS, largest process (MB) | peak RSS, all processes "
             "(MB) | Mpx/s (wall) | Mpx per CPU s | exit |", "|---|---|---|---|---|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    for side in sides:
        raster = a.out_dir / f"farm_{side}.tif"
        if not raster.exists():
            write_farm(raster, side, a.gsd, a.seed)
        r = measure(raster, a.out_dir / f"plan_{side}.gpkg", a.model, a.workers)
        mpx = side * side / 1e6
        lines.append(f"| {side} | {mpx:.0f} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | {r['rss_mb']:.0f} "
                     f"| {r['tree_mb']:.0f} | {mpx / r['wall_s']:.2f} | {mpx / r['cpu_s']:.2f} | {r['status']} |")
        print(lines[-1] + (f"  {r['message']}" if r["message"] else ""), flush=True)
    (a.out_dir / "bench_large.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
