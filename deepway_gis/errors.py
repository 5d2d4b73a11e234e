"""Typed exceptions. The CLI turns each into one line on stderr and an exit status.

Exit statuses (documented in the README and ``deepway --help``):
  0  success
  1  planning incomplete (some lanes or blocks were left out; the rest is written)
  2  bad input or usage (missing/unreadable file, not an occupancy mask, output exists, ...)
  3  internal error (a bug: please report it, with ``--verbose`` output)
  130 interrupted (Ctrl-C)
  143 terminated (SIGTERM: systemd, docker stop, timeout, Slurm), cleaned up like Ctrl-C
"""

EXIT_OK = 0
EXIT_INCOMPLETE = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM, the shell's convention


class DeepwayError(Exception):
    """Base class of every error deepway raises on purpose."""

    exit_code = EXIT_INTERNAL


class InputError(DeepwayError):
    """The input is missing, unreadable or not what deepway needs."""

    exit_code = EXIT_USAGE


class OutputError(DeepwayError):
    """An output cannot be written (exists without --overwrite, unknown format, unwritable)."""

    exit_code = EXIT_USAGE


class ModelError(DeepwayError):
    """The ONNX model is missing or lacks the metadata deepway needs."""

    exit_code = EXIT_USAGE


class PlanIncomplete(DeepwayError):
    """Planning finished but some lanes or blocks were left out (outputs are still written)."""

    exit_code = EXIT_INCOMPLETE


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP: the terminal or ssh session closed), raised in the main thread by
    the CLI's handler: every clean-up that Ctrl-C runs (``except KeyboardInterrupt``) runs for
    it too. ``signame`` and ``exit_code`` (128 + the signal's number) say which."""

    def __init__(self, signame: str = "SIGTERM", exit_code: int = EXIT_TERMINATED):
        super().__init__(signame)
        self.signame, self.exit_code = signame, exit_code
