"""The live benchmark: a clip through ``stabilize - -o -`` and back, every frame accounted for."""

import shutil
import subprocess

import numpy as np
import pytest

from pipeline.evaluation import live_benchmark
from pipeline.evaluation.live_benchmark import LiveRun

pytestmark = pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="the ffmpeg CLI makes the clip")


def test_every_frame_sent_comes_back(tmp_path):
    clip = tmp_path / "in.mp4"
    subprocess.run(["ffmpeg", "-hide_banner", "-loglevel", "error", "-nostdin", "-y", "-f", "lavfi", "-i",
                    "testsrc2=size=160x120:rate=25:duration=1.6", "-c:v", "libx264", "-pix_fmt", "yuv420p", clip],
                   check=True)
    run = live_benchmark.run_live(clip, lookahead_s=0.5, max_frames=40, realtime=False)
    assert run.frames_in == run.frames_out == 40
    assert len(run.latency_s) == 40 and np.all(run.latency_s > 0)
    row = run.summary()
    assert row["bound_s"] == pytest.approx(0.5 + 1 / 25) and row["frames_out"] == 40
    assert "latency_p95_s" in live_benchmark.format_rows([row], markdown=True)


def test_the_summary_judges_the_bound_and_keeping_up():
    steady = LiveRun("c", 64, 48, 25.0, 1.0, latency_s=np.full(100, 0.9))
    assert steady.summary()["within_bound"] and steady.summary()["keeps_up"]
    falling_behind = LiveRun("c", 64, 48, 25.0, 1.0, latency_s=np.linspace(0.9, 4.0, 100))
    assert not falling_behind.summary()["within_bound"] and not falling_behind.summary()["keeps_up"]
