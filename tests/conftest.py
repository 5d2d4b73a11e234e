"""Markers: the QGIS tests (which start QGIS itself) are slow too, so ``pytest -m "not slow"``
is the fast subset."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("qgis") is not None:
            item.add_marker(pytest.mark.slow)
