"""The ``deepway`` Typer application: one module per subcommand, registered here."""

from __future__ import annotations

import typer

from . import evaluate, export, info, plan, qgis, synth, train
from .common import EXIT_HELP, output_lost

app = typer.Typer(
    name="deepway",
    help="Coverage paths and robot missions for row-crop fields (vineyards, orchards) "
    "from georeferenced occupancy masks.\n\n" + EXIT_HELP,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # plain help (click's formatter): Typer's Rich panels import rich.markdown, rich.traceback
    # and more, 0.1 s of `deepway --help`'s 0.25-0.30 s (issue 20: under 0.3 s)
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)

for _mod in (info, plan, export, synth, evaluate, train):
    _name = _mod.__name__.rsplit(".", 1)[-1]
    app.command(_name, help=_mod.__doc__)(getattr(_mod, _name))
app.add_typer(qgis.app, name="qgis")


def _print_version(value: bool) -> None:
    if value:
        from deepway_gis import __version__

        typer.echo(f"deepway {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    # eager: handled while the options are parsed, before a command is required (a plain
    # option gave "Missing command", exit 2)
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", callback=_print_version,
                                 is_eager=True),
) -> None:
    pass


def main() -> None:
    from deepway_gis.jit import use_shipped_target

    use_shipped_target()  # before numba is imported: the shipped compiled kernels load, none compiles
    import sys

    try:  # (Typer 0.26 and later carry their own click, and keep Abort in typer.exceptions)
        from typer._click import exceptions as click
        from typer.exceptions import Abort
    except ImportError:  # pragma: no cover
        from click import exceptions as click
        from click.exceptions import Abort

    empty = _empty_argument(sys.argv[1:])
    if empty:
        print(f"deepway: error: {empty}", file=sys.stderr, flush=True)
        raise SystemExit(2)
    try:
        status = app(standalone_mode=False)
    except click.UsageError as exc:
        # one line, as every other bad input (Typer drew a boxed panel of five lines)
        where = exc.ctx.command_path if exc.ctx is not None else "deepway"
        message = exc.format_message().rstrip(".")
        if not message:  # (no arguments: the help was shown)
            raise SystemExit(exc.exit_code) from None
        print(f"deepway: error: {message} ({where} -h for help)", file=sys.stderr, flush=True)
        raise SystemExit(exc.exit_code) from None
    except click.ClickException as exc:
        print(f"deepway: error: {exc.format_message()}", file=sys.stderr, flush=True)
        raise SystemExit(exc.exit_code) from None
    except Abort:
        raise KeyboardInterrupt from None
    except OSError as exc:
        # the terminal's output could not be written outside a command's body (help, --version,
        # info's listing to /dev/full: a traceback before; a reader gone away is Typer's exit 1)
        output_lost(exc)
        raise SystemExit(2) from None
    raise SystemExit(status if isinstance(status, int) else 0)


def _empty_argument(args: list[str]) -> str | None:
    """The message for an empty argument (``-o ""``, ``--report=``), else None. Typer reads
    an empty path as ".", the current folder: ``plan f.tif -o ""`` wrote ./f.gpkg, and
    ``export --isoxml ""`` its files into the current folder (a QA review); no option of
    deepway takes an empty value."""
    for k, arg in enumerate(args):
        if arg.startswith("--") and arg.endswith("=") and len(arg) > 3:
            return f"{arg[:-1]} is given an empty value"
        if arg == "":
            after = f" after {args[k - 1]}" if k > 0 else ""
            return f"an empty argument{after} (an empty path would name the current folder)"
    return None
