"""Robot missions from a planned path: simplification and the mission file formats.

Every coordinate array here is ``lonlat`` (WGS84, longitude first), (M, 2) float, unless its
name says ``en`` (metres east/north in a local azimuthal equidistant frame centred on the
path, used for distances and headings; its distortion is below 1e-6 over a few km).

Formats (all written atomically, see ``atomic``):

- QGC WPL 110 text (``.waypoints``), read by QGroundControl, Mission Planner and pymavlink;
- QGroundControl ``.plan`` JSON (mission version 2);
- ROS 2 Nav2 GPS waypoints YAML (``waypoints:`` list of latitude, longitude, yaw), as read
  by the ``nav2_gps_waypoint_follower_demo`` for ``FollowGPSWaypoints``.

Missions are made for ArduPilot (MAV_AUTOPILOT_ARDUPILOTMEGA = 3), whose Rover and Copter
both read these files; the WPL home row is ArduPilot's convention. Waypoints are
MAV_CMD_NAV_WAYPOINT in MAV_FRAME_GLOBAL_RELATIVE_ALT at ``altitude`` metres above home;
their acceptance radius (param 2) is 0, i.e. the vehicle's own setting (WP_RADIUS).
A ``copter`` mission starts with MAV_CMD_NAV_TAKEOFF to ``altitude``, since ArduCopter
only takes off in AUTO from a takeoff item. No return or landing item is added.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import atomic
from ..config import DEFAULT
from ..errors import InputError, OutputError
from ..vehicle import simplify

MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_RELAY = 181  # param1 relay instance, param2 1 = on / 0 = off
MAV_CMD_DO_SET_SERVO = 183  # param1 servo channel, param2 PWM (us)
MAV_CMD_DO_SET_REVERSE = 194  # ArduPilot Rover: param1 1 = reverse, 0 = forward
MAV_AUTOPILOT_ARDUPILOTMEGA = 3  # (12 is MAV_AUTOPILOT_PX4: QGroundControl would open the plan as a PX4 mission)
MAV_TYPE = {"rover": 10, "copter": 2}  # MAV_TYPE_GROUND_ROVER, MAV_TYPE_QUADROTOR
SPEED_TYPE_GROUND = 1  # DO_CHANGE_SPEED param 1
QGC_ALTITUDE_MODE_RELATIVE = 1  # QGroundControl AltMode: AltitudeModeRelative (frame 3)
# QGroundControl's own defaults for a plan's cruise/hover speed (m/s); they only feed QGC's
# time estimates and are used when no --speed is given.
QGC_DEFAULT_CRUISE_SPEED = 15.0
QGC_DEFAULT_HOVER_SPEED = 5.0
# a rover's instead: ArduPilot Rover's default CRUISE_SPEED (a rover plan at QGC's 15 m/s
# showed a 4 km vineyard done in 4.5 minutes; a QA review)
ROVER_DEFAULT_CRUISE_SPEED = 2.0
VEHICLES = tuple(MAV_TYPE)  # options.VEHICLES, checked before any work


@dataclass(frozen=True)
class MissionItem:
    """One MAVLink mission item; ``params`` are param1..param7 (5, 6 = lat, lon in degrees)."""

    command: int
    frame: int
    params: tuple[float, float, float, float, float, float, float]

    @property
    def has_coordinate(self) -> bool:
        return self.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF)


def local_frame(lonlat: np.ndarray):
    """A pyproj Transformer lonlat -> en (metres east, north) centred on the points' mean."""
    from pyproj import CRS, Transformer

    lon0, lat0 = np.mean(lonlat, axis=0)
    aeqd = CRS.from_proj4(f"+proj=aeqd +lat_0={lat0:.10f} +lon_0={lon0:.10f} +datum=WGS84 +units=m")
    return Transformer.from_crs("EPSG:4326", aeqd, always_xy=True)


def to_en(lonlat: np.ndarray) -> np.ndarray:
    """lonlat (M, 2) -> en (M, 2) metres in the path's local frame."""
    lonlat = np.asarray(lonlat, float)
    e, n = local_frame(lonlat).transform(lonlat[:, 0], lonlat[:, 1])
    return np.column_stack([e, n])


def simplify_indices(
    lonlat: np.ndarray, tolerance_m: float = 0.1, keep: Sequence[int] | np.ndarray | None = None
) -> np.ndarray:
    """Indices (sorted, int) of the vertices of ``lonlat`` (M, 2) kept by Douglas-Peucker
    (``vehicle.simplify``: breadth-first, O(n log n)).

    Distances are measured to segments in the local metric frame; the first and last vertex
    and every index in ``keep`` (lane ends, waypoints) are always kept: the polyline is split
    there and each piece simplified on its own. No kept vertex moves, so the simplified path
    stays within ``tolerance_m`` of the original.
    """
    lonlat = np.asarray(lonlat, float)
    m = len(lonlat)
    if m <= 2 or tolerance_m <= 0:
        return np.arange(m)
    return simplify.simplify_indices(to_en(lonlat), tolerance_m, keep)


