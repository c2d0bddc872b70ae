"""vid.stab's per-frame maps, recovered by replaying its transforms on coordinate-coded frames."""

import cv2
import numpy as np
import pytest

from pipeline.evaluation import baselines
from pipeline.evaluation.sample import write_shaky_clip

pytestmark = pytest.mark.skipif(not baselines.has_vidstab(), reason="ffmpeg lacks vid.stab")


def test_the_probe_codes_decode_to_the_positions():
    for length in (96, 455, 1920):
        x = np.arange(length)
        got = baselines._decode_probe(baselines._probe(length, False), baselines._probe(length, True), length)
        ok = np.isfinite(got)
        assert ok.mean() > 0.4  # away from the triangle's kinks: plenty for a fit per frame
        assert np.abs(got[ok] - x[ok]).max() < 0.1


def test_the_maps_reproduce_vidstabs_own_output(tmp_path):
    clip = write_shaky_clip(tmp_path / "shaky.mp4", width=240, height=136, n_frames=30, fps=30.0, seed=3)
    trf = baselines.vidstab_detect(tmp_path / "shaky.mp4", tmp_path / "t.trf")
    gray = np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in clip.frames])
    replayed = baselines.vidstab_transform_frames(trf, gray)
    maps = baselines.vidstab_maps(trf, len(gray), 240, 136)
    assert np.isfinite(maps).all()
    moved = 0.0
    for frame, out, m in zip(gray, replayed, maps):
        ours = cv2.warpAffine(frame, m, (240, 136), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        inner = (slice(20, -20), slice(20, -20))  # away from the border vid.stab blacks or smears
        assert np.abs(ours[inner].astype(int) - out[inner]).mean() < 1.0   # grey levels
        moved = max(moved, float(np.abs(m - [[1, 0, 0], [0, 1, 0]]).max()))
    assert moved > 1.0  # vid.stab did move the frames (px)
