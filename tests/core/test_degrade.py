"""Screen-space degradations: one function per condition, seeded, coherent, shape-checked."""

import numpy as np
import pytest

from pipeline.core import conditions, degrade
from pipeline.evaluation.sample import make_shaky_frames

CLIP = np.stack(make_shaky_frames(width=160, height=90, n_frames=6, seed=4).frames)


def rng(seed=0):
    return np.random.default_rng(seed)


@pytest.mark.parametrize("name", sorted(degrade.DEGRADATIONS))
def test_every_degradation_changes_pixels_keeps_the_shape_and_repeats_per_seed(name):
    out = degrade.degrade(CLIP, name, rng(1))
    assert out.shape == CLIP.shape and out.dtype == np.uint8
    # drops on the lens cover a tenth of the frame; the weathers all of it
    assert np.abs(out.astype(int) - CLIP).mean() > (2 if name == "lens-drops" else 5), name
    assert np.array_equal(out, degrade.degrade(CLIP, name, rng(1))), name
    assert not np.array_equal(out, degrade.degrade(CLIP, name, rng(2))), name


def test_the_vocabulary_names_every_degradation_and_aliases_are_read():
    assert set(degrade.DEGRADATIONS) | {conditions.NORMAL} == set(conditions.CONDITIONS + conditions.EXTRA_CONDITIONS)
    assert np.array_equal(degrade.degrade(CLIP, "normal", rng()), CLIP)
    assert np.array_equal(degrade.degrade(CLIP, "none", rng()), CLIP)
    assert np.array_equal(degrade.degrade(CLIP, "lowlight", rng(3)), degrade.night(CLIP, rng(3)))
    with pytest.raises(ValueError, match="unknown condition"):
        degrade.degrade(CLIP, "hail", rng())


def test_fog_crushes_contrast_and_night_is_dark():
    assert degrade.fog(CLIP, rng()).std() < 0.3 * CLIP.std()
    assert degrade.night(CLIP, rng()).mean() < 0.4 * CLIP.mean()


def test_noise_has_its_sigma():
    flat = np.full((2, 64, 64, 3), 128, np.uint8)
    assert np.std(degrade.noise(flat, rng()).astype(float) - 128) == pytest.approx(degrade.NOISE_SIGMA, rel=0.05)


def test_rain_falls_between_frames():
    # on a black clip only the streaks show: their pattern moves down from one frame to the next
    black = np.zeros((2, 90, 160, 3), np.uint8)
    a, b = degrade.rain(black, rng()).astype(float).mean(axis=-1)
    a, b = a - a.mean(), b - b.mean()
    lags = {dy: float(np.sum(a[: 90 - dy] * b[dy:])) for dy in range(0, 30)}
    assert 5 <= max(lags, key=lags.get) <= 13  # 26 px a frame at 270 px high: ~9 px at 90


def test_night_sensor_takes_a_frame_or_a_clip_and_draws_frame_by_frame():
    linear = degrade.to_linear(CLIP)
    clip = degrade.night_sensor(linear, rng(5))
    g = rng(5)
    one_by_one = np.stack([degrade.night_sensor(f, g) for f in linear])
    assert np.array_equal(clip, one_by_one)
    with pytest.raises(ValueError, match="float"):
        degrade.night_sensor(CLIP, rng())


@pytest.mark.parametrize("bad", [CLIP[0], CLIP.astype(np.float32), CLIP[..., :2], CLIP[:0]])
def test_a_clip_that_is_not_n_h_w_3_uint8_is_refused(bad):
    with pytest.raises(ValueError, match=r"\(N, H, W, 3\) uint8"):
        degrade.fog(bad, rng())


def test_snow_needs_a_frame_rate():
    with pytest.raises(ValueError, match="fps"):
        degrade.snow(CLIP, rng(), fps=0)


def test_dense_fog_is_fixed_in_the_frame_and_thickest_at_the_bottom():
    still = np.repeat(CLIP[:1], 3, axis=0)  # a static scene: only the sensor noise may change
    fogged = degrade.dense_fog(still, rng()).astype(float)
    assert np.abs(fogged[1] - fogged[0]).mean() < 2.5
    contrast = lambda a: a.std(axis=(0, 1)).mean()  # noqa: E731
    bottom, top = slice(70, 90), slice(0, 20)
    assert contrast(fogged[0, bottom]) < degrade.DENSE_FOG_T[0] * 2.5 * contrast(CLIP[0, bottom].astype(float))
    assert contrast(fogged[0, bottom]) / contrast(CLIP[0, bottom].astype(float)) < \
        contrast(fogged[0, top]) / contrast(CLIP[0, top].astype(float))


def test_lens_drops_stay_on_the_screen_while_the_scene_moves():
    black = np.zeros((3, 90, 160, 3), np.uint8)
    dropped = degrade.lens_drops(black, rng())
    assert np.array_equal(dropped[0], dropped[2])  # the same drops, rims and highlights on every frame
    covered = (dropped[0].max(axis=-1) > 0).mean()
    assert 0.01 < covered < 0.4
    moved = degrade.lens_drops(CLIP, rng())
    assert not np.array_equal(moved[0], moved[1])  # what a drop shows follows the scene


def test_night_codec_is_the_night_through_a_coarse_block_codec():
    night = degrade.night(CLIP, rng())
    coded = degrade.night_codec(CLIP, rng())
    assert np.array_equal(coded, degrade.block_codec(night))
    assert np.abs(coded.astype(float) - night).mean() > 2.0  # the codec smears the noise


def test_codec_roundtrip_repeats_and_refuses_odd_sizes():
    from pipeline.core.video_io import codec_roundtrip

    a = codec_roundtrip(CLIP, quantiser=20)
    assert a.shape == CLIP.shape and a.dtype == np.uint8
    assert np.array_equal(a, codec_roundtrip(CLIP, quantiser=20))
    assert np.abs(codec_roundtrip(CLIP, quantiser=2).astype(float) - CLIP).mean() < np.abs(a.astype(float) - CLIP).mean()
    with pytest.raises(ValueError, match="even size"):
        codec_roundtrip(CLIP[:, :89])