def simplify_path(
    lonlat: np.ndarray, tolerance_m: float = 0.1, keep: Sequence[int] | np.ndarray | None = None
) -> np.ndarray:
    """The simplified path, lonlat (K, 2): ``lonlat[simplify_indices(...)]``."""
    return np.asarray(lonlat, float)[simplify_indices(lonlat, tolerance_m, keep)]


def vertex_indices(path_lonlat: np.ndarray, points_lonlat: np.ndarray) -> np.ndarray:
    """For each point (N, 2) lonlat, the index of the nearest vertex of the path (M, 2) lonlat.

    Used to find the lane ends (the planned waypoints) among the path's vertices, so that
    simplification keeps them.
    """
    path_lonlat = np.asarray(path_lonlat, float)
    points_lonlat = np.asarray(points_lonlat, float).reshape(-1, 2)
    if len(points_lonlat) == 0 or len(path_lonlat) == 0:
        return np.zeros(0, int)
    tr = local_frame(path_lonlat)
    path_en = np.column_stack(tr.transform(path_lonlat[:, 0], path_lonlat[:, 1]))
    pts_en = np.column_stack(tr.transform(points_lonlat[:, 0], points_lonlat[:, 1]))
    chunk = max(1, 4_000_000 // len(path_en))  # bound the distance matrix to ~32 MB
    out = np.empty(len(pts_en), int)
    for s in range(0, len(pts_en), chunk):
        d2 = ((pts_en[s : s + chunk, None, :] - path_en[None, :, :]) ** 2).sum(axis=2)
        out[s : s + chunk] = np.argmin(d2, axis=1)
    return out


def headings(lonlat: np.ndarray) -> np.ndarray:
    """Yaw (N,) in radians, 0 = east, counter-clockwise (ENU, REP 103), toward the next point.

    The last point keeps the previous heading; a single point gets 0. A point repeated (a leg
    of no length) keeps the heading of the leg before it, or of the first leg after it at the
    start: arctan2(0, 0) = 0 faced it east in the middle of a lane (``deepway export`` of a
    vehicle path, which repeats a vertex where a lane meets its turn).
    """
    lonlat = np.asarray(lonlat, float)
    if len(lonlat) < 2:
        return np.zeros(len(lonlat))
    d = np.diff(to_en(lonlat), axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    moved = np.hypot(d[:, 0], d[:, 1]) > 0
    if moved.any() and not moved.all():
        at = np.flatnonzero(moved)
        # each leg takes the last moving leg at or before it, the first one before any
        last = np.maximum.accumulate(np.where(moved, np.arange(len(yaw)), -1))
        yaw = yaw[np.where(last >= 0, last, at[0])]
    return np.append(yaw, yaw[-1])


def _check_path(lonlat: np.ndarray) -> np.ndarray:
    lonlat = np.asarray(lonlat, float).reshape(-1, 2)
    if len(lonlat) == 0:
        raise InputError("the path is empty: no mission to write")
    if not np.isfinite(lonlat).all():
        raise InputError("the path has non-finite coordinates")
    return lonlat


def _check_options(vehicle: str, altitude: float, speed: float | None) -> None:
    from ..options import check_mission

    check_mission(vehicle, altitude, speed, None, prefix="")


def mission_items(
    lonlat: np.ndarray, altitude: float = 0.0, speed: float | None = None, vehicle: str = "rover",
    after: dict[int, list[MissionItem]] | None = None,
) -> list[MissionItem]:
    """The mission, home excluded: [takeoff (copter)], [change speed], one waypoint per vertex,
    each followed by the commands ``after`` holds for its vertex index (issue 17: implement
    on / off at lane ends, speed changes around turns, reverse at cusps)."""
    lonlat = _check_path(lonlat)
    _check_options(vehicle, altitude, speed)
    nan = float("nan")
    items = []
    if vehicle == "copter":
        lon, lat = lonlat[0]
        items.append(
            MissionItem(MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT, (0, 0, 0, nan, lat, lon, altitude))
        )
    if speed is not None:
        items.append(
            MissionItem(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, (SPEED_TYPE_GROUND, speed, -1, 0, 0, 0, 0))
        )
    after = after or {}
    for i, (lon, lat) in enumerate(lonlat):
        items.append(MissionItem(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT, (0, 0, 0, nan, lat, lon, altitude)))
        items += after.get(i, [])
    return items


def _num(x: float) -> str:
    """A number for a WPL field: integers without a point, others in full precision."""
    x = float(x)
    if math.isnan(x):
        return "0"  # Mission Planner's convention for "unset" (e.g. yaw)
    return str(int(x)) if x.is_integer() and abs(x) < 1e15 else repr(x)


def wpl_text(lonlat: np.ndarray, altitude: float = 0.0, speed: float | None = None, vehicle: str = "rover",
             after: dict[int, list[MissionItem]] | None = None) -> str:
    """The QGC WPL 110 text: row 0 is home at the path's start, then the mission items.

    Every row has exactly 12 TAB-separated fields; latitude and longitude have 9 decimals.
    """
    items = mission_items(lonlat, altitude, speed, vehicle, after)
    lon0, lat0 = _check_path(lonlat)[0]
    rows = [(1, MissionItem(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, (0, 0, 0, 0, lat0, lon0, 0)))]
    rows += [(0, it) for it in items]
    lines = ["QGC WPL 110"]
    for index, (current, it) in enumerate(rows):
        p = it.params
        if it.has_coordinate:
            lat, lon = f"{p[4]:.9f}", f"{p[5]:.9f}"
        else:
            lat, lon = _num(p[4]), _num(p[5])
        fields = [str(index), str(current), str(it.frame), str(it.command)]
        fields += [_num(v) for v in p[:4]] + [lat, lon, _num(p[6]), "1"]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def write_wpl(
    path: Path | str,
    lonlat: np.ndarray,
    altitude: float = 0.0,
    speed: float | None = None,
    overwrite: bool = False,
    vehicle: str = "rover",
    after: dict[int, list[MissionItem]] | None = None,
) -> None:
    """Write a QGC WPL 110 mission (see ``wpl_text``) for the path lonlat (M, 2)."""
    atomic.write_text(path, wpl_text(lonlat, altitude, speed, vehicle, after), overwrite)


def _json_num(x: float):
    """NaN becomes null, as QGroundControl writes it (e.g. "no yaw change")."""
    x = float(x)
    if math.isnan(x):
        return None
    return int(x) if x.is_integer() and abs(x) < 1e15 else x


def qgc_plan(
    lonlat: np.ndarray, altitude: float = 0.0, speed: float | None = None, vehicle: str = "rover",
    after: dict[int, list[MissionItem]] | None = None,
) -> dict:
    """The QGroundControl .plan document (a dict ready for json): mission version 2."""
    items = mission_items(lonlat, altitude, speed, vehicle, after)
    lon0, lat0 = _check_path(lonlat)[0]
    out_items = []
    for jump_id, it in enumerate(items, start=1):
        d = {
            "type": "SimpleItem",
            "command": it.command,
            "frame": it.frame,
            "params": [_json_num(v) for v in it.params],
            "autoContinue": True,
            "doJumpId": jump_id,
        }
        if it.has_coordinate:  # QGroundControl writes these for items with a coordinate only
            d["AMSLAltAboveTerrain"] = None
            d["Altitude"] = _json_num(altitude)
            d["AltitudeMode"] = QGC_ALTITUDE_MODE_RELATIVE
        out_items.append(d)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "vehicleType": MAV_TYPE[vehicle],
            "cruiseSpeed": float(speed) if speed is not None else (
                ROVER_DEFAULT_CRUISE_SPEED if vehicle == "rover" else QGC_DEFAULT_CRUISE_SPEED),
            "hoverSpeed": float(speed) if speed is not None else QGC_DEFAULT_HOVER_SPEED,
            "globalPlanAltitudeMode": QGC_ALTITUDE_MODE_RELATIVE,
            "plannedHomePosition": [float(lat0), float(lon0), 0],
            "items": out_items,
        },
        "geoFence": {"version": 2, "circles": [], "polygons": []},
        "rallyPoints": {"version": 2, "points": []},
    }


