"""Run the ``deepway`` command for the plugin: find it, build its arguments, stream its output.

This module imports nothing from QGIS (and nothing from deepway), so it runs unchanged in
QGIS's own Python, which is usually not the environment deepway is installed in, and it can
be tested without QGIS. The Processing algorithms hand it a line callback and a
cancel check; it hands back progress percentages and deepway's one-line error message.
"""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import signal
import subprocess
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

ENV_EXECUTABLE = "DEEPWAY_EXECUTABLE"  # overrides everything (tests, unusual set-ups)
SETTING_EXECUTABLE = "DEEPWAY_EXECUTABLE"  # the provider setting "deepway executable"
CONFIG_FILE = "config.json"  # written into the installed plugin by `deepway qgis install`
ERROR_PREFIX = "deepway: error:"
WARNING_PREFIX = "deepway: warning:"
EXIT_INCOMPLETE = 1  # deepway's status for "planning incomplete, outputs written"

# QGIS's environment describes QGIS's own Python, GDAL and PROJ; deepway brings its own.
_FOREIGN_ENV = ("PYTHONPATH", "PYTHONHOME", "GDAL_DATA", "GDAL_DRIVER_PATH", "PROJ_LIB",
                "PROJ_DATA")
_PERCENT = re.compile(r"(\d{1,3}(?:\.\d+)?)\s*%")
_FRACTION = re.compile(r"(?<![\w/.])(\d+)/(\d+)(?![\w/.])")
_ANSI = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]")  # terminal control sequences (CSI)
_BAR = re.compile(r"[\u2500-\u259f]+")  # the box-drawing and block glyphs of a progress bar
_COUNTS = re.compile(r"[\d:.%/-]+")  # what changes between two redraws of one bar


class DeepwayFailed(Exception):
    """deepway could not be found or exited with an error; the message is deepway's own."""


@dataclass(frozen=True)
class RunResult:
    returncode: int
    lines: tuple[str, ...]

    @property
    def incomplete(self) -> bool:
        """deepway wrote its outputs but left some lanes or blocks out (exit status 1)."""
        return self.returncode == EXIT_INCOMPLETE


def installed_executable(plugin_dir: Path | None = None) -> str:
    """The deepway command recorded at install time, or "" when there is none."""
    config = (plugin_dir or Path(__file__).parent) / CONFIG_FILE
    try:
        return str(json.loads(config.read_text(encoding="utf-8")).get("executable", ""))
    except (OSError, ValueError, AttributeError):
        return ""


def find_executable(setting: str = "") -> str:
    """The deepway command to run.

    Order: the ``DEEPWAY_EXECUTABLE`` environment variable, the provider's "deepway
    executable" setting (its default is the command recorded at install time), then
    ``deepway`` on PATH.
    """
    for candidate in (os.environ.get(ENV_EXECUTABLE, ""), setting):
        if candidate:
            if not (os.path.isfile(candidate) and os.access(candidate, os.X_OK)):
                raise DeepwayFailed(
                    f"the deepway executable {candidate} does not exist or is not executable; "
                    "fix it in Processing > Options > Providers > DeepWay")
            return candidate
    found = shutil.which("deepway")
    if not found:
        raise DeepwayFailed(
            "cannot find the deepway command: install deepway (pip install deepway) and run "
            "'deepway qgis install', or set its path in Processing > Options > Providers > DeepWay")
    return found


def _command(args: list[str], flags: dict[str, object]) -> list[str]:
    """``args`` with every given flag (None and "" are left out), replacing outputs: QGIS
    asked the user before replacing a file, and temporary outputs are new."""
    for name, value in flags.items():
        if value is not None and value != "":
            args += [name, str(value)]
    return args + ["--overwrite"]


def plan_args(raster: str, output: str, *, mavlink: str = "", qgc: str = "",
              row_spacing: float | None = None, clearance: float | None = None,
              conf_threshold: float | None = None, invert: bool = False,
              robot: str = "", robot_width: float | None = None, margin: float | None = None,
              turning_radius: float | None = None, reverse: bool | None = None,
              headland: float | None = None, tolerance: float | None = None,
              planner: str = "") -> list[str]:
    """Arguments of ``deepway plan`` for the "Plan coverage path" algorithm. The vehicle
    (``robot`` file, width, margin, clearance, turning radius, reverse, headland, tolerance)
    as ``deepway plan`` takes it: None leaves an option to the robot file or deepway's
    default; ``reverse`` None passes neither --reverse nor --no-reverse."""
    flags = ["--invert"] if invert else []
    if reverse is not None:
        flags.append("--reverse" if reverse else "--no-reverse")
    return _command(["plan", raster, "-o", output, *flags], {
        "--mavlink": mavlink, "--qgc": qgc, "--row-spacing": row_spacing,
        "--clearance": clearance, "--conf-threshold": conf_threshold,
        "--robot": robot, "--robot-width": robot_width, "--margin": margin,
        "--turning-radius": turning_radius, "--headland": headland, "--tolerance": tolerance,
        "--planner": planner})


