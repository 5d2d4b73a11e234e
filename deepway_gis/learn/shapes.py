"""Row shapes of real vineyards for the generator (issue 16): L bends, S curves, fans, and
irregular field boundaries (``deepway synth --shapes``).

The rows of a shaped field are offsets of one guide curve: a straight line with one or two
bends of 20-100 degrees between straight pieces. A bend is an arc of radius R on the guide
(3-12 row spacings, or under one spacing for the sharp corners of L-shaped blocks); the row at
offset v from the guide takes the concentric arc of radius R - v on the inner side, R + v on
the outer one, and where that radius would fall to zero or below, the sharp corner where its
two straight pieces meet (the mitre point). So every row is the set of points at distance v
from the guide, as real rows planted parallel to their neighbour are: the spacing is the same
all along the rows, and a corner that is round for the outer rows is sharp for the inner ones
(satellite_curved_dev img130, img128, img108, img146). A row whose straight piece between
two bends would run backwards (the offset of an S curve too deep inside both bends) is left
out.

A fan (img113, img118, img124) then bends the whole frame around a focus: the lines across
the rows become arcs around it and the rows rays from it, so the spacing grows linearly along
the rows by a factor (1 - f) to (1 + f) across the field, f = FAN.

Everything is in the generator's frame (px, x = column, y = row); the shape is drawn in a local
frame whose x axis is the rows' first direction u and y axis their normal n, centred on the
field's centre, and the rows are returned sampled at 1 px of arc length.
"""

from __future__ import annotations

import numpy as np

P_BENDS = (0.15, 0.55, 0.30)  # no bend (a fan, or straight rows in an irregular field), one, two
BEND_DEG = (20.0, 100.0)
P_SHARP = 0.4  # a sharp corner (radius under a spacing): L-shaped blocks; else a round bend
SHARP_RADIUS_SPACINGS = (0.0, 1.0)
ROUND_RADIUS_SPACINGS = (3.0, 12.0)  # issue 16: curvature radius down to 3 spacings
P_S_CURVE = 0.7  # two bends: opposite turns (an S), else the same way (a U or a double L)
BEND_START = (-0.5, 0.1)  # the first bend starts this far along the rows, of the field's radius
BETWEEN_BENDS = (0.1, 0.6)  # straight piece between two bends, of the field's radius
P_FAN = 0.35
FAN = (0.15, 0.45)  # spacing (1 - f) to (1 + f) across the field
P_IRREGULAR = 0.6  # the field boundary is wavy: rows of different lengths in one block
IRREGULAR = (0.04, 0.18)  # radial amplitude, of the distance to the boundary's centre
FAR = -1.0e5  # padding: a point outside every image


def draw_shape(rng: np.random.Generator, spacing: float, radius: float) -> dict:
    """A random shape: bends (angle rad, guide radius px), the straight pieces between them
    (px), where the first bend starts (px along u), and the fan factor (0: none) with its sign.
    radius: the field's radius around its centre, px."""
    n_bends = int(rng.choice(3, p=P_BENDS))
    bends = []
    sign = rng.choice([-1.0, 1.0])
    for i in range(n_bends):
        if i and rng.random() < P_S_CURVE:
            sign = -sign
        angle = np.radians(rng.uniform(*BEND_DEG)) * sign
        r_sp = rng.uniform(*SHARP_RADIUS_SPACINGS) if rng.random() < P_SHARP else rng.uniform(*ROUND_RADIUS_SPACINGS)
        bends.append((float(angle), float(r_sp * spacing)))
    between = [float(rng.uniform(*BETWEEN_BENDS) * radius) for _ in range(max(n_bends - 1, 0))]
    fan = float(rng.uniform(*FAN)) if (rng.random() < P_FAN or n_bends == 0) else 0.0
    return {"bends": bends, "between": between, "start": float(rng.uniform(*BEND_START) * radius),
            "fan": fan, "fan_sign": float(rng.choice([-1.0, 1.0])), "radius": float(radius)}


def _d(theta: float) -> np.ndarray:
    return np.array([np.cos(theta), np.sin(theta)])


def _left(theta: float) -> np.ndarray:
    return np.array([-np.sin(theta), np.cos(theta)])


