"""End to end on georeferenced fields in several CRSs and ground resolutions (issue 6).

With the shipped model: the planned waypoints, mapped back into the source raster, lie within
2 px of where the network put them, and the path never enters a row.
"""

import numpy as np
import pytest

from deepway_gis import georef
from deepway_gis.detect.onnx import default_model_path
from deepway_gis.learn.synth import generate_field
from deepway_gis.learn.synth_files import write_geotiff

pytestmark = pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")

CRSS = ["EPSG:32632", "EPSG:32755", "EPSG:2227", "EPSG:4326"]  # UTM N, UTM S, US-foot, degrees


@pytest.fixture(scope="module")
def mask():
    field = generate_field(seed=11, index=3, height=480, width=480)
    return field.mask


@pytest.mark.slow
@pytest.mark.parametrize("gsd", [0.08, 0.3])
@pytest.mark.parametrize("crs", CRSS)
def test_plan_in_crs_maps_back_to_the_network_and_avoids_rows(tmp_path, mask, crs, gsd):
    from deepway_gis.field.raster import read_mask
    from deepway_gis.pipeline import plan_field

    from deepway_gis.config import DEFAULT
    from deepway_gis.robot import Robot

    tif = tmp_path / "f.tif"
    write_geotiff(tif, mask, crs=crs, gsd_m=gsd)
    # the synthetic rows are 7 px apart and 4 px thick: a vehicle 1 px wide fits the lanes
    res = plan_field(tif, DEFAULT.with_(planner="vehicle", robot=Robot(width_m=gsd), mission_tolerance_m=0.1 * gsd))
    assert res.planned.lanes_planned > 5
    info = res.info
    wp_src = georef.lonlat_to_src(res.plan.wp_lonlat, info.transform, info.crs)
    net_src = georef.net_to_src(res.detections.xy, res.grid)
    detected = res.plan.wp_conf > 0  # refinement may insert waypoints the network did not give
    d = np.min(np.linalg.norm(wp_src[detected, None, :] - net_src[None, :, :], axis=2), axis=1)
    assert d.max() < 2.0
    path_src = georef.lonlat_to_src(res.plan.path_lonlat, info.transform, info.crs)
    seg = np.diff(path_src, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) * 4).astype(int))
    pts = np.concatenate([path_src[i] + np.outer(np.linspace(0, 1, k, endpoint=False), seg[i])
                          for i, k in enumerate(n)])
    occ, _ = read_mask(info)
    col = np.clip(np.floor(pts[:, 0]).astype(int), 0, info.width - 1)
    row = np.clip(np.floor(pts[:, 1]).astype(int), 0, info.height - 1)
    assert not occ[row, col].any()