def write_qgc_plan(
    path: Path | str,
    lonlat: np.ndarray,
    altitude: float = 0.0,
    speed: float | None = None,
    vehicle: str = "rover",
    overwrite: bool = False,
    after: dict[int, list[MissionItem]] | None = None,
) -> None:
    """Write a QGroundControl .plan mission (see ``qgc_plan``) for the path lonlat (M, 2)."""
    text = json.dumps(qgc_plan(lonlat, altitude, speed, vehicle, after), indent=4, allow_nan=False)
    atomic.write_text(path, text + "\n", overwrite)


def nav2_yaml_text(lonlat: np.ndarray, reverse: np.ndarray | None = None) -> str:
    """Nav2 GPS waypoints YAML: ``waypoints:`` list of latitude, longitude (deg), yaw (rad):
    where the vehicle faces on the leg to the next point; reverse (N,) bool: point i is
    reached in reverse (from i - 1), so on the leg to it the vehicle faces back along it (the
    yaw was the direction of travel, and each cusp of a three-point turn asked for a turn of
    about 160 degrees on the spot; a QA review)."""
    lonlat = _check_path(lonlat)
    yaw = headings(lonlat)
    if reverse is not None and len(yaw) > 1:
        back = np.asarray(reverse, bool).reshape(-1)[1:]
        yaw[:-1] = np.where(back, np.angle(np.exp(1j * (yaw[:-1] + np.pi))), yaw[:-1])
        yaw[-1] = yaw[-2]
    lines = ["waypoints:"]
    for (lon, lat), y in zip(lonlat, yaw):
        lines += [f"  - latitude: {lat:.9f}", f"    longitude: {lon:.9f}", f"    yaw: {y:.6f}"]
    return "\n".join(lines) + "\n"


