"""FlowFitNet (learned confidences + weighted least-squares similarity): geometry, shapes,
the mirror augmentation's signs, a tiny overfit, and the checkpoint round trip."""

import numpy as np
import pytest
import torch

from pipeline.core import motion
from pipeline.estimation.checkpoints import load_model
from pipeline.estimation.learned import LearnedEstimator
from pipeline.estimation.model import FlowFitConfig, FlowFitNet, similarity_to_targets, weighted_similarity_fit
from pipeline.estimation.network_input import (FLOW_SCALE, FLOWFIT_SIZE, flow_image, make_input, params_to_targets,
                                               targets_to_params)
from pipeline.estimation.refine import corner_distance_px
from pipeline.evaluation.sample import make_shaky_frames
from pipeline.training.config import SCHEDULES
from pipeline.training.data import PairDataset, video_pairs_from_frames
from pipeline.training.loop import _mirror_half, train_head

torch.set_num_threads(1)

S = 64
TINY = FlowFitConfig(input_size=S, channels=(4, 8, 8, 8), iterations=1)


def similarity_flow(params: np.ndarray, size: int = S) -> np.ndarray:
    """Exact ``(2, size, size)`` flow of the motion ``params`` in a ``size x size`` image."""
    m = motion.params_to_matrix(params, size, size)
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    nx = m[0, 0] * xs + m[0, 1] * ys + m[0, 2]
    ny = m[1, 0] * xs + m[1, 1] * ys + m[1, 2]
    return np.stack([nx - xs, ny - ys])


def net_input(flow: np.ndarray, seed: int = 0) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    g = rng.integers(0, 255, (S, S), dtype=np.uint8)
    return torch.from_numpy(make_input(g, g, flow))[None]


TRUE = np.array([0.03, -0.02, np.deg2rad(1.5), 1.01])


def test_weighted_fit_recovers_an_exact_similarity():
    flow = torch.from_numpy(similarity_flow(TRUE, 256))[None]
    cells = torch.nn.functional.avg_pool2d(flow, 4)  # the mean of a linear field is its centre value
    u, residual = weighted_similarity_fit(cells, torch.ones(1, 64, 64, dtype=torch.float64), cell=4, ridge=0.0)
    got = targets_to_params(*np.split(similarity_to_targets(u, size=256)[0].numpy(), 2))
    np.testing.assert_allclose(got, TRUE, atol=1e-9)
    assert float(residual.abs().max()) < 1e-9


def test_zero_weight_cells_are_ignored():
    """A patch moving on its own (a car, rain) with zero confidence does not bias the fit."""
    flow = similarity_flow(TRUE, 256)
    flow[:, :96, :96] += 12.0
    cells = torch.nn.functional.avg_pool2d(torch.from_numpy(flow)[None], 4)
    w = torch.ones(1, 64, 64, dtype=torch.float64)
    w[:, :24, :24] = 0
    u, _ = weighted_similarity_fit(cells, w, cell=4, ridge=0.0)
    got = targets_to_params(*np.split(similarity_to_targets(u, size=256)[0].numpy(), 2))
    np.testing.assert_allclose(got, TRUE, atol=1e-9)


