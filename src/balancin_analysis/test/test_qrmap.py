"""Q/R map: grid layout, derived point, and the only-the-ratio property of the gains."""

import numpy as np

from balancin_analysis import qrmap
from balancin_analysis.pipeline import Scenario


def test_grid_layout_and_derived_point():
    sc = Scenario(duration=30.0, rate=100.0, cut=20.0).to_dict()
    scales = (0.5, 1.0, 2.0)
    m = qrmap.qr_map(sc, scales=scales, progress=False)
    rms = np.array(m['rms_deg'])
    assert rms.shape == (3, 3)
    assert m['derived']['rms_deg'] == rms[1, 1]
    assert m['best']['rms_deg'] == rms.min()
    direct = qrmap.qr_point(2.0, 0.5, sc)['rms_deg']
    assert rms[2, 0] == direct  # rows s_Q, columns s_R
    # K depends on Q/R only (up to the prior P0, which does not scale): after the
    # transient, scaling both by 2 leaves the estimate unchanged to ~1e-6 relative.
    assert abs(rms[0, 0] - rms[1, 1]) < 1e-3 * rms[1, 1]
    assert abs(rms[2, 2] - rms[1, 1]) < 1e-3 * rms[1, 1]
    assert abs(rms[0, 2] - rms[1, 1]) > 1e-3 * rms[1, 1]  # a different ratio does differ
