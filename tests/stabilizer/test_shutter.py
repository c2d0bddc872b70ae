"""When the streaming pass rectifies rows: a readout that explains the bands, and a wobble worth undoing."""

import numpy as np
import pytest

from pipeline.core import motion
from pipeline.estimation.protocol import PairMotion
from pipeline.stabilizer import shutter

W, H, L, FPS = 480, 270, 270.0, 30.0


def _shake(t, scale):
    """(n, 2) px: hand shake plus a 10-11.5 Hz vibration, ``scale`` times."""
    t = np.asarray(t, float)
    x = 2.0 * np.sin(2 * np.pi * 10 / 30 * t + 0.3) + 4 * np.sin(2 * np.pi * 3 / 30 * t + 1)
    y = 1.8 * np.sin(2 * np.pi * 11.5 / 30 * t + 2) + 3 * np.sin(2 * np.pi * 2 / 30 * t)
    return scale * np.column_stack([x, y])


class _Refined:
    """An estimator whose refinement tracked a rolling-shutter camera's corners (exactly)."""

    def __init__(self, readout, scale):
        self.readout, self.scale = readout, scale
        self.rng = np.random.default_rng(1)

    def band_tracks(self, prev, curr):
        p0 = np.column_stack([self.rng.uniform(5, W - 5, 250), self.rng.uniform(5, H - 5, 250)])
        rows = self.readout * p0[:, 1] / H
        p1 = p0 + _shake(curr + rows, self.scale) - _shake(prev + rows, self.scale)
        return p0, p1, W, H

    def pair(self, i):
        d = (_shake([i + 1 + self.readout / 2], self.scale) - _shake([i + self.readout / 2], self.scale))[0] / L
        return PairMotion(params=motion.from_additive(np.array([d[0], d[1], 0.0, 0.0])), ok=True)


def _fed(readout, scale, pairs=shutter.WARMUP):
    estimator = _Refined(readout, scale)
    corr = shutter.ShutterCorrection(W, H, FPS)
    for i in range(pairs):
        if corr.measuring:
            corr.add(estimator, i, i + 1, estimator.pair(i))
    return corr


def test_a_visible_wobble_is_rectified():
    corr = _fed(0.9, 1.0)                               # 30 ms at 30 fps, a 2 px vibration
    assert corr.readout_s * 1000 == pytest.approx(30.0, abs=3.0)
    assert corr.wobble_px >= shutter.MIN_WOBBLE_PX and corr.active and corr.measuring


def test_a_readout_too_small_to_see_is_left():
    corr = _fed(0.9, 0.2)                               # the same readout, a fifth of the shake
    assert corr.readout_s * 1000 == pytest.approx(30.0, abs=3.0)
    assert 0.0 < corr.wobble_px < shutter.MIN_WOBBLE_PX
    assert not corr.active and not corr.measuring       # nothing more is measured: the output is unchanged
    assert len(corr.state.bands) == shutter.WARMUP


def test_a_known_readout_is_rectified_whatever_its_wobble():
    corr = shutter.ShutterCorrection(W, H, FPS, readout_s=0.030)
    assert corr.active and corr.wobble_px is None


def test_an_estimator_without_tracks_switches_the_model_off():
    corr = shutter.ShutterCorrection(W, H, FPS)
    corr.add(object(), 0, 1, PairMotion(params=motion.IDENTITY, ok=True))
    assert corr.readout_s == 0.0 and not corr.active and not corr.measuring
