"""Issue 18, interrupted batches: a real batch of generated fields (the shipped model, two
worker processes) gets SIGINT or SIGTERM mid-run, or its parent is killed outright.

Afterwards: no per-field file (mission) without its raster's vector file, no temporary file,
no process of the batch alive 10 s after the parent exits, and the same command, rerun
without --overwrite, completes every field.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from importlib import resources
from pathlib import Path

import pytest
from hostile import child_env, cli, deepway_exe, report

from deepway_gis.learn.synth import generate_field
from deepway_gis.learn.synth_files import write_geotiff

SHIPPED = Path(str(resources.files("deepway_gis.models") / "deepway.onnx"))
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not SHIPPED.is_file(), reason="needs the shipped model models/deepway.onnx")]
N_FIELDS = 10


@pytest.fixture(scope="module")
def fields(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("fields")
    out = []
    for i in range(N_FIELDS):
        path = folder / f"f{i:02d}.tif"
        write_geotiff(path, generate_field(18, i, 480, 480).mask > 0)
        out.append(path)
    return out


def _command(fields, out: Path) -> list[str]:
    return [deepway_exe(), "plan", *map(str, fields), "-o", str(out), "--mavlink", "m.waypoints",
            "--preview", "p.png", "--workers", "2", "-q", "--report", str(out.parent / f"{out.name}.json")]


def _session_pids(sid: int) -> list[int]:
    """Processes of the session ``sid`` (the batch was started in its own session)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[3]) == sid and fields[0] != "Z":  # fields[3]: session id; state Z: a zombie
            pids.append(int(d.name))
    return pids


def _start_and_wait_for_some_fields(fields, out: Path) -> subprocess.Popen:
    proc = subprocess.Popen(_command(fields, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=child_env())
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if out.is_dir() and len(list(out.glob("*.gpkg"))) >= 2:
            return proc
        time.sleep(0.1)
    proc.kill()
    pytest.fail(f"the batch never wrote two rasters' files: {proc.communicate()}")


def _check_leftovers(out: Path) -> None:
    names = sorted(p.name for p in out.iterdir())
    manifests = [n for n in names if n.endswith(".gpkg.deepway.json")]  # one per raster done
    assert not [n for n in names if (n.startswith(".") or n.endswith(".tmp")) and n not in manifests], names
    stems = {n[: -len(".gpkg")] for n in names if n.endswith(".gpkg")}
    for n in names:
        if n.endswith(("_m.waypoints", "_p.png")):
            stem = n.rsplit("_", 1)[0]
            assert stem in stems, f"{n} without its vector file {stem}.gpkg"


def _no_batch_process_alive(sid: int) -> None:
    deadline = time.monotonic() + 10
    while _session_pids(sid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _session_pids(sid), f"batch processes alive 10 s after the parent exited: {_session_pids(sid)}"


def _rerun_completes(fields, out: Path) -> None:
    res = subprocess.run(_command(fields, out), capture_output=True, text=True, timeout=600, env=child_env())
    assert res.returncode in (0, 1), res.stderr
    assert "Traceback" not in res.stderr
    fields_report = report(out.parent / f"{out.name}.json")
    assert {Path(f["input"]).name for f in fields_report.values()} == {f.name for f in fields}
    failed = {k: f["message"] for k, f in fields_report.items() if f["status"] == "failed"}
    assert not failed, failed
    assert len(list(out.glob("*.gpkg"))) == N_FIELDS


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_mid_batch_leaves_a_resumable_batch(tmp_path, fields, sig):
    out = tmp_path / "out"
    proc = _start_and_wait_for_some_fields(fields, out)
    os.killpg(proc.pid, sig) if sig == signal.SIGINT else proc.send_signal(sig)  # Ctrl-C hits the group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode in (130, 143), (proc.returncode, err)
    assert "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("deepway: error: ") and ("interrupted" if sig == signal.SIGINT else "terminated") in last
    # (it said "no partial outputs were left" only, of a folder holding the rasters planned: a QA review)
    assert "planned before are kept (the same command plans the rest)" in last, last
    _no_batch_process_alive(proc.pid)
    _check_leftovers(out)
    _rerun_completes(fields, out)


def test_workers_die_with_a_killed_parent(tmp_path, fields):
    out = tmp_path / "out"
    proc = _start_and_wait_for_some_fields(fields, out)
    proc.kill()
    proc.communicate(timeout=60)
    _no_batch_process_alive(proc.pid)


def test_the_single_field_path_still_completes(tmp_path, fields):
    res = cli("plan", fields[0], "-o", tmp_path / "p.gpkg", "--mavlink", tmp_path / "m.waypoints", "-q",
              env=child_env())
    assert res.returncode in (0, 1), res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.waypoints", "p.gpkg"]


def test_ctrl_c_while_the_command_starts_is_one_line_not_a_traceback(monkeypatch, capsys):
    """A Ctrl-C while ``deepway`` imports typer and its commands (before a command's body runs)
    was a KeyboardInterrupt traceback (a QA review): the console script's entry point catches
    it, one line, exit 130. (The interrupt arrives here as the app's import raising it.)"""
    import sys
    import types

    from deepway_gis.cli import entry

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setitem(sys.modules, "deepway_gis.cli.app", types.SimpleNamespace(main=interrupted))
    # (entry.main ignores the signals as it ends: this process, and every later test's children,
    # then ignored Ctrl-C, and test_plan_cli's Ctrl-C test failed when it ran after this one)
    held = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        with pytest.raises(SystemExit) as exit_:
            entry.main()
    finally:
        for sig, handler in held.items():
            signal.signal(sig, handler)
    assert exit_.value.code == 130
    assert capsys.readouterr().err == "deepway: error: interrupted\n"


def test_version_prints_without_a_command():
    res = subprocess.run([deepway_exe(), "--version"], capture_output=True, text=True, env=child_env(), timeout=60)
    assert res.returncode == 0 and res.stdout.startswith("deepway "), (res.returncode, res.stdout, res.stderr)