def write_nav2_yaml(path: Path | str, lonlat: np.ndarray, overwrite: bool = False,
                    reverse: np.ndarray | None = None) -> None:
    """Write Nav2 GPS waypoints (see ``nav2_yaml_text``) for the path lonlat (M, 2)."""
    atomic.write_text(path, nav2_yaml_text(lonlat, reverse), overwrite)


@dataclass(frozen=True)
class Implement:
    """What switches the implement (sprayer, mower) on at a lane's entry and off at its exit:
    ``servo`` (channel, PWM on, PWM off: MAV_CMD_DO_SET_SERVO) or ``relay`` (instance:
    MAV_CMD_DO_SET_RELAY 1 / 0)."""

    kind: str
    channel: int
    on: int = 1
    off: int = 0

    def item(self, on: bool) -> MissionItem:
        value = self.on if on else self.off
        command = MAV_CMD_DO_SET_SERVO if self.kind == "servo" else MAV_CMD_DO_SET_RELAY
        return MissionItem(command, MAV_FRAME_MISSION, (self.channel, value, 0, 0, 0, 0, 0))


def parse_implement(text: str) -> Implement:
    """``servo:CH:PWM_ON:PWM_OFF`` or ``relay:N`` -> Implement; anything else: InputError."""
    parts = text.split(":")
    try:
        if parts[0] == "servo" and len(parts) == 4:
            channel, on, off = (int(v) for v in parts[1:])
            if channel >= 1 and 0 <= on <= 65535 and 0 <= off <= 65535:
                return Implement("servo", channel, on, off)
        if parts[0] == "relay" and len(parts) == 2 and int(parts[1]) >= 0:
            return Implement("relay", int(parts[1]))
    except ValueError:
        pass
    raise InputError(f"--implement must be servo:CH:PWM_ON:PWM_OFF (channel 1 or more, PWM 0-65535) or relay:N "
                     f"(N 0 or more), whole numbers, got {text!r}")


@dataclass(frozen=True)
class Drive:
    """How the vehicle drives a path (issue 17): ``lanes`` (K, 2) int, the first and last
    vertex of each lane (in the path given to ``write_missions``), ``reverse`` (M,) bool,
    vertex i reached in reverse; the implement and the headland turns' speed, or None."""

    lanes: np.ndarray
    reverse: np.ndarray | None = None
    implement: Implement | None = None
    turn_speed: float | None = None


def drive_commands(kept: np.ndarray, drive: Drive, speed: float | None) -> dict[int, list[MissionItem]]:
    """The commands after each waypoint of the simplified path (``kept``: the indices of the
    original vertices it keeps, which include every lane end and cusp): implement on after
    a lane's entry and off after its exit, DO_CHANGE_SPEED to the turn speed after a lane's
    exit and back to ``speed`` after the next entry, DO_SET_REVERSE at each cusp."""
    after: dict[int, list[MissionItem]] = {}
    pos = {int(v): k for k, v in enumerate(kept)}

    def add(vertex: int, item: MissionItem) -> None:
        after.setdefault(pos[vertex], []).append(item)

    for entry, exit_ in np.asarray(drive.lanes, int).reshape(-1, 2):
        if drive.implement is not None:
            add(entry, drive.implement.item(True))
            add(exit_, drive.implement.item(False))
        if drive.turn_speed is not None:
            add(entry, MissionItem(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, (SPEED_TYPE_GROUND, speed, -1, 0, 0, 0, 0)))
            add(exit_, MissionItem(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION,
                                   (SPEED_TYPE_GROUND, drive.turn_speed, -1, 0, 0, 0, 0)))
    if drive.reverse is not None:
        rev = np.asarray(drive.reverse, bool)[kept]
        for k in np.flatnonzero(rev[1:] != rev[:-1]):  # the leg after waypoint k changes direction
            after.setdefault(int(k), []).append(
                MissionItem(MAV_CMD_DO_SET_REVERSE, MAV_FRAME_MISSION, (float(rev[k + 1]), 0, 0, 0, 0, 0, 0)))
    return after


