"""CPU time of the full-frame fill alone, per frame, on a real clip's own inputs.

Runs the stabilizer once in full-frame mode on the first ``--frames`` frames of a clip,
records every :func:`pipeline.stabilizer.fill.fill_frame` call (the current frame, its
correction, its neighbours and their maps), then replays the calls ``--repeats`` times
and reports CPU milliseconds a frame (``time.process_time``, best and median of the
repeats) for ``fill_frame`` and, beside it, the plain warp that the cropped mode does
anyway; the difference is what filling costs.

    python scripts/time_fill.py /path/to/clip.mp4 --frames 150 --repeats 5
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.stabilizer import driver, fill, warp  # noqa: E402


def record(clip: str, frames: int, workdir: Path) -> list[tuple[np.ndarray, np.ndarray, list[fill.Source]]]:
    """The (planes, matrix, sources) of every fill_frame call on the clip's first ``frames``."""
    head = workdir / "head.mp4"
    subprocess.run(["ffmpeg", "-v", "error", "-y", "-i", clip, "-frames:v", str(frames), "-an", "-c:v", "libx264",
                    "-crf", "12", str(head)], check=True)
    calls, original = [], fill.fill_frame

    def recording(planes, matrix, sources=(), **kw):
        calls.append((planes, np.array(matrix), [fill.Source(s.planes, np.array(s.matrix)) for s in sources]))
        return original(planes, matrix, sources, **kw)

    fill.fill_frame = recording
    try:
        driver.stabilize_video(head, workdir / "out.mp4", fill_mode="neighbours")
    finally:
        fill.fill_frame = original
    return calls


def cpu_ms(step, calls, repeats: int) -> tuple[float, float]:
    """(best, median) CPU ms a frame of ``step(planes, matrix, sources)`` over ``calls``."""
    runs = []
    for _ in range(repeats):
        t = time.process_time()
        for planes, matrix, sources in calls:
            step(planes, matrix, sources)
        runs.append((time.process_time() - t) / len(calls) * 1000)
    return min(runs), float(np.median(runs))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clip")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        calls = record(args.clip, args.frames, Path(tmp))
    filled = cpu_ms(lambda p, m, s: fill.fill_frame(p, m, s), calls, args.repeats)
    plain = cpu_ms(lambda p, m, s: warp.warp_planes(p, m), calls, args.repeats)
    print(f"{len(calls)} frames: fill_frame {filled[0]:.2f} ms (median {filled[1]:.2f}), plain warp "
          f"{plain[0]:.2f} ms (median {plain[1]:.2f}), filling {filled[0] - plain[0]:.2f} CPU ms a frame")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
