"""Markers: the QGIS tests (which start QGIS itself) and the large-raster benchmarks are slow
too, so ``pytest -m "not slow"`` is the fast subset (a ``-m`` given on the command line replaces
the ``-m 'not large'`` of pyproject's addopts, so the large ones must be "slow" as well).

A shell without job control starts a background command (``pytest ... &``, nohup, some CI
runners) with SIGINT ignored, and every child inherits that: the Ctrl-C tests' ``deepway`` would
never see their SIGINT and finish its run instead. The test process restores Python's own
handler, so its children start as from a terminal."""

from __future__ import annotations

import signal

import pytest

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("qgis") is not None or item.get_closest_marker("large") is not None:
            item.add_marker(pytest.mark.slow)
