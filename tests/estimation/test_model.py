"""AffineNet shapes and input checks; the learned estimator on real frames."""

import numpy as np
import pytest
import torch

from pipeline.core.errors import SynthstabError
from pipeline.estimation.learned import LearnedEstimator
from pipeline.estimation.model import AffineNet, ModelConfig, count_parameters
from pipeline.estimation.protocol import estimate_motion
from pipeline.evaluation.sample import make_shaky_frames
from pipeline.training.config import SCHEDULES
from pipeline.training.data import PairDataset, video_pairs_from_frames
from pipeline.training.loop import train_head

torch.set_num_threads(1)  # tiny tensors on a shared CPU: more threads only add contention

TINY = dict(input_size=64, conv_channels=(8, 8, 16, 16), kernel_sizes=(3, 3, 3, 3), hidden=(32, 16), dropout=0.0)


@pytest.mark.parametrize("config, shape, out", [
    (ModelConfig(), (2, 4, 256, 256), 2),                      # f_tr / f_rs
    (ModelConfig(in_channels=2), (2, 2, 256, 256), 2),         # no-flow ablation
    (ModelConfig(out_features=4), (2, 4, 256, 256), 4),        # single-network ablation
    (ModelConfig(**TINY), (3, 4, 64, 64), 2),                  # test size
])
def test_output_shapes(config, shape, out):
    torch.manual_seed(0)
    model = AffineNet(config).eval()
    with torch.no_grad():
        y = model(torch.rand(shape))
    assert y.shape == (shape[0], out) and torch.isfinite(y).all()


def test_default_size_and_parameter_count():
    model = AffineNet()
    n = count_parameters(model)
    assert n == sum(p.numel() for p in model.parameters())
    assert 100_000 < n < 2_000_000  # trainable on a small CPU
    assert model.config.input_size == 256 and model.config.in_channels == 4


@pytest.mark.parametrize("shape, words", [
    ((2, 3, 256, 256), ["C=3", "expected 4", "(B, C=4, H=256, W=256)"]),
    ((2, 4, 128, 256), ["H=128", "expected 256"]),
    ((2, 4, 256, 200), ["W=200"]),
    ((4, 256, 256), ["4-D", "(B, C=4, H=256, W=256)"]),
])
def test_wrong_input_shape_names_the_dims(shape, words):
    model = AffineNet()
    with pytest.raises(ValueError) as err:
        model(torch.zeros(shape))
    for word in words:
        assert word in str(err.value)


def test_config_validation():
    with pytest.raises(ValueError, match="four conv layers"):
        ModelConfig(conv_channels=(8, 16, 32))
    with pytest.raises(ValueError, match="in_channels"):
        ModelConfig(in_channels=3)


@pytest.fixture(scope="module")
def frames():
    return make_shaky_frames(width=320, height=180, n_frames=5, seed=2)


def test_learned_estimator_from_models_returns_finite_params(frames):
    torch.manual_seed(0)
    est = LearnedEstimator.from_models({"tr": AffineNet(), "rs": AffineNet()})
    a, b = est.prepare(frames.frames[0]), est.prepare(frames.frames[1])
    assert a.shape == (256, 256) and a.dtype == np.uint8
    pm = est.estimate(a, b)
    assert pm.ok and pm.params.shape == (4,) and np.isfinite(pm.params).all() and pm.params[3] > 0
    track = estimate_motion(frames.frames[:3], est)  # the estimator protocol end to end
    assert track.params.shape == (2, 4) and track.ok.all()


def test_learned_estimator_from_checkpoints(tmp_path, frames):
    vp = video_pairs_from_frames(frames.frames, frames.pair_params, size=64)
    cfg = SCHEDULES["tiny"]["tr"]
    paths = {}
    for head, use_flow in [("tr", True), ("rs", False), ("all", True)]:
        ds = PairDataset([vp], use_flow=use_flow)
        mc = ModelConfig(**TINY, in_channels=ds.in_channels, out_features=4 if head == "all" else 2)
        paths[head] = tmp_path / f"{head}.pt"
        train_head(head, ds, cfg, model_config=mc, checkpoint_path=paths[head], progress=False)

    pair = LearnedEstimator(paths["tr"], paths["rs"])  # rs is a no-flow network: mixed inputs work
    assert pair.size == 64 and pair.uses_flow
    single = LearnedEstimator(paths["all"])
    for est in (pair, single):
        pm = est.estimate(est.prepare(frames.frames[0]), est.prepare(frames.frames[1]))
        assert pm.ok and np.isfinite(pm.params).all()
    with pytest.raises(SynthstabError, match="'tr' and an 'rs'"):
        LearnedEstimator(paths["rs"], paths["tr"])
    with pytest.raises(SynthstabError, match="rs weights"):
        LearnedEstimator(paths["tr"])
    with pytest.raises(SynthstabError, match="not found"):
        LearnedEstimator(tmp_path / "missing.pt")
