"""The robot: width, clearance, turning radius and whether it may reverse (issue 17).

Every length is in metres on the ground; the planner converts them to pixels with the
field's one scale value (issue 10). Defaults and where they come from (issue 17):

- ``width_m = 0.6``: so that the clearance of earlier releases (0.3 m, ``Config.clearance_m``)
  is half the default robot's width;
- ``margin_m = 0.0``: nothing added to half the width unless asked;
- ``clearance_m = None``: the distance from the vehicle's centre line to a row pixel's edge,
  ``width_m / 2 + margin_m`` when not given;
- ``turning_radius_m = 0.0``: pivot turns allowed (a skid-steer or tracked rover);
- ``reverse = False``: the vehicle drives forward only, also in the headland.

A vehicle file (``--robot robot.toml``) holds the same keys at its top level, e.g.::

    width_m = 1.0
    turning_radius_m = 1.5
    reverse = true
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

from .errors import InputError

# the command-line option of each field, for messages
OPTION = {
    "width_m": "--robot-width",
    "margin_m": "--margin",
    "clearance_m": "--clearance",
    "turning_radius_m": "--turning-radius",
    "reverse": "--reverse",
}


# Upper bounds (metres): a width of the widest farm machinery (20 m); a margin and a clearance
# of half of it (options.CLEARANCE_M); a turning radius far beyond a tractor's with a trailed
# implement (under 20 m), which also bounds the turn search (--turning-radius 1e6 grew to 7 GB
# in two minutes, 1e300 was exit 3; --robot-width 2.3e7 was exit 3 in the clearance kernel).
MAX_M = {"width_m": 20.0, "margin_m": 10.0, "clearance_m": 10.0, "turning_radius_m": 50.0}


def _problem(name: str, value) -> str | None:
    """Why ``value`` is not valid for the field ``name``, or None when it is."""
    if name == "reverse":
        return None if isinstance(value, bool) else f"must be true or false, got {value!r}"
    if name == "clearance_m" and value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"must be a number of metres, got {value!r}"
    if not math.isfinite(value):
        return f"must be a finite number of metres, got {value}"
    if name == "width_m" and not value > 0:
        return f"must be above 0 m, got {value}"
    if value < 0:
        return f"must be 0 m or more, got {value}"
    if name in MAX_M and value > MAX_M[name]:
        return f"must be at most {MAX_M[name]:g} m, got {value}"
    return None


@dataclass(frozen=True)
class Robot:
    """The vehicle, in metres (see the module docstring for the defaults' sources)."""

    width_m: float = 0.6
    margin_m: float = 0.0
    clearance_m: float | None = None
    turning_radius_m: float = 0.0
    reverse: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            problem = _problem(f.name, getattr(self, f.name))
            if problem:
                raise InputError(f"{OPTION[f.name]} {problem}")

    @property
    def clearance(self) -> float:
        """Metres from the vehicle's centre line to the nearest row pixel edge it may come."""
        if self.clearance_m is not None:
            return float(self.clearance_m)
        return self.width_m / 2 + self.margin_m


def load_robot(path: Path | str) -> Robot:
    """The Robot of a TOML vehicle file; unknown keys and bad values are an InputError that
    names the file and the key."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{path}: vehicle file not found") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read the vehicle file ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not a TOML vehicle file ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a TOML vehicle file (not UTF-8 text)") from None
    known = [f.name for f in fields(Robot)]
    for key, value in data.items():
        if key not in known:
            raise InputError(f"{path}: unknown key {key!r}; use {', '.join(known)}")
        problem = _problem(key, value)
        if problem:
            raise InputError(f"{path}: {key} {problem}")
    return Robot(**data)
