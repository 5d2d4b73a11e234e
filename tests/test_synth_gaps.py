"""deepway synth --gap-rate (issue 15): gaps of missing plants inside rows, not row ends."""

import numpy as np

from deepway_gis.learn.synth import GAP_SPACINGS, generate_field


def test_gaps_cut_rows_but_keep_their_ends_and_waypoints():
    plain = generate_field(7, 0, 600, 600)
    gapped = generate_field(7, 0, 600, 600, gap_rate=0.1)
    np.testing.assert_array_equal(plain.waypoints, gapped.waypoints)  # rows' ends are where they were
    assert gapped.mask.sum() < 0.97 * plain.mask.sum()
    assert np.array_equal(generate_field(7, 0, 600, 600, gap_rate=0.0).mask, plain.mask)  # rate 0: as before
    assert GAP_SPACINGS[1] < 1.5  # shorter than deepway plan's default --max-gap (1.5 spacings)
