"""Frame strips: one row per video, labelled, evenly spaced times."""

import numpy as np

from pipeline.reporting import figures


def test_a_strip_has_a_row_per_video(shaky_video):
    path, _ = shaky_video
    two = figures.frame_strip(path, path, n=3, width=80)
    four = figures.frame_strip(path, path, n=3, width=80, more={"full frame": path, "vid.stab": path})
    row = 80 * 180 // 320  # each frame scaled to 80 px wide
    assert two.shape == (2 * row + 4, 3 * 80 + 2 * 4, 3)
    assert four.shape == (4 * row + 3 * 4, 3 * 80 + 2 * 4, 3) and four.dtype == np.uint8
    assert np.all(four[row:row + 4] == 255)  # white gaps between rows


def test_the_plotted_method_is_a_cropped_one():
    assert figures.pick_method(["ours-full", "ours", "vidstab"]) == "ours"
    assert figures.pick_method(["ours-full", "sift-ransac"]) == "sift-ransac"
    assert figures.pick_method(["ours-full"]) is None