def _guide(shape: dict) -> list[tuple]:
    """Per bend: (start tangent point T, heading before, angle, radius, centre C, end point E)."""
    out = []
    p, theta = np.array([shape["start"], 0.0]), 0.0
    for i, (angle, radius) in enumerate(shape["bends"]):
        s = 1.0 if angle > 0 else -1.0
        c = p + s * radius * _left(theta)
        e = c - s * radius * _left(theta + angle)
        out.append((p, theta, angle, radius, c, e))
        theta += angle
        p = e + (shape["between"][i] * _d(theta) if i < len(shape["between"]) else 0.0)
    return out


def _row_vertices(shape: dict, guide: list[tuple], v: float, length: float) -> np.ndarray | None:
    """Vertices (local frame) of the row at offset v from the guide, or None when its offset is
    degenerate (a straight piece running backwards between two bends)."""
    if not guide:
        return np.array([[-length, v], [length, v]])
    pts = [guide[0][0] + v * _left(0.0) - length * _d(0.0)]
    prev_end, prev_theta = None, 0.0
    for t, theta, angle, radius, c, e in guide:
        s = 1.0 if angle > 0 else -1.0
        r = radius - s * v
        tv, ev = t + v * _left(theta), e + v * _left(theta + angle)
        if r > 0.5:
            start = tv
            phi0 = np.arctan2(*(tv - c)[::-1])
            k = max(2, int(np.ceil(abs(angle) * r)) + 1)
            phi = phi0 + np.linspace(0.0, angle, k)
            arc = c + r * np.stack([np.cos(phi), np.sin(phi)], axis=1)
            end = ev
        else:  # the corner of the two straight pieces
            a = np.linalg.solve(np.stack([_d(theta), -_d(theta + angle)], axis=1), ev - tv)[0]
            start = end = tv + a * _d(theta)
            arc = start[None]
        if prev_end is not None and float(np.dot(start - prev_end, _d(prev_theta))) < 0:
            return None
        pts.extend(arc)
        prev_end, prev_theta = end, theta + angle
    pts.append(prev_end + length * _d(prev_theta))
    return np.array(pts)


def _resample(vertices: np.ndarray, step: float = 1.0) -> np.ndarray:
    seg = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    vertices = vertices[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(vertices, axis=0), axis=1))])
    t = np.arange(0.0, s[-1] + 1e-9, step)
    return np.stack([np.interp(t, s, vertices[:, 0]), np.interp(t, s, vertices[:, 1])], axis=1)


def _fan(shape: dict, local: np.ndarray) -> np.ndarray:
    """Bend the local frame around a focus on the x axis: spacing x (1 +- fan) at +-radius."""
    f = shape["fan"]
    if f <= 0:
        return local
    r0 = shape["radius"] / f
    sx = shape["fan_sign"]
    xf = np.maximum(sx * local[:, 0], -0.8 * r0)
    ang = local[:, 1] / r0
    rr = r0 + xf
    return np.stack([sx * (rr * np.cos(ang) - r0), rr * np.sin(ang)], axis=1)


def row_points(shape: dict, centre: np.ndarray, u: np.ndarray, n: np.ndarray, v: np.ndarray,
               reach: float) -> np.ndarray:
    """(R, T, 2) px: every row's centre line at 1 px steps, padded with FAR points (outside
    every image) to one length; rows whose offset is degenerate are all FAR."""
    guide = _guide(shape)
    length = 2.0 * reach
    rows = []
    for vi in v:
        verts = _row_vertices(shape, guide, float(vi), length)
        if verts is None:
            rows.append(np.full((1, 2), FAR))
            continue
        local = _resample(_fan(shape, _resample(verts)))
        rows.append(centre + local[:, :1] * u + local[:, 1:] * n)
    t = max(len(r) for r in rows)
    out = np.full((len(rows), t, 2), FAR)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def irregular_border(rng: np.random.Generator, poly: np.ndarray) -> np.ndarray:
    """The convex field polygon with a wavy boundary: densified to about 48 vertices, each
    moved radially by a smooth random function of the angle around the centre."""
    if rng.random() >= P_IRREGULAR:
        return poly
    closed = np.concatenate([poly, poly[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], 49)[:-1]
    dense = np.stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])], axis=1)
    c = poly.mean(axis=0)
    rel = dense - c
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    amp = rng.uniform(*IRREGULAR)
    wave = np.zeros(len(dense))
    for k in rng.choice(np.arange(2, 9), size=3, replace=False):
        wave += rng.normal() * np.sin(k * ang + rng.uniform(0, 2 * np.pi))
    wave *= amp / max(np.abs(wave).max(), 1e-9)
    return c + rel * (1.0 + wave)[:, None]