def test_untrained_net_is_a_robust_fit_and_shapes():
    torch.manual_seed(0)
    net = FlowFitNet(FlowFitConfig(input_size=S, channels=(4, 8, 8, 8))).eval()
    flow = similarity_flow(TRUE)
    flow[:, 40:, 40:] += 5.0  # 14 % outliers: the Huber start keeps them from dominating
    with torch.no_grad():
        y, w = net(net_input(flow).repeat(3, 1, 1, 1), return_weights=True)
    assert y.shape == (3, 4) and w.shape == (3, S // 4, S // 4)
    got = targets_to_params(y[0, :2].double().numpy(), y[0, 2:].double().numpy())
    cells = torch.nn.functional.avg_pool2d(torch.from_numpy(flow)[None], 4)
    u, _ = weighted_similarity_fit(cells, torch.ones(1, S // 4, S // 4, dtype=torch.float64), cell=4)
    plain = targets_to_params(*np.split(similarity_to_targets(u, size=S)[0].numpy(), 2))
    err, err_plain = (float(corner_distance_px(p[None], TRUE[None], S, S)[0]) for p in (got, plain))
    assert err < 0.3 * err_plain  # corner error, pixels of the 64-px image (plain: ~2 px)
    assert float(w[0, 12:, 12:].mean()) < float(w[0, :8, :8].mean())
    with pytest.raises(ValueError, match=r"min\(H, W\) = 64"):
        net(torch.zeros(1, 2, S, S))


def test_mirroring_negates_tx_and_theta_consistently():
    """The augmentation's label change matches what the geometry does to the mirrored input."""
    torch.manual_seed(0)
    net = FlowFitNet(TINY).eval()
    x = net_input(similarity_flow(TRUE)).float()
    y = torch.from_numpy(np.concatenate(params_to_targets(TRUE)).astype(np.float32))[None]
    gen = torch.Generator().manual_seed(0)
    while True:  # the first draw that mirrors the single item
        xm, ym = _mirror_half(x, y, gen)
        if not torch.equal(xm, x):
            break
    with torch.no_grad():
        pred = net(xm)
    torch.testing.assert_close(pred, ym, atol=2e-3, rtol=0)


@pytest.fixture(scope="module")
def pairs():
    clip = make_shaky_frames(width=160, height=90, n_frames=13, seed=5, shake_px=4.0)
    return video_pairs_from_frames(clip.frames, clip.pair_params, size=S, name="clip5")


def test_fit_head_trains_resumes_and_loads(pairs, tmp_path):
    ds = PairDataset([pairs])
    cfg = SCHEDULES["tiny"]["fit"]
    path = tmp_path / "f_fit.pt"
    res = train_head("fit", ds, cfg, model_config=TINY, checkpoint_path=path, progress=False)
    assert len(res.history) == cfg.epochs and np.isfinite(res.history[-1]["train_loss"])
    model, head, meta = load_model(path)
    assert head == "fit" and isinstance(model, FlowFitNet) and meta["model_config"]["iterations"] == 1
    again = train_head("fit", ds, cfg, model_config=TINY, checkpoint_path=path, progress=False)
    assert again.epochs_run == 0  # finished: resume returns at once
    est = LearnedEstimator(path)
    clip = make_shaky_frames(width=160, height=90, n_frames=3, seed=9, shake_px=3.0)
    pm = est.estimate(est.prepare(clip.frames[0]), est.prepare(clip.frames[1]))
    assert pm.ok and np.isfinite(pm.params).all()
    with pytest.raises(ValueError, match="use_flow"):
        train_head("fit", PairDataset([pairs], use_flow=False), cfg, checkpoint_path=tmp_path / "x.pt",
                   progress=False)


def test_fit_overfits_a_handful_of_pairs(pairs, tmp_path):
    """Loss falls on 12 pairs: the confidence net learns something the Huber start does not know."""
    from pipeline.training.config import TrainConfig

    ds = PairDataset([pairs])
    cfg = TrainConfig(epochs=12, batch_size=6, lr=3e-3, val_fraction=0.0, device="cpu")
    res = train_head("fit", ds, cfg, model_config=TINY, checkpoint_path=tmp_path / "o.pt", progress=False)
    losses = [r["train_loss"] for r in res.history]
    assert min(losses[-3:]) < losses[0]


def test_flow_image_removes_thin_bright_streaks_only():
    g = np.full((64, 64), 60, np.uint8)
    g[10:50, 20] = 250            # a 1-px rain streak
    g[10:50, 40:52] = 200         # a 12-px wide bright object (wider than DERAIN_WIDTH)
    out = flow_image(g)
    assert out[30, 20] == 60 and out[30, 45] == 200
    assert FLOW_SCALE > 0


def test_corner_loss_is_the_benchmark_corner_error():
    from pipeline.training.loop import corner_loss

    rng = np.random.default_rng(3)
    a = np.column_stack([rng.normal(0, .02, 5), rng.normal(0, .02, 5), rng.normal(0, .02, 5), 1 + rng.normal(0, .01, 5)])
    b = a + rng.normal(0, [.01, .01, .005, .003], a.shape)
    ya, yb = (torch.from_numpy(np.concatenate(params_to_targets(p), axis=1)) for p in (a, b))
    got = [float(corner_loss(ya[i:i + 1], yb[i:i + 1])) for i in range(5)]
    np.testing.assert_allclose(got, corner_distance_px(a, b, 256, 256), rtol=1e-6)


def test_flowfit_huber_recovers_a_known_warp_on_the_full_frame():
    from pipeline.estimation.factory import make_estimator

    clip = make_shaky_frames(width=320, height=180, n_frames=4, seed=1, shake_px=4.0)
    est = make_estimator("flowfit-huber")
    a = est.prepare(clip.frames[0])
    assert a.net.shape == (FLOWFIT_SIZE, 172)  # the whole 16:9 frame, shorter side FLOWFIT_SIZE (96)
    errs = [corner_distance_px(est.estimate(est.prepare(clip.frames[i]), est.prepare(clip.frames[i + 1])).params[None],
                            clip.pair_params[i][None], 320, 180)[0] for i in range(3)]
    assert max(errs) < 0.3, errs
