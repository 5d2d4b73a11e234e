"""How mask values say "row" (issue 15): binary, soft (thresholded, with a note), classed
(a clear error naming the values, or --rows-value)."""

from __future__ import annotations

import numpy as np
import pytest

from deepway_gis.field import raster as field
from deepway_gis.errors import InputError

from test_field import rows, write_tif


def _soft(m: np.ndarray) -> np.ndarray:
    """A probability map of a 0/1 mask: rows 0.6-1.0, background 0.0-0.4, grey edges."""
    rng = np.random.default_rng(3)
    return np.where(m > 0, rng.uniform(0.6, 1.0, m.shape), rng.uniform(0.0, 0.4, m.shape)).astype(np.float32)


def test_soft_float_mask_is_thresholded_half_way_with_a_note(tmp_path):
    m = rows()
    info = field.open_field(write_tif(tmp_path / "p.tif", _soft(m)))
    assert info.threshold == pytest.approx(0.5, abs=0.01)
    assert "soft mask" in info.values_note and "--threshold" in info.values_note
    occ, _ = field.read_mask(info)
    np.testing.assert_array_equal(occ, m > 0)
    info = field.open_field(tmp_path / "p.tif", threshold=0.95)
    assert field.read_mask(info)[0].sum() < (m > 0).sum() / 4


def test_grey_edged_uint8_mask_is_soft(tmp_path):
    m = rows().astype(np.float32) * 255
    grey = np.clip(m + np.random.default_rng(1).integers(-30, 31, m.shape), 0, 255).astype(np.uint8)
    info = field.open_field(write_tif(tmp_path / "jpeg_like.tif", grey))
    assert info.threshold == pytest.approx(127.5) and "soft mask" in info.values_note
    np.testing.assert_array_equal(field.read_mask(info)[0], m > 0)


def test_three_valued_mask_is_refused_naming_the_values_unless_rows_value(tmp_path):
    m = rows().astype(np.uint8)
    m[:5] = 2  # a third class: a track along the top
    path = write_tif(tmp_path / "classes.tif", m)
    with pytest.raises(InputError) as err:
        field.open_field(path)
    msg = str(err.value)
    assert "3 distinct values (0, 1, 2)" in msg and "--rows-value" in msg and "\n" not in msg
    info = field.open_field(path, rows_value=1)
    np.testing.assert_array_equal(field.read_mask(info)[0], m == 1)
    with pytest.raises(InputError, match="no pixel has the value 7"):
        field.open_field(path, rows_value=7)


def test_binary_masks_are_unchanged(tmp_path):
    info = field.open_field(write_tif(tmp_path / "b.tif", rows() * 255))
    assert info.threshold is None and info.rows_value is None and info.values_note is None


def test_cli_says_so_soft_note_three_values_error_and_inverted_warning_with_quiet(tmp_path):
    from test_plan_cli import _one_line, deepway, tiny_model

    model = tiny_model(tmp_path / "tiny.onnx")
    m = rows(200, 240, spacing=12)
    classes = m.copy()
    classes[:5] = 2
    _one_line(deepway("plan", "--model", model, write_tif(tmp_path / "c.tif", classes), "-o", tmp_path / "c.geojson"),
              2, "3 distinct values (0, 1, 2)")
    res = deepway("plan", "--model", model, write_tif(tmp_path / "p.tif", _soft(m)), "-o", tmp_path / "p.geojson")
    assert "soft mask" in " ".join(res.stderr.split()) and "Traceback" not in res.output
    res = deepway("plan", "--model", model, write_tif(tmp_path / "i.tif", 1 - m), "-o", tmp_path / "i.geojson", "-q")
    assert "deepway: warning:" in res.stderr and "looks inverted" in res.stderr


@pytest.mark.parametrize("low, high, dtype", [(20, 220, np.uint8), (0.1, 0.9, np.float32)])
def test_two_values_neither_zero_are_read_as_rows_and_background(tmp_path, low, high, dtype):
    """A mask of two values neither of which is zero: non-zero was every px ("every valid
    pixel is occupied", and --invert then "no occupied pixels"); the larger is the rows, half
    way, with a note (found by a QA review), the smaller with --invert."""
    m = rows()
    info = field.open_field(write_tif(tmp_path / "two.tif", np.where(m > 0, high, low).astype(dtype)))
    assert info.threshold == pytest.approx((low + high) / 2) and "neither zero" in info.values_note
    np.testing.assert_array_equal(field.read_mask(info)[0], m > 0)
    inverted = field.open_field(tmp_path / "two.tif", invert=True)
    np.testing.assert_array_equal(field.read_mask(inverted)[0], m == 0)


def test_info_takes_the_value_options_its_messages_name(tmp_path):
    """`deepway info` told the user to pass --rows-value V or --threshold T and then refused
    both; it takes them, and says what counts as a row."""
    from test_plan_cli import deepway

    m = rows(200, 240, spacing=12).astype(np.uint8)
    classes = m.copy()
    classes[:5] = 2
    path = write_tif(tmp_path / "c.tif", classes)
    res = deepway("info", path)
    assert res.exit_code == 2 and "--rows-value" in res.output
    res = deepway("info", path, "--rows-value", "1")
    assert res.exit_code == 0, res.output
    assert "value 1 = occupied" in res.stdout
    res = deepway("info", write_tif(tmp_path / "p.tif", _soft(m)), "--threshold", "0.7")
    assert res.exit_code == 0 and "values >= 0.7 = occupied" in res.stdout


@pytest.mark.parametrize("extra", [["--invert"], ["--threshold", "0.5"]])
def test_rows_value_takes_no_threshold_or_invert(tmp_path, extra):
    """--rows-value names the rows' value exactly: --invert and --threshold beside it were
    accepted and ignored (a QA review); they are refused, for plan and info alike."""
    from test_plan_cli import _one_line, deepway

    m = rows(200, 240, spacing=12).astype(np.uint8)
    m[:5] = 2
    path = write_tif(tmp_path / "c.tif", m)
    _one_line(deepway("plan", path, "-o", tmp_path / "o.geojson", "--rows-value", "1", *extra), 2, "--rows-value 1")
    _one_line(deepway("info", path, "--rows-value", "1", *extra), 2, extra[0])
