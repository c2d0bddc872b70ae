"""Block-codec artifacts: found on a blocky first frame only, and tracked past."""

import cv2
import numpy as np
import pytest

from pipeline.core import degrade
from pipeline.estimation import make_estimator
from pipeline.estimation.blocking import BLOCKY, blockiness, deblocked, frozen_fraction, live_weights
from pipeline.estimation.protocol import estimate_motion
from pipeline.estimation.refine import corner_distance_px
from pipeline.evaluation.sample import make_shaky_frames

W, H = 480, 270


def _gray(frames):
    return np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames])


@pytest.fixture(scope="module")
def clip():
    """A few frames at night (dark, noisy), and the same through MPEG-4 Part 2 at a fixed
    quantiser (the yardstick's ``night-codec``)."""
    shaky = make_shaky_frames(width=W, height=H, n_frames=4, seed=5, shake_px=3.0)
    dark = degrade.night(np.stack(shaky.frames), np.random.default_rng(0))
    return dark, degrade.block_codec(dark)


def test_a_block_codec_frame_is_blocky_and_a_natural_one_is_not(clip):
    dark, coded = clip
    clean = _gray(dark[:1])[0]
    blocky = _gray(coded[:1])[0]
    assert blockiness(clean) < 1.5
    assert blockiness(blocky) >= BLOCKY
    # the decoder's 3/4 scale (a 640-px frame tracked at 480) moves the grid to 6 px
    small = cv2.resize(blocky, (360, 204), interpolation=cv2.INTER_AREA)
    assert blockiness(small) >= BLOCKY
    assert blockiness(cv2.resize(clean, (360, 204), interpolation=cv2.INTER_AREA)) < 1.5
    assert blockiness(deblocked(blocky)) < 1.5
    assert deblocked(blocky).shape == blocky.shape and deblocked(blocky).dtype == np.uint8
    with pytest.raises(ValueError):
        blockiness(coded[0])
    for tiny in (np.zeros((1, 40), np.uint8), np.zeros((9, 9), np.uint8), np.full((64, 64), 7, np.uint8)):
        assert blockiness(tiny) == 1.0  # nothing to bin, or flat: not blocky


def test_the_estimator_tracks_a_blocky_clip_deblocked_and_leaves_others_alone(clip):
    dark, coded = clip
    est = make_estimator("learned")
    frame = est.prepare(_gray(dark[:1])[0])
    assert est.blocky is False and np.array_equal(frame.track, _gray(dark[:1])[0])
    est = make_estimator("learned")
    blocky = _gray(coded[:1])[0]
    frame = est.prepare(blocky)
    assert est.blocky is True and np.array_equal(frame.track, deblocked(blocky))
    est.prepare(_gray(dark[1:2])[0])
    assert est.blocky is True  # decided for the clip, on its first frame
    est.new_clip()
    est.prepare(_gray(dark[1:2])[0])
    assert est.blocky is False


def test_deblocked_tracking_recovers_the_motion_under_a_block_codec():
    found, plain = [], []
    for seed in (5, 6, 7):  # three textures and paths: the gain varies with the texture
        shaky = make_shaky_frames(width=W, height=H, n_frames=24, seed=seed, shake_px=3.0)
        frames = list(_gray(degrade.block_codec(degrade.night(np.stack(shaky.frames), np.random.default_rng(0)))))
        est = make_estimator("learned")
        found.append(np.mean(corner_distance_px(estimate_motion(iter(frames), est).params, shaky.pair_params, W, H)))
        assert est.blocky
        est = make_estimator("learned")
        est.blocky = False  # as before: the grid's corners tracked
        plain.append(np.mean(corner_distance_px(estimate_motion(iter(frames), est).params, shaky.pair_params, W, H)))
    assert np.mean(found) < 0.92 * np.mean(plain), (found, plain)


def test_stabilize_says_when_it_tracked_deblocked_frames(clip, tmp_path, capsys):
    from pipeline.cli import main
    from pipeline.core import video_io

    dark, coded = clip
    for name, frames in (("night", dark), ("coded", coded)):
        src = tmp_path / f"{name}.mp4"
        with video_io.VideoWriter(src, fps=30.0, width=W, height=H, crf=12) as writer:
            for f in np.concatenate([frames] * 3):
                writer.write(f)
        assert main(["stabilize", str(src), "-o", str(tmp_path / f"{name}_out.mp4")]) == 0
        said = "block codec" in capsys.readouterr().err
        assert said == (name == "coded"), name


def test_frozen_blocks_are_found_and_the_tracks_on_them_weigh_little():
    rng = np.random.default_rng(3)
    prev = rng.integers(0, 256, (120, 160), dtype=np.uint8)
    curr = np.roll(prev, 2, axis=1)  # the scene moved 2 px ...
    curr[40:88, 48:112] = prev[40:88, 48:112]  # ... but the codec copied these blocks in place
    frozen = frozen_fraction(prev, curr)
    assert frozen.shape == prev.shape and frozen.dtype == np.float32
    assert frozen[64, 80] == pytest.approx(1.0) and frozen[10, 10] < 0.05
    points = np.array([[80.0, 64.0], [10.0, 10.0], [150.0, 110.0], [47.0, 64.0]])
    w = live_weights(frozen, points)
    assert w[0] < 1e-6 and w[1] > 0.4 and w[2] > 0.4 and 1e-6 < w[3] < w[1]  # the block's rim: in between
    # frozen everywhere (a camera at rest): every track counts alike
    np.testing.assert_array_equal(live_weights(frozen_fraction(prev, prev), points), np.ones(4))
    with pytest.raises(ValueError):
        frozen_fraction(prev, curr[:, :100])


def test_weighting_off_the_frozen_blocks_recovers_more_of_the_motion(monkeypatch):
    from pipeline.estimation import flowfit

    def errors():
        out = []
        for seed in (5, 6, 7):
            shaky = make_shaky_frames(width=W, height=H, n_frames=24, seed=seed, shake_px=3.0)
            frames = list(_gray(degrade.block_codec(degrade.night(np.stack(shaky.frames), np.random.default_rng(0)))))
            out.append(np.mean(corner_distance_px(estimate_motion(iter(frames), make_estimator("learned")).params,
                                                  shaky.pair_params, W, H)))
        return np.mean(out)

    weighted = errors()
    monkeypatch.setattr(flowfit, "_frozen_weights", lambda prev, curr: None)  # every track alike, as before
    plain = errors()
    assert weighted < 0.9 * plain