def export_args(path_file: str, *, mavlink: str = "", qgc: str = "", nav2: str = "",
                waypoints: str = "", altitude: float | None = None,
                speed: float | None = None) -> list[str]:
    """Arguments of ``deepway export`` for the "Export mission" algorithm."""
    return _command(["export", path_file], {
        "--mavlink": mavlink, "--qgc": qgc, "--nav2": nav2, "--waypoints": waypoints,
        "--altitude": altitude, "--speed": speed})


def progress_of(line: str) -> float | None:
    """How far a progress line says deepway is (0-100): its last percentage, else its last
    count "done/total" ("detect: tile 3/4"); None for other lines."""
    found = _PERCENT.findall(line)
    if found:
        return min(100.0, float(found[-1]))
    counts = [(int(k), int(n)) for k, n in _FRACTION.findall(line) if 0 <= int(k) <= int(n) > 0]
    if counts:
        return 100.0 * counts[-1][0] / counts[-1][1]
    return None


def error_message(result: RunResult) -> str:
    """deepway's own error line (without its prefix), or the last thing it said."""
    for line in reversed(result.lines):
        if line.startswith(ERROR_PREFIX):
            return line[len(ERROR_PREFIX):].strip()
    said = [line for line in result.lines if line.strip()]
    tail = f": {said[-1].strip()}" if said else ""
    return f"deepway exited with status {result.returncode}{tail}"


def child_env() -> dict[str, str]:
    """The environment deepway runs in: QGIS's, without its Python/GDAL/PROJ paths; unbuffered,
    and with deepway's progress bars drawn (as on a terminal, without colours) so that
    their percentages arrive while it works."""
    env = {k: v for k, v in os.environ.items() if k not in _FOREIGN_ENV}
    env.update(PYTHONUNBUFFERED="1", FORCE_COLOR="1", NO_COLOR="1", TERM="xterm",
               COLUMNS="100")
    return env


class ProgressFilter:
    """Turns deepway's output lines into progress and the lines worth showing.

    A progress bar redraws its line many times a second; each redraw gives a percentage,
    and the bar is shown once per stage (its description without the changing numbers).
    Call it with each line; it returns (percent or None, line to show or None).
    """

    def __init__(self) -> None:
        self._stage: str | None = None

    def __call__(self, line: str) -> tuple[float | None, str | None]:
        percent = progress_of(line)
        if percent is None:
            self._stage = None
            return None, line
        text = " ".join(_BAR.sub(" ", line).split())
        stage = " ".join(_COUNTS.sub(" ", text).split())
        shown = None if stage == self._stage else text
        self._stage = stage
        return percent, shown


def _pump(stream, lines: queue.Queue) -> None:
    """Split the child's output on newlines and carriage returns (progress bars redraw with
    \\r), without terminal control sequences."""
    buf = b""
    for chunk in iter(lambda: stream.read1(4096), b""):
        buf += chunk
        *done, buf = re.split(rb"[\r\n]", buf)
        for raw in done:
            _put(raw, lines)
    _put(buf, lines)
    lines.put(None)


def _put(raw: bytes, lines: queue.Queue) -> None:
    line = _ANSI.sub("", raw.decode("utf-8", "replace")).rstrip()
    if line.strip():
        lines.put(line)


def _interrupt(proc: subprocess.Popen) -> None:
    """Stop deepway the way Ctrl-C does, so it removes its temporary files; kill it if it hangs."""
    proc.send_signal(signal.SIGINT if os.name == "posix" else signal.SIGTERM)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def run_deepway(executable: str, args: Sequence[str], on_line: Callable[[str], None],
                is_canceled: Callable[[], bool] = lambda: False) -> RunResult:
    """Run ``executable args``, passing each output line (stdout and stderr) to ``on_line``.

    Returns the exit status and the lines; raises DeepwayFailed when it cannot start or
    when the run was cancelled (the child is terminated, deepway removes partial outputs).
    """
    try:
        proc = subprocess.Popen([executable, *args], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=child_env())
    except OSError as exc:
        raise DeepwayFailed(f"cannot run {executable}: {exc}") from None
    lines: queue.Queue = queue.Queue()
    reader = threading.Thread(target=_pump, args=(proc.stdout, lines), daemon=True)
    reader.start()
    said: list[str] = []
    while True:
        if is_canceled():
            _interrupt(proc)
            raise DeepwayFailed("cancelled")
        try:
            line = lines.get(timeout=0.1)
        except queue.Empty:
            continue
        if line is None:
            break
        said.append(line)
        on_line(line)
    reader.join()
    proc.stdout.close()
    return RunResult(proc.wait(), tuple(said))