def split_names(path: Path | str, parts: int) -> list[Path]:
    """The files of a mission split into ``parts`` (``--split``): ``m.waypoints`` gives
    ``m_1.waypoints`` .. ``m_<parts>.waypoints``, numbered to the width of ``parts`` (``m_01``
    .. ``m_12``: a file picker sorted m_10 before m_2); one part keeps the name as given."""
    path = Path(path)
    if parts <= 1:
        return [path]
    width = len(str(parts))
    return [path.with_name(f"{path.stem}_{k:0{width}d}{path.suffix}") for k in range(1, parts + 1)]


def _leading_items(speed: float | None, vehicle: str) -> int:
    """Items a mission holds before its first waypoint: home, then what ``mission_items`` puts
    first ([takeoff], [change speed]). (Counted at 1 m: at 0 m ``mission_items`` refuses a
    copter, and every copter mission to split was refused.)"""
    return len(mission_items(np.zeros((1, 2)), 1.0, speed, vehicle))  # home + those + one waypoint - 1


def _part_after(after: dict[int, list[MissionItem]], lo: int, hi: int, last: bool) -> dict[int, list[MissionItem]]:
    """The commands of the waypoints lo..hi, indexed from 0. A part that is not the last one
    ends at a lane's exit: the commands there for that lane (implement off, turn speed) stay,
    a DO_SET_REVERSE for the leg after it (the next part's) does not, so each part ends
    driving forward."""
    out = {v - lo: list(after[v]) for v in range(lo, hi + 1) if v in after}
    if not last and (hi - lo) in out:
        out[hi - lo] = [it for it in out[hi - lo] if it.command != MAV_CMD_DO_SET_REVERSE]
    return out


def mission_parts(n: int, after: dict[int, list[MissionItem]], boundaries: Sequence[int], max_items: int,
                  speed: float | None = None, vehicle: str = "rover") -> list[tuple[int, int]]:
    """The waypoint ranges (first, last), inclusive, of a mission of ``n`` waypoints split
    into missions of at most ``max_items`` items each (home included): each part as long as
    it fits, ending at one of ``boundaries`` (waypoint indices: the lanes' exits), and the
    next part starting at that same waypoint (where the vehicle stopped). Every part starts
    with its own home, [takeoff] and [speed] items. OutputError when a stretch between two
    boundaries does not fit in ``max_items`` on its own."""
    cost = np.ones(n, int)
    reverse_at = np.zeros(n, int)
    for v, items in after.items():
        cost[v] += len(items)
        reverse_at[v] = sum(it.command == MAV_CMD_DO_SET_REVERSE for it in items)
    csum = np.concatenate([[0], np.cumsum(cost)])
    lead = _leading_items(speed, vehicle)

    def count(lo: int, hi: int) -> int:
        return int(lead + csum[hi + 1] - csum[lo] - (reverse_at[hi] if hi < n - 1 else 0))

    cuts = np.unique([b for b in np.asarray(boundaries, int).ravel() if 0 < b < n - 1])
    parts, lo = [], 0
    while count(lo, n - 1) > max_items:
        ahead = cuts[cuts > lo]
        fits = [int(b) for b in ahead if count(lo, int(b)) <= max_items]
        if not fits:
            hi = int(ahead[0]) if len(ahead) else n - 1
            nth = int(np.searchsorted(cuts, hi)) + 1  # the lane driven nth ends at hi
            th = "th" if 10 <= nth % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(nth % 10, "th")
            # (by its place in the route: "lane 31 in driving order" was read as lane id 31; the
            # tolerance advice did nothing for the grid planner's path)
            raise OutputError(f"the mission cannot be split into missions of at most --max-items {max_items} "
                              f"items: the {nth}{th} lane driven (its order in the lanes layer: {nth - 1}), with "
                              f"the turn into it, alone needs {count(lo, hi)}; raise --max-items, or plan "
                              "smooth lanes (--planner vehicle; a larger --tolerance)")
        hi = fits[-1]
        parts.append((lo, hi))
        lo = hi
    parts.append((lo, n - 1))
    return parts


# at a turning radius > 0 the chords are chosen at this share of the tolerance: the tangent
# polygon's corners lie outside the curve by the chord's sagitta / cos(a / 2), a few per cent more
TANGENT_TOLERANCE_SHARE = 1.0
TANGENT_MIN_LEG_SHARE = 2.0  # a joint closer (x the tolerance) to its neighbour item is not an item


