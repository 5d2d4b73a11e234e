"""The ``deepway`` console script's entry point: nothing imported before the interrupt guard,
so a Ctrl-C while the command starts (importing typer and the subcommands, about 0.2 s) is
one line and exit 130, not a KeyboardInterrupt traceback (found by a QA review)."""

from __future__ import annotations

import sys

EXIT_INTERRUPTED = 130  # (errors.EXIT_INTERRUPTED; not imported: the guard imports nothing first)


def main() -> None:
    try:
        from .app import main as app_main

        try:
            app_main()
        finally:
            # the command is over (its outputs written or not, its message said): a Ctrl-C
            # while Python shuts down exited 130 without a word after a complete run
            _ignore_signals()
    except KeyboardInterrupt as exc:
        # an interrupt outside a command's body (``common.run`` says what it left otherwise):
        # while starting, parsing, or after the outputs were written; SIGTERM raises
        # ``errors.Terminated``, a KeyboardInterrupt, once the command installed its handler
        from deepway_gis.errors import Terminated

        terminated = isinstance(exc, Terminated)
        print(f"deepway: error: {f'terminated ({exc.signame})' if terminated else 'interrupted'}", file=sys.stderr,
              flush=True)
        raise SystemExit(exc.exit_code if terminated else EXIT_INTERRUPTED) from None


def _ignore_signals() -> None:
    import signal

    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        try:
            signal.signal(getattr(signal, name), signal.SIG_IGN)
        except (ValueError, OSError, AttributeError):  # (not the main thread, or no such signal)
            pass
