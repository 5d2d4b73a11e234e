"""A library caller's ``Config`` is checked as the CLI's options are (``options.check_config``):
a number out of its range is an ``InputError`` naming the field, before any work."""

from __future__ import annotations

from pathlib import Path

import pytest

from deepway_gis.config import DEFAULT, Config
from deepway_gis.errors import InputError
from deepway_gis.options import check_config
from deepway_gis.pipeline import plan_field

SAMPLE = Path(__file__).resolve().parent.parent / "sample_fields" / "straight_utm32n.tif"


@pytest.mark.parametrize("changes, field", [
    ({"astar_weight": -1.0}, "astar_weight"),
    ({"conf_threshold": 1.5}, "conf_threshold"),
    ({"max_gap_m": float("nan")}, "max_gap_m"),
    ({"row_spacing_m": 0.0}, "row_spacing_m"),
    ({"mission_max_items": 70_000}, "mission_max_items"),
    ({"mission_tolerance_m": 0.0}, "mission_tolerance_m"),
    ({"headland_m": float("inf")}, "headland_m"),
    ({"tile_overlap_px": 600}, "tile_overlap_px"),
    ({"row_spacing_m": "3"}, "row_spacing_m"),
])
def test_bad_config_numbers_are_refused_naming_the_field(changes, field):
    config = Config(**changes)
    with pytest.raises(InputError, match=rf"^Config\.{field} must be"):
        check_config(config)
    with pytest.raises(InputError, match=rf"^Config\.{field} must be"):
        plan_field(SAMPLE, config)  # before any work (the raster is not even opened)


def test_the_defaults_and_the_cli_values_pass():
    check_config(DEFAULT)
    check_config(DEFAULT.with_(conf_threshold=0.5, row_spacing_m=2.9, max_gap_m=0.0, astar_weight=1.0,
                               mission_tolerance_m=0.05, headland_m=3.0, mask_threshold=0.5))