def _tangent_items(lonlat: np.ndarray, tolerance_m: float, forced: list, cusps: np.ndarray,
                   radius_m: float, lanes=None) -> tuple[np.ndarray, np.ndarray]:
    """(simple lonlat (K, 2), kept (K,) the path vertex each item stands for) of a path driven
    on arcs: the path simplified with its turns' straight / curve joints kept (``lanes``
    (L, 2): each lane's first and last vertex; a joint strictly inside one is not), then its kept
    vertices moved onto the tangent polygon (``vehicle.simplify.tangent_corners``; one at an
    inflection becomes two, both standing for it), ``cusps`` (path vertex indices, which are
    in ``forced`` too) and the ends in place; then the items between legs too short for arcs
    of ``radius_m`` dropped where that fits better (``drop_tight_corners``)."""
    frame = local_frame(lonlat)
    e, n = frame.transform(lonlat[:, 0], lonlat[:, 1])
    en = np.column_stack([e, n])
    forced = np.asarray(forced, int)
    ends = np.asarray(lanes, int).reshape(-1, 2) if lanes is not None and len(lanes) else np.zeros((0, 2), int)
    # vertices strictly inside a lane: only the turns' joints are kept (a lane line is a
    # polyline of many small bends, not arcs and straights)
    inside = np.zeros(len(en) + 1, int)
    np.add.at(inside, ends[:, 0] + 1, 1)
    np.add.at(inside, ends[:, 1], -1)
    in_lane = np.cumsum(inside)[:-1] > 0
    joints = simplify.curve_joints(en)
    joints = joints[~in_lane[joints]]
    keep = np.unique(np.concatenate([forced, joints])).astype(int)
    kept = simplify.simplify_indices(en, TANGENT_TOLERANCE_SHARE * tolerance_m, keep)
    # of two vertices kept a few cm apart (a joint beside a lane's end, which is also its
    # turn's start, or beside a chord's end) one goes: no leg of a few mm, whose corners no
    # arc fits. The one neither forced nor a joint goes first, else the joint; never both (a
    # joint between two curves vanished with its neighbour), and only where the chord that
    # replaces it keeps the path within the tolerance
    own = ~np.isin(kept, forced)
    own[[0, -1]] = False
    joint = np.isin(kept, joints)
    leg = np.hypot(*np.diff(en[kept], axis=0).T)
    gone = np.zeros(len(kept), bool)
    x, y = np.ascontiguousarray(en[:, 0]), np.ascontiguousarray(en[:, 1])

    def within(k: int) -> bool:  # the path stays within the tolerance once kept[k] goes
        a = k - 1
        while gone[a]:
            a -= 1
        b = k + 1
        while gone[b]:
            b += 1
        return simplify._chord_ok(x, y, int(kept[a]), int(kept[b]), tolerance_m)

    for i in np.flatnonzero(leg < TANGENT_MIN_LEG_SHARE * tolerance_m):
        if gone[i] or gone[i + 1]:
            continue
        for k in sorted((k for k in (i, i + 1) if own[k]), key=lambda k: (bool(joint[k]), -k)):
            if within(k):
                gone[k] = True
                break
    kept = kept[~gone]
    # a chord in a lane: its first vertex is the lane's entry or inside it, its last the exit or inside
    entry, exit_ = np.zeros(len(en), bool), np.zeros(len(en), bool)
    entry[ends[:, 0]], exit_[ends[:, 1]] = True, True
    a, b = kept[:-1], kept[1:]
    lane_chord = (entry[a] | in_lane[a]) & (exit_[b] | in_lane[b]) & ~(exit_[a] & ~entry[a])
    # (a lane's end items never move into the lane: the implement switches there)
    moved, owner = simplify.tangent_corners(en, kept, tolerance_m, fixed=cusps, whole=forced,
                                            chords_as_they_are=lane_chord, not_back=ends[:, 1], not_forward=ends[:, 0])
    kept = kept[owner]  # (a vertex at an inflection became two: its commands follow the second)
    stay = simplify.drop_tight_corners(en, moved, kept, ~np.isin(kept, forced), radius_m, tolerance_m)
    moved, kept = moved[stay], kept[stay]
    lon, lat = frame.transform(moved[:, 0], moved[:, 1], direction="INVERSE")
    simple = np.column_stack([lon, lat])
    same = np.all(moved == en[kept], axis=1)
    simple[same] = lonlat[kept[same]]  # (unmoved items keep their coordinates to the last bit)
    return simple, kept


