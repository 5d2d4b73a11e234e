"""Install the DeepWay QGIS plugin into a QGIS profile, or remove it.

The plugin folder (``deepway_gis/qgis_plugin``) is **copied** (not linked) to
``<QGIS3 folder>/profiles/<profile>/python/plugins/deepway``: QGIS runs its own Python, which
cannot see deepway's environment, and a copy keeps working if that environment moves or is
rebuilt, as long as the recorded command exists. Run ``deepway qgis install`` again after
upgrading deepway. The install records the deepway command it was run from in the plugin's
``config.json`` and enables the plugin in the profile's ``QGIS/QGIS3.ini``
(``[PythonPlugins] deepway=true``), dropping a "deepway executable" saved earlier in the
Processing options so that the command just recorded is the one used. Nothing outside the
profile folder is touched.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from . import atomic
from .errors import InputError, OutputError

DEFAULT_PROFILE = "default"
PLUGIN_NAME = "deepway"  # the plugin's folder name, and its key in [PythonPlugins]
ENABLED_KEY = ("PythonPlugins", PLUGIN_NAME)  # QgsSettings "PythonPlugins/deepway"
EXECUTABLE_KEY = ("Processing", "Configuration\\DEEPWAY_EXECUTABLE")  # the provider setting
PLUGIN_SOURCE = Path(__file__).with_name("qgis_plugin")
_CONFIG_FILE = "config.json"  # read by qgis_plugin/runner.py


@dataclass(frozen=True)
class PluginInstall:
    """Where the plugin is (or was) in a profile.

    plugin_dir: the plugin folder; ini: the profile's QGIS3.ini; executable: the deepway
    command recorded in the plugin's config ("" after uninstall).
    """

    plugin_dir: Path
    ini: Path
    executable: str
    new_settings_dir: bool = False  # a --qgis-dir that held no profiles: created


def default_qgis_dir() -> Path:
    """The per-user QGIS 3 folder that holds ``profiles/`` (QGIS's own default location)."""
    if sys.platform == "win32":
        return Path(os.environ.get("APPDATA", Path.home() / "AppData" / "Roaming")) / "QGIS" / "QGIS3"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Application Support" / "QGIS" / "QGIS3"
    data = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(data) / "QGIS" / "QGIS3"


def profile_dir(profile: str = DEFAULT_PROFILE, qgis_dir: Path | str | None = None) -> Path:
    """``<qgis_dir>/profiles/<profile>``; the profile is a plain folder name."""
    if not profile or Path(profile).name != profile or profile in (".", ".."):
        raise InputError(f"bad QGIS profile name {profile!r}: give a profile folder name")
    return Path(qgis_dir or default_qgis_dir()) / "profiles" / profile


def _locations(profile: str, qgis_dir: Path | str | None) -> tuple[Path, Path]:
    prof = profile_dir(profile, qgis_dir)
    return prof / "python" / "plugins" / PLUGIN_NAME, prof / "QGIS" / "QGIS3.ini"


def current_executable() -> str:
    """The deepway command of this environment (the console script beside this Python)."""
    beside = Path(sys.executable).with_name("deepway.exe" if sys.platform == "win32" else "deepway")
    found = str(beside) if beside.is_file() else shutil.which("deepway")
    if not found:
        raise InputError("cannot find the deepway command of this environment; pass --executable")
    return str(Path(found).absolute())


def set_ini_value(ini_text: str, section: str, key: str, value: str | None) -> str:
    """QSettings INI text with ``key=value`` in ``[section]`` (first in it), or the key removed
    (``value=None``). Every other line is kept as it was."""
    header = f"[{section}]"
    out: list[str] = []
    at = None  # index in out of the section's header
    current = ""
    for line in ini_text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            current = stripped
            if current == header and at is None:
                at = len(out)
        elif current == header and stripped.split("=", 1)[0].strip() == key:
            continue
        out.append(line)
    if value is not None:
        if at is None:
            out += ([""] if out and out[-1].strip() else []) + [header, f"{key}={value}"]
        else:
            out.insert(at + 1, f"{key}={value}")
    elif at is not None:  # a section left with no key is removed (uninstall left "[PythonPlugins]" alone)
        end = next((i for i in range(at + 1, len(out)) if out[i].strip().startswith("[")), len(out))
        if not any(line.strip() for line in out[at + 1 : end]):
            del out[at:end]
            while out and not out[-1].strip():
                out.pop()
    return "\n".join(out) + "\n" if out else ""


def _edit_ini(ini: Path, enabled: bool | None) -> None:
    """Enable (or forget, ``None``) the plugin in a profile's QGIS3.ini, and drop a "deepway
    executable" saved in the Processing options, so that the command just recorded is used."""
    text = ini.read_text(encoding="utf-8") if ini.is_file() else ""
    edited = set_ini_value(text, *EXECUTABLE_KEY, None)
    edited = set_ini_value(edited, *ENABLED_KEY, None if enabled is None else str(enabled).lower())
    if edited != text:
        ini.parent.mkdir(parents=True, exist_ok=True)
        atomic.write_text(ini, edited, overwrite=True)


def _remove(path: Path) -> None:
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)


