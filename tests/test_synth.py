"""The synthetic field generator: determinism, waypoints, rows, placements, GeoTIFFs, CLI."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import rasterio
from pyproj import Geod, Transformer
from typer.testing import CliRunner

from deepway_gis.cli.app import app
from deepway_gis.errors import InputError
from deepway_gis.learn.synth import MIN_ROWS, SPACING_PX, generate_field
from deepway_gis.learn.synth_files import field_location, write_geotiff

FIELDS = range(12)


@pytest.fixture(scope="module")
def straight():
    return [generate_field(7, i) for i in FIELDS]


@pytest.fixture(scope="module")
def curved():
    return [generate_field(7, i, curved=True) for i in FIELDS]


def test_same_seed_and_index_give_the_same_field():
    a, b = generate_field(3, 5, curved=True), generate_field(3, 5, curved=True)
    assert np.array_equal(a.mask, b.mask)
    assert np.array_equal(a.waypoints, b.waypoints)
    assert np.array_equal(a.classes, b.classes)
    c = generate_field(3, 6, curved=True)
    assert not np.array_equal(a.mask, c.mask)


def test_one_a_and_one_b_waypoint_per_lane(straight, curved):
    for f in straight + curved:
        assert f.n_rows >= MIN_ROWS
        assert len(f.waypoints) == 2 * (f.n_rows - 1)
        assert np.sum(f.classes == 0) == np.sum(f.classes == 1)
        assert np.array_equal(f.lane, np.repeat(np.arange(f.n_rows - 1), 2))


def test_waypoints_inside_the_image_and_off_the_rows(straight, curved):
    for f in straight + curved:
        h, w = f.mask.shape
        assert np.all((f.waypoints >= 0) & (f.waypoints < [w, h]))
    for fields, allowed in ((straight, 0.0), (curved, 0.02)):
        on_row = total = 0
        for f in fields:
            idx = np.floor(f.waypoints).astype(int)
            on_row += int(f.mask[idx[:, 1], idx[:, 0]].sum())
            total += len(idx)
        assert on_row <= allowed * total


@pytest.mark.slow
def test_waypoints_lie_between_the_two_rows_of_their_lane(straight):
    for f in straight:
        for (x, y), lane in zip(f.waypoints, f.lane):
            dist = np.array([np.min(np.linalg.norm(r - (x, y), axis=1)) for r in f.rows])
            assert set(np.argsort(dist)[:2]) == {lane, lane + 1}  # its lane's rows are the nearest
            width = np.min(np.linalg.norm(f.rows[lane + 1] - f.rows[lane][len(f.rows[lane]) // 2], axis=1))
            assert max(dist[lane], dist[lane + 1]) < width  # inside the lane, not beyond a row


def test_rows_are_drawn_with_radius_one_or_two(straight):
    radii = set()
    for f in straight:
        radii.add(f.row_radius_px)
        length = sum(np.linalg.norm(np.diff(r, axis=0), axis=1).sum() for r in f.rows)
        width = f.mask.sum() / length  # occupied area per px of row (holes are few)
        assert width == pytest.approx(2 * f.row_radius_px + 1, abs=0.4)
    assert radii == {1, 2}


def test_spacing_and_angle_ranges(straight):
    for f in straight:
        assert SPACING_PX[0] <= f.row_spacing_px <= SPACING_PX[1]
    angles = []
    for f in straight:
        d = f.rows[0][-1] - f.rows[0][0]
        angles.append(np.arctan2(d[1], d[0]))
    assert np.all(np.abs(angles) <= np.pi / 2 + 0.02)
    assert np.ptp(angles) > 1.0  # many orientations


def _bend_px(row: np.ndarray) -> float:
    chord = row[-1] - row[0]
    normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
    return float(np.max(np.abs((row - row[0]) @ normal)))


def test_curved_rows_curve_and_straight_rows_do_not(straight, curved):
    straight_bends = np.array([max(_bend_px(r) for r in f.rows) for f in straight])
    assert np.mean(straight_bends < 0.5) >= 0.6  # most exactly straight, some slightly wavy
    assert np.all(straight_bends < 11.0)
    bends = [max(_bend_px(r) for r in f.rows) for f in curved]
    assert np.median(bends) > 3.0
    assert all(f.curved for f in curved)


def _depth_in_hull(f) -> float:
    hull = cv2.convexHull(cv2.findNonZero(f.mask.astype(np.uint8)).astype(np.float32))
    return float(np.median([cv2.pointPolygonTest(hull, (float(x - 0.5), float(y - 0.5)), True) for x, y in f.waypoints]))


def test_paper_placement_is_the_circle_point():
    for i in range(6):
        follow, paper = generate_field(11, i), generate_field(11, i, placement="paper")
        assert np.array_equal(follow.mask, paper.mask)
        shift = np.linalg.norm(paper.waypoints - follow.waypoints, axis=1)
        assert np.median(shift) < 0.55 * follow.row_spacing_px  # at most half a lane deeper
        for (x, y), lane, cls in zip(paper.waypoints, paper.lane, paper.classes):
            side = 0 if cls == 0 else -1
            a, b = paper.rows[lane][side], paper.rows[lane + 1][side]
            # on the circle of diameter |a - b| around their midpoint
            assert np.hypot(*((x, y) - (a + b) / 2)) == pytest.approx(np.hypot(*(b - a)) / 2, abs=1e-6)


@pytest.mark.parametrize("kind", ["straight", "curved"])
def test_followup_waypoints_sit_at_the_lane_entrance(kind, request):
    near = []
    for f in request.getfixturevalue(kind):
        for (x, y), lane, cls in zip(f.waypoints, f.lane, f.classes):
            side = 0 if cls == 0 else -1
            ends = np.array([f.rows[lane][side], f.rows[lane + 1][side]])
            near.append(np.min(np.linalg.norm(ends - (x, y), axis=1)) / f.row_spacing_px)
    near = np.array(near)
    assert np.median(near) == pytest.approx(0.5, abs=0.1)  # half a lane from the inner row end
    assert np.percentile(near, 95) < 1.5


@pytest.mark.parametrize("placement, lo, hi", [("followup", -0.05, 0.25), ("paper", 0.2, 0.8)])
def test_label_depth_past_the_shorter_row_end(placement, lo, hi):
    """Measured from the mask alone, as on the public sets (follow-up labels there: 0.08)."""
    from deepway_gis.learn.placement import label_depths

    depths = []
    for i in range(4):
        f = generate_field(23, i, placement=placement)
        depths.append(label_depths(f.mask, f.waypoints))
    depth = np.concatenate(depths)
    depth = depth[np.isfinite(depth).all(axis=1)]
    assert lo < np.median(depth[:, 0]) < hi
    assert np.all(depth[:, 1] >= depth[:, 0])


@pytest.mark.slow
def test_single_rows_are_cut_short_and_labelled_at_their_end():
    """Single short rows occur in the public sets (about 1 % of lane-end pairs step by more than
    a spacing); the generator draws them about twice as often, and the lanes beside such a row
    get their waypoint level with its end."""
    from deepway_gis.learn.placement import label_depths, single_row_steps

    steps, depths = [], []
    for i in range(20):
        f = generate_field(29, i)
        steps.append(single_row_steps(f.mask, f.waypoints))
        depths.append(label_depths(f.mask, f.waypoints))
    steps = np.concatenate(steps)
    assert 0.008 < np.mean(steps > 1.0) < 0.05
    depth = np.concatenate(depths)
    depth = depth[np.isfinite(depth).all(axis=1)]
    stepped = depth[:, 1] - depth[:, 0] > 1.0
    assert stepped.sum() > 20
    assert abs(np.median(depth[stepped, 0])) < 0.25  # at the shorter row's end


def test_unknown_placement_is_refused():
    with pytest.raises(ValueError):
        generate_field(0, 0, placement="deeper")


@pytest.mark.parametrize(
    "crs, south",
    [("EPSG:32632", False), ("EPSG:32755", True), ("EPSG:32719", True), ("EPSG:2227", False), ("EPSG:4326", False)],
)
def test_geotiff_crs_and_ground_resolution(tmp_path, crs, south):
    mask = generate_field(1, 0, 320, 320).mask  # bigger than one 256 px tile
    path = tmp_path / "f.tif"
    write_geotiff(path, mask, crs, 0.25)
    with rasterio.open(path) as ds:
        assert ds.crs.to_epsg() == int(crs.split(":")[1])
        assert ds.dtypes == ("uint8",) and ds.count == 1
        assert ds.profile["compress"].lower() == "deflate" and ds.profile["tiled"]
        assert np.array_equal(ds.read(1), mask.astype(np.uint8))
        t = ds.transform
        cx, cy = t @ (ds.width / 2, ds.height / 2)
        lon, lat = Transformer.from_crs(ds.crs, "EPSG:4326", always_xy=True).transform(cx, cy)
        east = t @ (ds.width / 2 + 1, ds.height / 2)
        north = t @ (ds.width / 2, ds.height / 2 - 1)
    to_ll = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    geod = Geod(ellps="WGS84")
    for other in (east, north):
        olon, olat = to_ll.transform(*other)
        _, _, dist = geod.inv(lon, lat, olon, olat)
        assert dist == pytest.approx(0.25, rel=0.01)  # ground metres per pixel
    assert (lat < 0) == south
    assert (lon, lat) == pytest.approx(field_location(crs), abs=1e-6)


def test_geotiff_refuses_unknown_crs_and_existing_file(tmp_path):
    mask = np.zeros((32, 32), bool)
    with pytest.raises(InputError):
        write_geotiff(tmp_path / "a.tif", mask, "EPSG:99999999")
    write_geotiff(tmp_path / "b.tif", mask)
    from deepway_gis.errors import OutputError

    with pytest.raises(OutputError):
        write_geotiff(tmp_path / "b.tif", mask)


runner = CliRunner()


def test_cli_writes_a_dataset_and_refuses_a_non_empty_folder(tmp_path):
    out = tmp_path / "ds"
    args = ["synth", str(out), "--n", "3", "--size", "256", "--workers", "1", "--geotiff", "--preview", "-q"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["img0.png", "img0.tif", "img1.png", "img1.tif", "img2.png", "img2.tif", "preview", "synth.json", "waypoints.csv"]
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "--overwrite" in res.stderr
    res = runner.invoke(app, args[:3] + ["2"] + args[4:] + ["--overwrite"])
    assert res.exit_code == 0, res.output
    assert not (out / "img2.png").exists()
    # a dataset without GeoTIFFs or previews over one with them: no old img0.tif beside the new img0.png
    res = runner.invoke(app, ["synth", str(out), "--n", "2", "--size", "128", "-q", "--overwrite"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == ["img0.png", "img1.png", "synth.json", "waypoints.csv"]


def test_cli_parallel_matches_serial(tmp_path):
    common = ["--n", "4", "--size", "256", "--seed", "5", "--curved", "-q"]
    assert runner.invoke(app, ["synth", str(tmp_path / "a"), "--workers", "2", *common]).exit_code == 0
    assert runner.invoke(app, ["synth", str(tmp_path / "b"), "--workers", "1", *common]).exit_code == 0
    for name in ("img3.png", "waypoints.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_cli_bad_crs_is_a_usage_error(tmp_path):
    res = runner.invoke(app, ["synth", str(tmp_path / "c"), "--n", "1", "--geotiff", "--crs", "nonsense"])
    assert res.exit_code == 2
    assert "CRS" in res.stderr


def test_preview_draws_rows_and_two_waypoint_colours(tmp_path):
    from deepway_gis.errors import OutputError
    from deepway_gis.export.preview import BORDER, GROUP_COLOURS, ROW, render_preview, save_png

    f = generate_field(2, 0, 320, 320)
    plain = render_preview(f.mask)
    assert plain.shape == (320, 320, 3) and plain.dtype == np.uint8
    assert np.all(plain[f.mask] == ROW) and np.all(plain[~f.mask] == 255)
    img = render_preview(f.mask, f.waypoints, f.classes, path=f.waypoints[:4], order=f.lane, border=f.border)
    for g, colour in enumerate(GROUP_COLOURS):
        x, y = np.floor(f.waypoints[f.classes == g][0]).astype(int)
        assert tuple(img[y, x]) == colour
    assert np.any(np.all(img == BORDER, axis=2))
    save_png(tmp_path / "p.png", img)
    with pytest.raises(OutputError):
        save_png(tmp_path / "p.png", img)
    back = cv2.cvtColor(cv2.imread(str(tmp_path / "p.png")), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, img)


def test_row_cut_rate_is_an_option_and_is_checked(tmp_path):
    from deepway_gis.errors import OutputError
    from deepway_gis.learn.synth_files import SynthOptions, write_dataset

    cut = generate_field(31, 0, row_cut_rate=1.0)
    plain = generate_field(31, 0, row_cut_rate=0.0)
    assert not np.array_equal(cut.mask, plain.mask)
    with pytest.raises(ValueError):
        generate_field(31, 0, row_cut_rate=1.5)
    with pytest.raises(OutputError):
        write_dataset(tmp_path / "d", 1, 0, SynthOptions(row_cut_rate=-0.1), workers=1)


def test_an_interrupted_dataset_leaves_no_folder_and_a_complete_one_appears_whole(tmp_path):
    """Ctrl-C in `deepway synth` left 61 images and no waypoints.csv, and said "no partial
    outputs were left" (a QA review): a new dataset is written beside its folder and renamed
    to it when complete; an interrupted one is removed."""
    from deepway_gis.learn.synth_files import write_dataset

    def interrupt(done):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_dataset(tmp_path / "ds", 5, 1, workers=1, progress=interrupt)
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "empty").mkdir()
    write_dataset(tmp_path / "empty", 3, 1, workers=1)
    assert sorted(p.name for p in (tmp_path / "empty").iterdir()) == [
        "img0.png", "img1.png", "img2.png", "synth.json", "waypoints.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]


def test_an_interrupted_overwrite_leaves_the_old_dataset_whole(tmp_path):
    """`deepway synth ow --overwrite` interrupted wrote new images beside the old labels and
    said "no partial outputs were left" (a QA review): the new dataset is made beside the
    folder and moved in only when complete; the folder keeps its permissions."""
    import os

    from deepway_gis.learn.synth_files import write_dataset

    ds = tmp_path / "ds"
    write_dataset(ds, 4, 1, workers=1)
    before = {p.name: p.read_bytes() for p in ds.iterdir()}
    os.chmod(ds, 0o750)

    def interrupt(done):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_dataset(ds, 3, 2, overwrite=True, workers=1, progress=interrupt)
    assert {p.name: p.read_bytes() for p in ds.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]  # no temporary folder left
    write_dataset(ds, 2, 2, overwrite=True, workers=1)  # complete: the new one, the stale image gone
    assert sorted(p.name for p in ds.iterdir()) == ["img0.png", "img1.png", "synth.json", "waypoints.csv"]
    assert '"seed": 2' in (ds / "synth.json").read_text()
    assert (ds.stat().st_mode & 0o777) == 0o750


def test_a_new_dataset_folder_follows_the_umask_and_dot_is_the_current_folder(tmp_path, monkeypatch):
    """A new dataset folder was made private (0700: a temporary folder renamed), and
    `deepway synth .` was an internal error (a QA review)."""
    import os

    old = os.umask(0o022)
    try:
        res = runner.invoke(app, ["synth", str(tmp_path / "new"), "--n", "1", "--size", "128", "-q"])
        assert res.exit_code == 0, res.output
        assert ((tmp_path / "new").stat().st_mode & 0o777) == 0o755
        here = tmp_path / "here"
        here.mkdir()
        monkeypatch.chdir(here)
        res = runner.invoke(app, ["synth", ".", "--n", "1", "--size", "128", "-q"])
        assert res.exit_code == 0, res.output
        assert sorted(p.name for p in here.iterdir()) == ["img0.png", "synth.json", "waypoints.csv"]
        assert sorted(p.name for p in tmp_path.iterdir()) == ["here", "new"]
    finally:
        os.umask(old)


@pytest.mark.parametrize("rate", ["inf", "1e12", "1.5", "-0.1", "nan"])
def test_gap_rate_out_of_range_is_one_line(tmp_path, rate):
    res = runner.invoke(app, ["synth", str(tmp_path / "g"), "--n", "1", "--size", "128", "--gap-rate", rate, "-q"])
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "--gap-rate" in lines[0], res.output
    assert not (tmp_path / "g").exists()


@pytest.mark.parametrize("crs", ["EPSG:4978", "EPSG:5703"])
def test_synth_refuses_a_crs_not_of_the_ground(tmp_path, crs):
    res = runner.invoke(app, ["synth", str(tmp_path / "c"), "--n", "1", "--size", "128", "--geotiff", "--crs", crs, "-q"])
    assert res.exit_code == 2 and "not a projected or geographic CRS" in res.output, res.output
    assert not (tmp_path / "c").exists()
