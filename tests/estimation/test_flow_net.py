"""SilverFlow's building blocks keep the pixel convention exactly; its checkpoints load safely."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.core.errors import SynthstabError
from pipeline.estimation.checkpoint_files import FLOW_CHECKPOINT_FORMAT, save_checkpoint
from pipeline.estimation.flow_net import (
    FlowNetConfig,
    SilverFlowNet,
    _gaussian_kernel,
    cost_volume,
    flow_between,
    load_flow_model,
    normalise,
    resample_flow,
    warp,
)

torch.set_num_threads(1)


def _ramp(h: int, w: int) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    return torch.stack([xs, ys])[None]  # (1, 2, h, w): channel 0 = x, 1 = y


def test_warp_samples_at_the_flow_scaled_to_the_level():
    f = _ramp(12, 16)
    flow = torch.zeros(1, 2, 12, 16)
    flow[:, 0], flow[:, 1] = 3.0, -2.0        # input pixels; the level is 2 input pixels a pixel
    out = warp(f, flow, scale=2.0)
    inner = (slice(None), slice(None), slice(2, 10), slice(1, 12))
    torch.testing.assert_close(out[:, 0][inner[0], inner[2], inner[3]], f[:, 0][inner[0], inner[2], inner[3]] + 1.5)
    torch.testing.assert_close(out[:, 1][inner[0], inner[2], inner[3]], f[:, 1][inner[0], inner[2], inner[3]] - 1.0)


def test_resample_flow_puts_coarse_pixel_j_at_fine_pixel_scale_j():
    coarse = 0.25 * _ramp(8, 10) + 1.0           # a field linear in position: bilinear is exact
    fine = resample_flow(coarse, 16, 20, 2.0)
    expected = 0.25 * _ramp(16, 20) / 2.0 + 1.0
    torch.testing.assert_close(fine[..., :15, :19], expected[..., :15, :19])


def test_cost_volume_peaks_at_the_true_shift():
    torch.manual_seed(0)
    f1 = torch.randn(1, 64, 20, 24)
    f2 = torch.roll(f1, shifts=(-2, 1), dims=(2, 3))   # f2(p + (1, -2)) = f1(p)
    cost = cost_volume(f1, f2, radius=3)
    assert cost.shape == (1, 49, 20, 24)
    best = cost[0, :, 5:15, 5:19].argmax(dim=0)
    assert torch.all(best == (-2 + 3) * 7 + (1 + 3))


def test_normalisation_ignores_gain_and_offset():
    torch.manual_seed(1)
    x = torch.rand(1, 1, 32, 48) * 0.5 + 0.2
    k = _gaussian_kernel(1.5)
    a, b = normalise(x, k), normalise(0.4 * x + 0.5, k)   # a veiled copy at 40 % contrast
    torch.testing.assert_close(a[:, 0], b[:, 0], atol=0.2, rtol=0.2)
    assert torch.corrcoef(torch.stack([a[:, 1].flatten(), b[:, 1].flatten()]))[0, 1] > 0.95


@pytest.mark.parametrize("shape", [(37, 53), (64, 96)])
def test_any_size_gives_a_flow_of_that_size(shape):
    model = SilverFlowNet(FlowNetConfig(channels=(8, 8, 8, 8), radius=(1, 1, 1), decoder=(8,)))
    a = np.random.default_rng(0).integers(0, 255, shape, dtype=np.uint8)
    flow = flow_between(model, a, a)
    assert flow.shape == (2, *shape) and flow.dtype == np.float32
    assert np.all(flow == 0)   # an untrained decoder predicts no update (zero-initialised head)


def test_bad_configs_and_inputs_are_one_clear_error():
    with pytest.raises(ValueError, match="decoded level"):
        FlowNetConfig(radius=(3, 3))
    with pytest.raises(ValueError, match="levels"):
        FlowNetConfig(channels=(8,), radius=(1,), finest=0)
    model = SilverFlowNet(FlowNetConfig(channels=(8, 8), radius=(1, 1), decoder=(8,), finest=0))
    with pytest.raises(ValueError, match="one shape"):
        model(torch.zeros(1, 1, 16, 16), torch.zeros(1, 1, 16, 20))


def test_checkpoint_round_trip_and_hostile_files(tmp_path):
    cfg = FlowNetConfig(channels=(8, 8, 8), radius=(1, 1), decoder=(8,))
    model = SilverFlowNet(cfg)
    path = tmp_path / "f_flow.pt"
    save_checkpoint({"format": FLOW_CHECKPOINT_FORMAT, "config": cfg.to_dict(), "model": model.state_dict()}, path)
    loaded, ckpt = load_flow_model(path)
    for (name, a), b in zip(model.state_dict().items(), loaded.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(SynthstabError, match="cannot read"):
        load_flow_model(tmp_path / "junk.pt")
    save_checkpoint({"format": "synthstab-affinenet/1", "model": {}}, tmp_path / "other.pt")
    with pytest.raises(SynthstabError, match="silverflow"):
        load_flow_model(tmp_path / "other.pt")
    save_checkpoint({"format": FLOW_CHECKPOINT_FORMAT, "config": {"channels": [8, 8], "radius": [1]},
                     "model": model.state_dict()}, tmp_path / "mismatch.pt")
    with pytest.raises(SynthstabError, match="not a usable SilverFlow"):
        load_flow_model(tmp_path / "mismatch.pt")
