"""The affine benchmark's real test bed: known warps of real frames under the shared degradations."""

import cv2
import numpy as np

from pipeline.core import motion
from pipeline.evaluation import affine_benchmark
from pipeline.evaluation.sample import write_shaky_clip


def test_real_pairs_degrade_each_known_pair_under_every_condition(tmp_path):
    clip = tmp_path / "clip.mp4"
    write_shaky_clip(clip, width=160, height=96, n_frames=41, seed=2)
    pairs = list(affine_benchmark.real_pairs([clip], pairs_per_clip=2))
    names = list(affine_benchmark.REAL_CONDITIONS)
    assert names == ["normal", "fog", "rain", "snow", "night", "noise"]
    assert [c for c, *_ in pairs] == names * 2
    normal = pairs[0]
    for cond, a, b, true in pairs[:len(names)]:
        assert a.shape == b.shape == (96, 160, 3) and a.dtype == np.uint8
        np.testing.assert_array_equal(true, normal[3])  # one known warp per pair, whatever the weather
        if cond != "normal":
            assert np.abs(a.astype(int) - normal[1]).mean() > 3, cond
    # the normal pair is the frame and its copy moved by the true similarity
    moved = cv2.warpAffine(normal[1], motion.params_to_matrix(normal[3], 160, 96), (160, 96),
                           flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    np.testing.assert_array_equal(normal[2], moved)
    # seeded by the pair and the condition: asking for fewer conditions gives the same frames
    fog_only = list(affine_benchmark.real_pairs([clip], pairs_per_clip=2, conditions=("fog",)))
    np.testing.assert_array_equal(fog_only[0][1], pairs[1][1])
    # old spellings are read
    assert [c for c, *_ in affine_benchmark.real_pairs([clip], pairs_per_clip=1, conditions=("none", "lowlight"))] \
        == ["normal", "night"]

