"""Options shared by several subcommands, and the one place errors become messages."""

from __future__ import annotations

import errno
import os
import sys
from collections.abc import Callable
from typing import TypeVar

import typer

T = TypeVar("T")

EXIT_HELP = (
    "Exit status: 0 success; 1 planning incomplete (some lanes or blocks left out, "
    "the rest written; some fields of a batch failed); 2 bad input or usage (every field of a "
    "batch failed); 3 internal error; 130 interrupted (Ctrl-C); 143 terminated (SIGTERM); 129 hung up (SIGHUP)."
)

from .options import (Clearance, ConfThreshold, Model, Overwrite, Quiet, RowSpacing, RowsValue, Threshold, Verbose,
                      Workers, check_numbers)

__all__ = ["Clearance", "ConfThreshold", "Model", "Overwrite", "Quiet", "RowSpacing", "RowsValue", "Threshold",
           "Verbose", "Workers",
           "check_numbers", "error_line", "run", "warn", "EXIT_HELP"]


def error_line(message: str) -> None:
    """One line on stderr, the way every deepway error is shown."""
    message = " ".join(str(message).split())
    print(f"deepway: error: {message}", file=sys.stderr, flush=True)


def warn(message: str) -> None:
    print(f"deepway: warning: {message}", file=sys.stderr, flush=True)


def run(fn: Callable[[], T], verbose: bool = False) -> T:
    """Run a command body; typed library errors become one line and their exit status."""
    from deepway_gis.errors import EXIT_INTERRUPTED, DeepwayError, PlanIncomplete, Terminated

    verbose = verbose or bool(os.environ.get("DEEPWAY_VERBOSE"))
    _terminate_like_ctrl_c()
    try:
        return fn()
    except Terminated as exc:
        error_line(f"terminated ({exc.signame}); {_left(exc)}")
        raise typer.Exit(exc.exit_code) from None
    except DeepwayError as exc:
        if verbose and not isinstance(exc, PlanIncomplete):  # (an outcome, not a failure: no traceback)
            import traceback

            traceback.print_exc()
        error_line(str(exc))
        raise typer.Exit(exc.exit_code) from None
    except KeyboardInterrupt as exc:
        error_line(f"interrupted; {_left(exc)}")
        raise typer.Exit(EXIT_INTERRUPTED) from None
    except typer.Exit:
        raise
    except OSError as exc:
        if exc.errno not in _OUTPUT_ERRNOS:
            return _internal(exc, verbose)
        # (stdout to /dev/full: "internal error" from export and evaluate, a review); every file
        # is written through ``atomic``, whose errors are OutputErrors, so this is stdout or stderr
        output_lost(exc)
        raise typer.Exit(2) from None
    except Exception as exc:  # a bug: still one line unless --verbose
        return _internal(exc, verbose)


def output_lost(exc: OSError) -> None:
    """The terminal's output could not be written: say so in one line (stdout then goes to
    the null device: nothing more to flush at exit); the caller exits 2."""
    sys.stdout = open(os.devnull, "w")
    try:
        error_line(f"cannot write the output: {exc.strerror or exc}")
    except OSError:  # (stderr too)
        pass


# what writing the terminal's output fails with: a full disk or device, an I/O error, a closed stream
_OUTPUT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EPIPE, errno.EBADF}


def _internal(exc: Exception, verbose: bool):
    """A bug: one line (exit 3), the traceback with --verbose (called while handling ``exc``)."""
    from deepway_gis.errors import EXIT_INTERNAL

    if verbose:
        import traceback

        traceback.print_exc()
    error_line(f"internal error: {type(exc).__name__}: {exc} (run with --verbose for details)")
    raise typer.Exit(EXIT_INTERNAL) from None


def _left(exc: KeyboardInterrupt) -> str:
    """What an interrupted command left: nothing partial; in a batch, the rasters it finished."""
    kept = getattr(exc, "rasters_kept", 0)
    if kept:
        return (f"the {kept} raster{'s' if kept > 1 else ''} planned before are kept (the same command plans "
                "the rest); no partial outputs were left")
    return "no partial outputs were left"


def _terminate_like_ctrl_c() -> None:
    """SIGTERM raises ``errors.Terminated`` (a KeyboardInterrupt) in the main thread, so a
    run stopped by systemd, docker, ``timeout`` or Slurm cleans up as after Ctrl-C."""
    import signal
    import threading

    from deepway_gis.errors import Terminated

    def handler(signum, _frame):
        raise Terminated(signal.Signals(signum).name, 128 + signum)

    if threading.current_thread() is threading.main_thread():
        # SIGHUP: the terminal or ssh session closed (it left temporary folders: a QA review); a
        # signal ignored already (nohup, ``trap '' HUP``) stays ignored (a review)
        for name in ("SIGTERM", "SIGHUP"):
            sig = getattr(signal, name, None)
            if sig is not None and signal.getsignal(sig) is not signal.SIG_IGN:
                signal.signal(sig, handler)
