"""pipeline.training.data: resampling a frame-resolution flow onto the network crop."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.estimation.network_input import NETWORK_SIZE, network_transform
from pipeline.training.data import flow_on_network_crop


def test_a_frame_flow_on_the_crop_scales_with_it_and_keeps_its_holes():
    h, w = 180, 320
    flow = np.empty((2, h, w), np.float32)
    flow[0], flow[1] = 3.0, -1.0
    flow[:, :20] = np.nan                                  # e.g. sky: no depth, no flow
    out = flow_on_network_crop(flow)
    scale = network_transform(w, h)[0, 0]
    assert out.shape == (2, NETWORK_SIZE, NETWORK_SIZE) and out.dtype == np.float32
    assert scale == pytest.approx(NETWORK_SIZE / h, rel=0.01)     # the short side fills the crop
    top = int(np.floor(20 * scale))                        # frame row 20 lands on crop row 20 * scale
    assert np.isnan(out[:, :top - 1]).all()
    np.testing.assert_allclose(out[0, top + 1:], 3.0 * scale, rtol=1e-6)
    np.testing.assert_allclose(out[1, top + 1:], -1.0 * scale, rtol=1e-6)
    with pytest.raises(ValueError, match=r"flow must be \(2, H, W\)"):
        flow_on_network_crop(flow[0])
