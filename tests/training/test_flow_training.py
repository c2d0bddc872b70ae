"""SilverFlow's training data and loop: crops that keep image and flow together, the
screen-fixed variants, a loss that learns, and a resumed run equal to an uninterrupted one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from pipeline.estimation.flow_net import load_flow_model
from pipeline.estimation.flow_net import FlowNetConfig
from pipeline.training.flow_data import hold_out_pairs, make_flow_video, sample_batch
from pipeline.training.flow_loop import FLOW_SCHEDULES, FlowTrainConfig, train_flow

torch.set_num_threads(1)

SHIFT = 8  # frame i+1 is frame i moved right by SHIFT pixels: flow (SHIFT, 0)


def _texture(rng, h, w):
    import cv2

    return cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 1.5)


def _video(n=6, h=64, w=96, variants=0, condition="normal"):
    rng = np.random.default_rng(0)
    base = _texture(rng, h, w + SHIFT * n)
    base = (base - base.min()) / (base.max() - base.min()) * 255
    frames = np.stack([np.repeat(base[:, SHIFT * (n - k):SHIFT * (n - k) + w, None], 3, axis=2)
                       for k in range(n)]).astype(np.uint8)
    pairs = np.array([(i, i + 1) for i in range(n - 1)])
    flows = np.zeros((n - 1, 2, h, w), np.float32)
    flows[:, 0] = SHIFT
    flows[:, :, :, w - SHIFT:] = np.nan   # leaves the frame
    return make_flow_video(frames, flows, pairs, name="shift", condition=condition, variants=variants)


def test_crops_keep_the_flow_with_the_images_through_flips():
    video = _video()
    g0, g1, flow = sample_batch([video], np.random.default_rng(1), batch=16, crop=(32, 48))
    assert g0.shape == g1.shape == (16, 1, 32, 48) and flow.shape == (16, 2, 32, 48)
    signs = set()
    for a, b, f in zip(g0[:, 0], g1[:, 0], flow):
        u = int(np.nanmedian(f[0]))
        signs.add(np.sign(u))
        assert abs(u) == SHIFT and np.all(f[1][np.isfinite(f[1])] == 0)
        # frame i+1 at p + flow shows what frame i shows at p (up to the photometric jitter)
        m = SHIFT + 2
        src = a[:, m:-m]
        dst = b[:, m + u:b.shape[1] - m + u]
        assert np.corrcoef(src.ravel(), dst.ravel())[0, 1] > 0.9
    assert signs == {-1, 1}      # both flips drawn


def test_variants_damage_every_frame_the_same_way_and_keep_the_flow():
    video = _video(variants=2)
    assert list(video.grays)[0] == "rendered" and len(video.grays) == 3
    for name, frames in video.grays.items():
        assert frames.shape == video.grays["rendered"].shape and frames.dtype == np.uint8
        if name != "rendered":
            assert np.abs(frames.astype(int) - video.grays["rendered"]).mean() > 1
    night = _video(variants=3, condition="night")
    assert "night-codec" not in night.grays and "block-codec" in night.grays
    pairs = list(hold_out_pairs(video, per_video=2))
    assert len(pairs) == 2 * 3 and all(f.shape == (2, 64, 96) for *_, f in pairs)


def test_bad_arrays_are_refused():
    video = _video()
    frames = np.repeat(video.grays["rendered"][..., None], 3, axis=3)
    with pytest.raises(ValueError, match="do not match"):
        make_flow_video(frames, video.flows[:-1], video.pairs, name="x", condition="normal")
    with pytest.raises(ValueError, match="uint8 clip"):
        make_flow_video(frames[..., 0], video.flows, video.pairs, name="x", condition="normal")
    with pytest.raises(ValueError, match="multiples of 16"):
        FlowTrainConfig(crop=(30, 48))


TINY_NET = FlowNetConfig(channels=(8, 12, 16), radius=(2, 2), decoder=(16, 12))


def test_training_learns_a_translation_and_resumes_exactly(tmp_path):
    video = _video()
    cfg = dataclasses.replace(FLOW_SCHEDULES["tiny"], steps=120, batch=4, crop=(32, 48), lr=3e-3,
                              checkpoint_every=60, threads=1)
    whole = train_flow([video], cfg, checkpoint_path=tmp_path / "whole.pt", model_config=TINY_NET, progress=False,
                       log_every=10)
    first, last = whole.history[0]["train_epe"], whole.history[-1]["train_epe"]
    assert last < 0.4 * first, whole.history
    # a run killed after step 80 keeps the checkpoint of step 60; resumed to 120: the same weights
    part = tmp_path / "part.pt"
    with pytest.raises(_Stop):
        train_flow([video], cfg, checkpoint_path=part, model_config=TINY_NET, progress=False, log_every=10,
                   on_log=_stop_at(80))
    assert load_flow_model(part)[1]["step"] == 60
    resumed = train_flow([video], cfg, checkpoint_path=part, model_config=TINY_NET, progress=False, log_every=10)
    for (name, a), b in zip(whole.model.state_dict().items(), resumed.model.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)
    assert resumed.history == whole.history
    model, ckpt = load_flow_model(part)
    assert ckpt["step"] == 120 and model.config == TINY_NET
    with pytest.raises(ValueError, match="another schedule"):
        train_flow([video], dataclasses.replace(cfg, lr=1e-4), checkpoint_path=part, model_config=TINY_NET,
                   progress=False)


class _Stop(Exception):
    pass


def _stop_at(step):
    def on_log(entry):
        if entry["step"] >= step:
            raise _Stop
    return on_log
