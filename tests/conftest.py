"""Markers: the QGIS tests (which start QGIS itself) and the large-raster benchmarks are slow
too, so ``pytest -m "not slow"`` is the fast subset (a ``-m`` given on the command line replaces
the ``-m 'not large'`` of pyproject's addopts, so the large ones must be "slow" as well).

A shell without job control starts a background command (``pytest ... &``, nohup, some CI
runners) with SIGINT ignored, and every child inherits that: the Ctrl-C tests' ``deepway`` would
never see their SIGINT and finish its run instead. The test process restores Python's own
handler, so its children start as from a terminal.

The tests run the kernels on the CPU target the CLI uses (``deepway_gis.jit``)."""

from __future__ import annotations

import signal

import pytest

from deepway_gis.jit import use_shipped_target

# the CPU target of the shipped compiled kernels (deepway_gis/_jit), as the CLI selects it:
# in-process calls load them too, instead of compiling host code into the package's folder
use_shipped_target()

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("qgis") is not None or item.get_closest_marker("large") is not None:
            item.add_marker(pytest.mark.slow)