@dataclass(frozen=True)
class Missions:
    """What ``write_missions`` wrote: the simplified path, lonlat (K, 2), the files, and the
    waypoint ranges (first, last) of each part when the mission was split (one: not split)."""

    simple: np.ndarray
    files: tuple[Path, ...]
    parts: tuple[tuple[int, int], ...]


def write_missions(
    lonlat: np.ndarray,
    keep: Sequence[int] | np.ndarray | None = None,
    mavlink: Path | str | None = None,
    qgc: Path | str | None = None,
    nav2: Path | str | None = None,
    altitude: float = 0.0,
    speed: float | None = None,
    simplify_m: float = DEFAULT.mission_simplify_m,
    vehicle: str = "rover",
    overwrite: bool = False,
    drive: Drive | None = None,
    max_items: int = DEFAULT.mission_max_items,
    split: bool = False,
    remedy: str | None = None,
    turning_radius_m: float = 0.0,
) -> Missions:
    """Simplify the path lonlat (M, 2) keeping the vertices ``keep`` and write the missions asked.

    drive: the lanes, cusps, implement and turn speed (their vertices are kept and get their
    commands, see ``drive_commands``). A MAVLink or QGC mission of more than ``max_items``
    items (home included: what an autopilot stores) is refused (OutputError), or with
    ``split`` written as several missions of at most ``max_items`` items each, cut at lane
    exits (``mission_parts``; files named by ``split_names``); Nav2's YAML has no item limit
    and stays one file. Every output is checked before anything is written (exists without
    ``overwrite``, folder missing or read-only) and the files appear together (atomically).
    remedy: what the refusal advises instead of ``deepway plan``'s options (``deepway export``
    has no --max-items, --tolerance or --split).
    turning_radius_m > 0 (a vehicle that turns on arcs, ``--turning-radius``): the items lie
    on the curves' tangent polygon (``vehicle.simplify.tangent_corners``), the path's straights
    and curves kept apart (``curve_joints``), so that arcs of that radius tangent to each two
    legs fit between the items (on the curves' own vertices they need arcs a few per cent
    tighter at every corner); cusps do not move.
    """
    outputs = [p for p in (mavlink, qgc, nav2) if p is not None]
    atomic.check_writable(outputs, overwrite)
    lonlat = _check_path(lonlat)
    from ..options import MAX_ITEMS, check, check_mission, check_turn_speed

    check_mission(vehicle, altitude, speed, simplify_m, prefix="")
    check("--max-items", max_items, MAX_ITEMS)
    if drive is not None:
        check_turn_speed(drive.turn_speed, speed)
    forced = [] if keep is None else list(np.asarray(keep, int))
    cusps = np.zeros(0, int)
    if drive is not None:
        forced += list(np.asarray(drive.lanes, int).ravel())
        if drive.reverse is not None:
            cusps = np.flatnonzero(np.diff(np.asarray(drive.reverse, bool)))
            forced += list(cusps)
    if turning_radius_m > 0 and simplify_m > 0 and len(lonlat) > 2:
        simple, kept = _tangent_items(lonlat, simplify_m, forced, cusps, turning_radius_m,
                                      None if drive is None else drive.lanes)
    else:
        kept = simplify_indices(lonlat, simplify_m, np.unique(np.asarray(forced, int)) if forced else None)
        simple = lonlat[kept]
    after = drive_commands(kept, drive, speed) if drive is not None else {}
    parts = [(0, len(simple) - 1)]
    if mavlink is not None or qgc is not None:
        count = 1 + len(mission_items(simple, altitude, speed, vehicle, after))
        if count > max_items:
            if not split:
                # every vertex forced (the grid planner's path: each keeps the clearance to the
                # next), so no tolerance drops one: the advice names what can
                fewer = ("drive smooth lanes with --planner vehicle (a straight lane is 2 items)"
                         if len(np.unique(forced)) >= len(lonlat) else "raise the tolerance")
                names = ", ".join(str(p) for p in (mavlink, qgc) if p is not None)
                limit = f"--max-items {max_items}" if remedy is None else str(max_items)
                advice = remedy or f"{fewer}, plan fewer lanes per mission, or --split it into several"
                raise OutputError(f"{names}: the mission has {count} items, more than {limit} (MAVLink "
                                  f"counts at most 65535; small autopilots store a few hundred): {advice}")
            pos = {int(v): k for k, v in enumerate(kept)}
            if drive is not None and len(drive.lanes):
                bounds = [pos[int(v)] for v in np.asarray(drive.lanes, int).reshape(-1, 2)[:, 1]]
            else:  # no lanes known: the vertices kept (the lane ends)
                bounds = [pos[int(v)] for v in forced if int(v) in pos]
            parts = mission_parts(len(simple), after, bounds, max_items, speed, vehicle)
    names = {k: split_names(p, len(parts)) for k, p in (("mavlink", mavlink), ("qgc", qgc)) if p is not None}
    files = [p for ps in names.values() for p in ps] + ([Path(nav2)] if nav2 is not None else [])
    if len(parts) > 1:  # the parts' own names (the names given were checked above)
        atomic.check_writable(files, overwrite)
    with atomic.all_or_nothing():
        for k, (lo, hi) in enumerate(parts):
            sub, sub_after = simple[lo : hi + 1], _part_after(after, lo, hi, k == len(parts) - 1)
            if mavlink is not None:
                write_wpl(names["mavlink"][k], sub, altitude, speed, overwrite, vehicle, sub_after)
            if qgc is not None:
                write_qgc_plan(names["qgc"][k], sub, altitude, speed, vehicle, overwrite, sub_after)
        if nav2 is not None:
            back = None if drive is None or drive.reverse is None else np.asarray(drive.reverse, bool)[kept]
            write_nav2_yaml(nav2, simple, overwrite, back)
    return Missions(simple, tuple(files), tuple(parts))


