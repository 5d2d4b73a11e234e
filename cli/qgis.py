"""Install or remove the deepway QGIS plugin (Processing provider "DeepWay")."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import Verbose, run, warn

app = typer.Typer(help=__doc__, no_args_is_help=True)

Profile = Annotated[str, typer.Option("--profile", help="QGIS user profile (a folder name).")]
QgisDir = Annotated[Path | None, typer.Option(
    "--qgis-dir", help="QGIS 3 settings folder holding profiles/ "
    "(default: ~/.local/share/QGIS/QGIS3 on Linux).", file_okay=False)]


@app.command()
def install(
    profile: Profile = "default",
    qgis_dir: QgisDir = None,
    executable: Annotated[Path | None, typer.Option(
        "--executable", help="deepway command the plugin runs (default: this one).",
        dir_okay=False)] = None,
    verbose: Verbose = False,
) -> None:
    """Copy the plugin into a QGIS profile, record this deepway command in it, and enable it.

    Restart QGIS afterwards; the algorithms are in the Processing Toolbox under "DeepWay".
    Run it again after upgrading deepway.
    """
    from deepway_gis.qgis_install import install as do_install

    done = run(lambda: do_install(profile, qgis_dir, str(executable) if executable else None),
               verbose)
    if done.new_settings_dir:
        warn(f"{qgis_dir} held no QGIS profiles (QGIS was never started with it as its settings folder, or the "
             "name is mistyped): the plugin was installed there all the same; QGIS finds it only if that is "
             "its settings folder (Settings > User Profiles > Open Active Profile Folder shows it)")
    typer.echo(f"installed the DeepWay plugin in {done.plugin_dir}")
    typer.echo(f"it runs {done.executable}; enabled in {done.ini}")


@app.command()
def uninstall(
    profile: Profile = "default",
    qgis_dir: QgisDir = None,
    verbose: Verbose = False,
) -> None:
    """Remove the plugin from a QGIS profile."""
    from deepway_gis.qgis_install import uninstall as do_uninstall

    done = run(lambda: do_uninstall(profile, qgis_dir), verbose)
    if done is None:
        typer.echo(f"the DeepWay plugin is not installed in profile {profile!r}")
    else:
        typer.echo(f"removed {done.plugin_dir}")
