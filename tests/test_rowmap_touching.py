"""Rows of the rows layer where they bend across the field's mean direction or touch their
neighbour across a lane (satellite_curved_dev's masks: 14 of 20 fields had half their rows
or fewer in the layer, img105 3 rows for 20 lanes)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rowfields import straight_field
from test_rowmap import abba, drawn_rows

from deepway_gis.rows.geometry import close_along, open_along
from deepway_gis.rows.rowmap import row_map

NO_LANES = abba(np.zeros((0, 2)), np.zeros((0, 2)))


def semicircles(n_rows: int = 7, spacing: float = 12.0, thickness: int = 6, size: int = 300):
    """Concentric half circles (rows that turn through 180 degrees, as in a bowl-shaped
    vineyard), lanes half a spacing wide: along the field's mean direction a line 0.8
    spacings long crosses the lanes where the rows run across it."""
    mask = np.zeros((size, size), np.uint8)
    c = (size // 2, 40)
    radii = [int(round(60 + k * spacing)) for k in range(n_rows)]
    for r in radii:
        cv2.ellipse(mask, c, (r, r), 0, 0, 180, 1, thickness)
    return mask.astype(bool), np.array(c, float) + 0.5, radii


def test_rows_bending_across_the_fields_direction_stay_apart():
    mask, centre, radii = semicircles()
    n_drawn = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)[0] - 1
    assert n_drawn == len(radii)
    rm = row_map(mask, NO_LANES, spacing_px=12.0)
    assert len(rm.rows) == len(radii)
    for row, r in zip(sorted(rm.rows, key=lambda row: np.hypot(*(row.xy - centre).T).mean()), radii):
        dist = np.hypot(*(row.xy - centre).T)
        # each row's centre line on its own arc (the tips' points run out along the tangent)
        assert np.median(np.abs(dist - r)) < 1.0
        assert row.length_px > 2.5 * r  # a half circle is pi r long: not a chord across it


@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0])
def test_rows_touching_across_their_lane_are_two_rows(angle):
    mask, a, b = straight_field(angle_deg=angle, thickness=4)
    t = np.radians(angle)
    u, n, centre = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)]), np.array([120.0, 120.0])
    offsets = drawn_rows(mask, lambda p: (p - centre) @ n)
    touched = mask.astype(np.uint8)
    # rows 3 and 4 meet across their lane for 6 px (canopies that touch), 20 px from the middle
    mid = centre + 0.5 * (offsets[3] + offsets[4]) * n + 20 * u
    for s in np.linspace(-3, 3, 13):
        p = mid + s * u
        q0, q1 = p - 0.5 * (offsets[4] - offsets[3]) * n, p + 0.5 * (offsets[4] - offsets[3]) * n
        cv2.line(touched, tuple(int(v) for v in np.floor(q0)), tuple(int(v) for v in np.floor(q1)), 1, 2)
    touched = touched.astype(bool)
    assert cv2.connectedComponents(touched.astype(np.uint8), connectivity=8)[0] - 1 == 7  # two rows joined
    rm = row_map(touched, abba(a, b))
    assert len(rm.rows) == 8
    tol = 1.0
    for row, off in zip(sorted(rm.rows, key=lambda row: float(np.mean((row.xy - centre) @ n))), offsets):
        d = (row.xy - centre) @ n
        assert np.median(np.abs(d - off)) < tol  # on its own row, not between the two
        assert row.length_px == pytest.approx(150.0, abs=8.0)


def test_a_row_opened_along_itself_keeps_its_pixels_and_closing_fills_its_holes():
    mask, _, _ = straight_field(angle_deg=30.0, thickness=3)
    angles = np.full(mask.shape, np.radians(30.0), np.float32)
    opened = open_along(mask, angles, 9, base=np.radians(30.0))
    assert opened.sum() >= 0.9 * mask.sum() and not (opened & ~mask).any()
    holed = mask.copy()
    t = np.radians(30.0)
    for k in range(-2, 3):  # a 4 px hole across every row, at the middle
        p = np.array([120.0, 120.0]) + k * np.array([np.cos(t), np.sin(t)])
        cv2.line(holed.view(np.uint8), (int(p[0] - 60 * np.sin(t)), int(p[1] + 60 * np.cos(t))),
                 (int(p[0] + 60 * np.sin(t)), int(p[1] - 60 * np.cos(t))), 0, 1)
    closed = close_along(holed, angles, 9, base=t)
    n_holed = cv2.connectedComponents(holed.astype(np.uint8), connectivity=8)[0] - 1
    n_closed = cv2.connectedComponents(closed.astype(np.uint8), connectivity=8)[0] - 1
    assert n_holed == 16 and n_closed == 8


def test_a_row_through_a_hairpin_keeps_its_centre_line_on_the_row():
    """Slices across a U-shaped row's principal axis cut both its arms: the centre line ran
    between them, across the corner (satellite_curved_dev img105's top rows)."""
    t = np.linspace(np.pi, 0, 40)
    centre = np.concatenate([np.stack([np.full(30, 60.0), np.linspace(200, 80, 30)], 1),
                             np.stack([80 + 20 * np.cos(t), 80 - 20 * np.sin(t)], 1),
                             np.stack([np.full(30, 100.0), np.linspace(80, 200, 30)], 1)])
    mask = np.zeros((240, 200), np.uint8)
    cv2.polylines(mask, [np.round(centre - 0.5).astype(np.int32)], False, 1, 5)
    rm = row_map(mask.astype(bool), NO_LANES, spacing_px=12.0)
    assert len(rm.rows) == 1
    (row,) = rm.rows
    drawn = 2 * 120 + np.pi * 20
    assert row.length_px == pytest.approx(drawn, rel=0.06)
    d = np.min(np.hypot(*(row.xy[:, None, :] - centre[None, :, :]).transpose(2, 0, 1)), axis=1)
    assert np.median(d) < 1.0 and d[1:-1].max() < 2.5  # (the ends run out to the tips, past the drawn line)
