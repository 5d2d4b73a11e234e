"""The vehicle model and its TOML file (issue 17)."""

import math

import pytest

from deepway_gis.errors import InputError
from deepway_gis.robot import Robot, load_robot


def test_defaults_give_the_old_clearance():
    robot = Robot()
    assert robot.clearance == pytest.approx(0.3)
    assert robot.turning_radius_m == 0 and robot.reverse is False


def test_clearance_is_half_width_plus_margin_unless_given():
    assert Robot(width_m=1.0, margin_m=0.2).clearance == pytest.approx(0.7)
    assert Robot(width_m=1.0, margin_m=0.2, clearance_m=0.1).clearance == pytest.approx(0.1)


@pytest.mark.parametrize(
    "kwargs, option",
    [
        ({"width_m": 0.0}, "--robot-width"),
        ({"width_m": math.nan}, "--robot-width"),
        ({"margin_m": -0.1}, "--margin"),
        ({"clearance_m": math.inf}, "--clearance"),
        ({"turning_radius_m": -1.0}, "--turning-radius"),
        ({"reverse": "yes"}, "--reverse"),
        ({"width_m": "1"}, "--robot-width"),
    ],
)
def test_bad_values_name_the_option(kwargs, option):
    with pytest.raises(InputError, match=f"^{option} "):
        Robot(**kwargs)


def test_load_robot(tmp_path):
    f = tmp_path / "robot.toml"
    f.write_text("width_m = 1.0\nturning_radius_m = 1.5\nreverse = true\n")
    assert load_robot(f) == Robot(width_m=1.0, turning_radius_m=1.5, reverse=True)


@pytest.mark.parametrize(
    "text, match",
    [
        ("width = 1.0\n", "unknown key 'width'"),
        ("width_m = -1.0\n", "width_m must be above 0"),
        ("reverse = 1\n", "reverse must be true or false"),
        ("turning_radius_m = 'big'\n", "turning_radius_m must be a number"),
        ("width_m = \n", "not a TOML vehicle file"),
    ],
)
def test_load_robot_errors_name_file_and_key(tmp_path, text, match):
    f = tmp_path / "robot.toml"
    f.write_text(text)
    with pytest.raises(InputError, match=match) as err:
        load_robot(f)
    assert str(f) in str(err.value) and "\n" not in str(err.value)


def test_load_robot_missing_file(tmp_path):
    with pytest.raises(InputError, match="vehicle file not found"):
        load_robot(tmp_path / "none.toml")
