"""Helpers of the reliability tests (issue 18): the CLI run the way a user runs it, and the
fields and files those tests feed it.

``deepway(...)`` runs the Typer app in this process (CliRunner, stderr apart); ``cli(...)``
runs the installed ``deepway`` command in a subprocess, for what only a real process shows
(signals, memory, child processes).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from test_field import rows, write_tif
from typer.testing import CliRunner

from deepway_gis.cli.app import app


def deepway(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def cli(*args, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """``deepway ARGS`` in a subprocess (the console script of this environment)."""
    return subprocess.run([deepway_exe(), *map(str, args)], capture_output=True, text=True, timeout=timeout, **kw)


def deepway_exe() -> str:
    return str(Path(sys.executable).with_name("deepway"))


def one_line(res, status: int, *fragments: str) -> None:
    """Exit ``status``, no traceback, exactly one stderr line, which holds every fragment."""
    err = res.stderr
    assert res.exit_code == status, (res.exit_code, res.output)
    assert "Traceback" not in res.output
    assert err.count("\n") == 1 and err.startswith("deepway: error: "), err
    flat = " ".join(err.split())
    for f in fragments:
        assert f in flat, (f, err)


def small_field(folder: Path, name: str = "vineyard.tif", h: int = 200, w: int = 240, spacing: int = 12) -> Path:
    """Horizontal rows (1 = row) in UTM 32N: what the tiny model of test_plan_cli plans quickly."""
    return write_tif(Path(folder) / name, rows(h, w, spacing=spacing))


def report(path: Path) -> dict:
    doc = json.loads(Path(path).read_text())
    return {f["field_id"]: f for f in doc["fields"]}


def files(folder: Path) -> list[str]:
    """Every name under ``folder`` (hidden ones included), relative, sorted."""
    folder = Path(folder)
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def snapshot(folder: Path) -> dict:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(Path(folder).iterdir()) if p.is_file()}


def path_geojson(path: Path, lines: list[list[tuple[float, float]]], field_ids: list[str] | None = None) -> Path:
    """A GeoJSON of LineStrings (lonlat), as ``deepway plan`` writes them."""
    ids = field_ids or [f"f{i}" for i in range(len(lines))]
    feats = [{"type": "Feature", "properties": {"field_id": fid},
              "geometry": {"type": "LineString", "coordinates": [list(p) for p in line]}}
             for fid, line in zip(ids, lines)]
    Path(path).write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return Path(path)


def a_line(lon0: float = 9.0, lat0: float = 45.0, n: int = 20) -> list[tuple[float, float]]:
    """A serpentine of ``n`` vertices about 100 m long near (lon0, lat0)."""
    t = np.arange(n)
    return [(lon0 + 1e-5 * float(i), lat0 + (2e-5 if i % 4 in (1, 2) else 0.0)) for i in t]


def read_only(folder: Path, monkeypatch) -> None:
    """``folder`` read-only for this process: chmod 500, and for root (who writes anyway) the
    answer a read-only folder gives to ``os.access`` as well."""
    from deepway_gis import atomic

    folder = Path(folder)
    folder.chmod(0o500)
    if os.geteuid() == 0:
        real = atomic.os.access

        def access(path, mode, *a, **k):
            if Path(path).resolve() == folder.resolve() and mode & os.W_OK:
                return False
            return real(path, mode, *a, **k)

        monkeypatch.setattr(atomic.os, "access", access)


def child_env() -> dict:
    env = dict(os.environ)
    env.pop("DEEPWAY_VERBOSE", None)
    return env