def _check_is_deepway(executable: str) -> None:
    """InputError unless ``executable --version`` says "deepway ..." (any executable was
    recorded, /bin/true included, and the plugin then failed in QGIS; a QA review)."""
    import subprocess

    try:
        out = subprocess.run([executable, "--version"], capture_output=True, text=True, timeout=60,
                             stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError) as exc:
        raise InputError(f"{executable} --version failed ({exc}); pass the deepway command as --executable") from None
    if out.returncode != 0 or not out.stdout.strip().startswith("deepway "):
        said = (out.stdout.strip() or out.stderr.strip() or "nothing").splitlines()[0][:80]
        raise InputError(f"{executable} is not a deepway command (its --version said {said!r}); "
                         "pass the deepway command as --executable")


def install(profile: str = DEFAULT_PROFILE, qgis_dir: Path | str | None = None,
            executable: str | None = None) -> PluginInstall:
    """Copy the plugin into the profile (replacing an older copy), record the deepway command
    and enable the plugin. Another profile than "default" must exist; "default" is created if
    QGIS has not been started yet (QGIS then uses it)."""
    plugin_dir, ini = _locations(profile, qgis_dir)
    prof = profile_dir(profile, qgis_dir)
    if qgis_dir is not None and Path(qgis_dir).exists() and not Path(qgis_dir).is_dir():
        raise InputError(f"--qgis-dir {qgis_dir} is not a folder (QGIS's settings folder, e.g. {default_qgis_dir()})")
    # a settings folder with no profiles yet: QGIS was never started there, or it is mistyped
    # (it was created and "installed" into without a word; a QA review): the CLI warns
    new_dir = qgis_dir is not None and not (Path(qgis_dir) / "profiles").is_dir()
    if profile != DEFAULT_PROFILE and not prof.is_dir():
        known = sorted(p.name for p in prof.parent.glob("*") if p.is_dir())
        raise InputError(f"no QGIS profile {profile!r} in {prof.parent} "
                         f"(profiles there: {', '.join(known) or 'none'})")
    executable = str(Path(executable).absolute()) if executable else current_executable()
    if not (os.path.isfile(executable) and os.access(executable, os.X_OK)):
        raise InputError(f"deepway executable {executable} does not exist or is not executable")
    _check_is_deepway(executable)
    plugins = plugin_dir.parent
    try:
        plugins.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{PLUGIN_NAME}.", suffix=".tmp", dir=plugins))
        try:
            copy = staging / PLUGIN_NAME
            shutil.copytree(PLUGIN_SOURCE, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            (copy / _CONFIG_FILE).write_text(
                json.dumps({"executable": executable}, indent=2) + "\n", encoding="utf-8")
            _remove(plugin_dir)
            os.replace(copy, plugin_dir)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        _edit_ini(ini, True)
    except OSError as exc:
        raise OutputError(f"cannot install the QGIS plugin into {plugins}: {exc}") from None
    return PluginInstall(plugin_dir, ini, executable, new_dir)


def uninstall(profile: str = DEFAULT_PROFILE, qgis_dir: Path | str | None = None) -> PluginInstall | None:
    """Remove the plugin folder and its ``[PythonPlugins]`` entry; None if it was not installed."""
    plugin_dir, ini = _locations(profile, qgis_dir)
    if not (plugin_dir.exists() or plugin_dir.is_symlink()):
        try:  # (its folder removed by hand: the profile still said deepway=true)
            _edit_ini(ini, None)
        except OSError:
            pass
        return None
    try:
        _remove(plugin_dir)
        _edit_ini(ini, None)
    except OSError as exc:
        raise OutputError(f"cannot remove the QGIS plugin {plugin_dir}: {exc}") from None
    return PluginInstall(plugin_dir, ini, "")
