"""The public dataset format: PNG/CSV round trip, the +0.5 convention, natural order, errors."""

from __future__ import annotations

import numpy as np
import pytest

from deepway_gis.learn.dataset import image_names, read_dataset, read_waypoints_csv, write_field_png, write_waypoints_csv
from deepway_gis.errors import InputError, OutputError
from deepway_gis.learn.synth import generate_field
from deepway_gis.learn.synth_files import SynthOptions, write_dataset


def test_round_trip_of_a_generated_dataset(tmp_path):
    write_dataset(tmp_path, 12, seed=4, options=SynthOptions(size=256), workers=1)
    records = list(read_dataset(tmp_path))
    assert [r.name for r in records] == [f"img{i}" for i in range(12)]  # img10 after img9
    for i, rec in enumerate(records):
        f = generate_field(4, i, 256, 256)
        assert np.array_equal(rec.mask, f.mask)
        assert np.array_equal(rec.xy, np.floor(f.waypoints) + 0.5)  # pixel index + 0.5
        assert np.array_equal(rec.classes, f.classes)
    assert len(list(read_dataset(tmp_path, limit=3))) == 3


def test_png_has_rows_black_on_white(tmp_path):
    import cv2

    mask = np.zeros((20, 30), bool)
    mask[5:8, 2:20] = True
    write_field_png(tmp_path / "img0.png", mask)
    img = cv2.imread(str(tmp_path / "img0.png"), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint8 and img.ndim == 2
    assert set(np.unique(img[mask])) == {0} and set(np.unique(img[~mask])) == {255}


def test_csv_without_class_and_another_annotation_file(tmp_path):
    mask = np.zeros((20, 20), bool)
    mask[:, 5] = True
    write_field_png(tmp_path / "img0.png", mask)
    write_field_png(tmp_path / "img2.png", mask)
    xy = np.array([[3.7, 4.2], [10.0, 11.99]])
    write_waypoints_csv(tmp_path / "paper.csv", [("img0", xy, None)], with_class=False)
    assert (tmp_path / "paper.csv").read_text().splitlines() == ["N_img,x_wp,y_wp", "img0,3,4", "img0,10,11"]
    recs = list(read_dataset(tmp_path, annotation="paper.csv"))
    assert recs[0].classes is None
    assert np.array_equal(recs[0].xy, [[3.5, 4.5], [10.5, 11.5]])
    assert recs[1].name == "img2" and recs[1].xy.shape == (0, 2)


def test_not_a_dataset(tmp_path):
    with pytest.raises(InputError):
        list(read_dataset(tmp_path / "missing"))
    with pytest.raises(InputError):
        list(read_dataset(tmp_path))  # no images
    write_field_png(tmp_path / "img0.png", np.zeros((4, 4), bool))
    with pytest.raises(InputError):
        list(read_dataset(tmp_path))  # no annotation
    (tmp_path / "waypoints.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(InputError):
        list(read_dataset(tmp_path))
    (tmp_path / "waypoints.csv").write_text("N_img,x_wp,y_wp,class\nimg0,1,x,0\n")
    with pytest.raises(InputError, match="line 2"):
        read_waypoints_csv(tmp_path / "waypoints.csv")


def test_outputs_are_not_overwritten_by_default(tmp_path):
    write_waypoints_csv(tmp_path / "w.csv", [])
    with pytest.raises(OutputError):
        write_waypoints_csv(tmp_path / "w.csv", [])
    write_waypoints_csv(tmp_path / "w.csv", [], overwrite=True)
    assert image_names(tmp_path) == []


def test_dataset_stats_measure_the_generated_fields(tmp_path):
    from deepway_gis.learn.dataset import dataset_stats

    write_dataset(tmp_path, 4, seed=9, options=SynthOptions(size=400), workers=1)
    st = dataset_stats(tmp_path)
    fields = [generate_field(9, i, 400, 400) for i in range(4)]
    assert list(st.rows) == [f.n_rows for f in fields]
    assert np.all(st.extent_px <= 400)
    truth = np.array([f.row_spacing_px for f in fields])
    assert len(st.spacing_px) == 4
    assert np.allclose(st.spacing_px, truth, rtol=0.15)
