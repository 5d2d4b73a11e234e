"""Build and check the compiled kernels shipped in ``deepway_gis/_jit/`` (see ``deepway_gis.jit``).

    python -m deepway_gis.learn.jit_cache      # in the source tree, after changing a kernel's module

A developer's tool (it plans the sample fields of the source tree), so it lives with the
training and evaluation code, outside the runtime.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..jit import CACHE_DIR, PACKAGE, TARGET_CPU


def kernels() -> dict:
    """name -> numba dispatcher of every kernel defined so far (``jit.KERNELS``: those of the
    modules imported, which after planning a field are every kernel the planning uses)."""
    from ..jit import KERNELS

    return dict(KERNELS)


def compiled_here() -> dict:
    """name -> signatures this process compiled (not loaded from a cache), per kernel (call it
    after the planning it is about)."""
    return {name: list(k.stats.cache_misses) for name, k in kernels().items() if k.stats.cache_misses}


def build(sample_fields: Path | None = None) -> dict:
    """Rebuild ``_jit/``: clear it, then plan every sample field with both planners and both
    orderings, and the vehicle planner with a turning radius (and cluster a few points), which compiles every kernel signature those runs use.
    Returns ``compiled_here()``. Run it as ``python -m deepway_gis.learn.jit_cache`` in the source tree;
    the process must have the shipped target set before numba is imported (``main`` does)."""
    import shutil

    import numpy as np

    from ..config import DEFAULT
    from ..order.cluster import dbscan
    from ..pipeline import plan_field
    from ..robot import Robot

    folder = sample_fields or PACKAGE.parent / "sample_fields"
    fields = sorted(folder.glob("*.tif"))
    if not fields:
        raise SystemExit(f"no sample fields in {folder} (run this in the source tree)")
    shutil.rmtree(CACHE_DIR, ignore_errors=True)
    CACHE_DIR.mkdir()
    # (a turning radius: the vehicle planner's turns of radius R > 0, and its exact retries of
    # lanes a 1 m vehicle's sub-cells refuse)
    turning = DEFAULT.with_(planner="vehicle", robot=Robot(width_m=1.0, turning_radius_m=1.5))
    for path in fields:
        for config in (DEFAULT, DEFAULT.with_(ordering="clusters"), DEFAULT.with_(planner="vehicle"), turning):
            plan_field(path, config)
    dbscan(np.random.default_rng(0).random((50, 2)), 0.1, 2)
    # (the free space's parts as A* walks it: labelled only where a headland search fails for
    # its moves' checks, which no sample field asks)
    from ..plan.astar import Grid

    _ = Grid(np.eye(8, dtype=bool), 0.0, 0.0, 4.0).walk_part
    return compiled_here()


def main() -> None:
    import subprocess
    import sys

    if os.environ.get("NUMBA_CPU_NAME") != TARGET_CPU:  # numba reads it once, at import
        env = dict(os.environ, NUMBA_CPU_NAME=TARGET_CPU)
        sys.exit(subprocess.run([sys.executable, "-m", "deepway_gis.learn.jit_cache"], env=env).returncode)
    built = build()
    files = sorted(p.relative_to(CACHE_DIR) for p in CACHE_DIR.rglob("*") if p.is_file())
    print(f"{CACHE_DIR}: {len(files)} files, kernels compiled: "
          + ", ".join(f"{k} ({len(v)})" for k, v in built.items()))


if __name__ == "__main__":
    main()