@dataclass(frozen=True)
class ExportedMission:
    """One path's missions written by ``export_missions``: its field id, the path's points
    before and after simplification, and the files written."""

    field_id: str
    points_in: int
    points_out: int
    files: tuple[Path, ...]
    lane_ends_known: bool = True  # False: no waypoints for this path (a simplification may drop lane ends)


def mission_names(outputs: dict[str, Path], field_ids: list[str]) -> list[dict[str, Path]]:
    """One set of mission files per field: the names as given for one field, else
    ``<stem>_<field id>.<ext>`` (ids made safe and unique)."""
    from .formats import safe_name

    if len(field_ids) == 1:
        return [dict(outputs)]
    ids = [safe_name(f) for f in field_ids]
    if len(set(ids)) < len(ids):
        ids = [f"{i}_{f}" for i, f in enumerate(ids, start=1)]
    return [{k: p.with_name(f"{p.stem}_{fid}{p.suffix}") for k, p in outputs.items()} for fid in ids]


# ``deepway export``'s advice for a mission over MAVLink's 65,535 items
EXPORT_REMEDY = ("simplify it (--simplify S, in m; lane ends are kept), or write the missions with deepway plan "
                 "(--mavlink / --qgc with --max-items N --split)")


def export_missions(path_file: Path | str, outputs: dict[str, Path], waypoints: Path | str | None = None,
                    altitude: float = 0.0, speed: float | None = None, simplify_m: float = 0.0,
                    vehicle: str = "rover", overwrite: bool = False) -> list[ExportedMission]:
    """``deepway export``: the missions (``outputs``: mavlink / qgc / nav2 -> file) of every path
    of a planned path file, keeping the lane ends (its waypoints, or those of ``waypoints``).
    simplify_m 0 (the default): the path's own vertices, which keep its clearance.
    Every output is checked before any is written, and a path that fails leaves no mission of
    the others."""
    from .vector import read_paths, read_waypoints

    atomic.check_writable(list(outputs.values()), overwrite)
    paths = read_paths(path_file)
    wps = read_waypoints(path_file)
    if waypoints is not None:
        wps.update(read_waypoints(waypoints))
    field_ids = [str(attrs.get("field_id") or "") for _, attrs in paths]
    names = mission_names(outputs, field_ids)
    atomic.check_writable([p for n in names for p in n.values()], overwrite)
    done = []
    for (_, attrs), fid in zip(paths, field_ids):
        legs = attrs.get("reverse_legs")
        if legs is not None and legs == legs and int(legs) > 0:
            # (the path file holds no record of which legs are driven in reverse: the mission
            # written from it drove a three-point turn's reverse legs forward; a QA review)
            raise OutputError(f"{path_file}: {fid or 'the path'} drives {int(legs)} legs in reverse (planned with "
                              "--reverse), which a mission from the path file cannot tell: use the missions deepway "
                              "plan wrote (--mavlink, --qgc, --nav2)")
    with atomic.all_or_nothing():
        for (lonlat, _), fid, out in zip(paths, field_ids, names):
            lane_ends = wps.get(fid)
            if lane_ends is None and len(paths) == 1 and len(wps) == 1:
                (lane_ends,) = wps.values()
            keep = vertex_indices(lonlat, lane_ends) if lane_ends is not None else None
            simple = write_missions(lonlat, keep, altitude=altitude, speed=speed, simplify_m=simplify_m,
                                    vehicle=vehicle, overwrite=overwrite, remedy=EXPORT_REMEDY, **out).simple
            done.append(ExportedMission(fid or Path(path_file).stem, len(lonlat), len(simple), tuple(out.values()),
                                        lane_ends is not None))
    return done
