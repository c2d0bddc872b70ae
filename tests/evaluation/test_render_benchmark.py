"""The render benchmark's projection: paper-profile frame counts and the arithmetic."""

from __future__ import annotations

import pytest

from pipeline.evaluation import render_benchmark as benchmark
from pipeline.silver import datasets


def test_paper_frames_cover_the_whole_paper_profile():
    counts = benchmark.paper_frames()
    profile = datasets.PROFILES["paper"]
    assert sum(v for v, _ in counts.values()) == sum(profile.n_videos.values()) == 140
    # VSNC35 (normal) + VSAC65's 13 normal videos
    assert counts["normal"][0] == 35 + 13 and set(counts) == {"normal", "rain", "fog", "snow", "night"}
    frames = sum(f for _, f in counts.values())
    assert 140 * (profile.n_frames - profile.frame_jitter) <= frames <= 140 * (profile.n_frames + profile.frame_jitter)


def test_rates_from_two_lengths_and_projection():
    short = {"condition": "fog", "frames": 10, "total_s": 3.0, "steps_s": {"render": 2.0, "ground_truth": 1.0}}
    long = {"condition": "fog", "frames": 20, "total_s": 5.0, "steps_s": {"render": 3.5, "ground_truth": 1.5}}
    r = benchmark.fit_rates(short, long)
    assert r["per_frame_s"] == pytest.approx(0.2) and r["per_video_s"] == pytest.approx(1.0)
    assert r["step_per_frame_s"] == pytest.approx({"render": 0.15, "ground_truth": 0.05})
    proj = benchmark.project_paper({"fog": r}, speedup=2.0, counts={"fog": (3, 100)})
    assert proj["single_s"] == pytest.approx(3 * 1.0 + 100 * 0.2)
    assert proj["wall_s"] == pytest.approx(proj["single_s"] / 2)


def test_cpu_rates_use_the_cpu_keys():
    short = {"condition": "snow", "frames": 12, "total_s": 9.0, "steps_s": {"render": 9.0},
             "cpu_total_s": 4.0, "cpu_steps_s": {"render": 4.0}}
    long = {"condition": "snow", "frames": 24, "total_s": 12.0, "steps_s": {"render": 12.0},
            "cpu_total_s": 6.4, "cpu_steps_s": {"render": 6.4}}
    wall = benchmark.fit_rates(short, long)
    cpu = benchmark.fit_rates(short, long, total="cpu_total_s", steps="cpu_steps_s")
    assert wall["per_frame_s"] == pytest.approx(0.25) and cpu["per_frame_s"] == pytest.approx(0.2)
    assert cpu["per_video_s"] == pytest.approx(4.0 - 12 * 0.2)
    # with the cores free: jobs / CPU overhead of running side by side
    proj = benchmark.project_paper({"snow": cpu}, speedup=2 / 1.25, counts={"snow": (10, 4000)})
    assert proj["wall_s"] == pytest.approx((10 * 1.6 + 4000 * 0.2) * 1.25 / 2)
