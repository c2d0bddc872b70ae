"""Live stabilization as a viewer sees it (``synthstab live-benchmark``).

A clip is sent through a pipe to ``synthstab stabilize - -o -`` at its own frame rate, the
way a camera delivers it (NUT, x264 ``zerolatency``), and the stabilized stream is read
back as it comes. Each frame's **latency** is the time from the moment it was written into
the pipe to the moment it came out decoded. The bound the live mode promises is its
lookahead plus one frame (plus the start-up, for the first frames): a frame is decided
once the lookahead after it has arrived. A run **keeps up** when the last frames are no
later than the first ones (the delay does not grow with time).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.core import video_io
from pipeline.core.errors import SynthstabError


@dataclass
class LiveRun:
    """One live run: per-frame latency (s), the lookahead and the clip's rate and size."""

    source: str
    width: int
    height: int
    fps: float
    lookahead_s: float
    latency_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    startup_s: float = 0.0
    frames_in: int = 0
    frames_out: int = 0
    wall_s: float = 0.0

    @property
    def bound_s(self) -> float:
        """What the live mode promises a frame: its lookahead plus one frame."""
        return self.lookahead_s + 1.0 / self.fps

    def summary(self) -> dict:
        lat = self.latency_s
        steady = lat[len(lat) // 4:] if len(lat) >= 8 else lat
        return {"clip": self.source, "size": f"{self.width}x{self.height}", "fps": round(self.fps, 3),
                "lookahead_s": self.lookahead_s, "frames_in": self.frames_in, "frames_out": self.frames_out,
                "startup_s": round(self.startup_s, 3),
                "latency_median_s": round(float(np.median(steady)), 3) if len(steady) else None,
                "latency_p95_s": round(float(np.percentile(steady, 95)), 3) if len(steady) else None,
                "latency_max_s": round(float(steady.max()), 3) if len(steady) else None,
                "bound_s": round(self.bound_s, 3),
                "within_bound": bool(len(steady) and np.percentile(steady, 95) <= self.bound_s),
                "keeps_up": bool(len(lat) >= 8 and np.median(lat[-len(lat) // 4:])
                                 <= np.median(lat[len(lat) // 4:len(lat) // 2]) + 1.0 / self.fps)}


def _frames(source, size: tuple[int, int] | None, max_frames: int | None):
    for frame in video_io.iter_frames(source, max_frames=max_frames):
        if size is not None and (frame.shape[1], frame.shape[0]) != size:
            frame = cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
        yield frame


def run_live(source: str | os.PathLike, *, lookahead_s: float = 1.0, size: tuple[int, int] | None = None,
             max_frames: int | None = 300, motion: str | None = None, realtime: bool = True) -> LiveRun:
    """Stream ``source`` through ``synthstab stabilize - -o -`` and time every frame.

    Parameters
    ----------
    source : a video file (decoded first, so the feeder keeps the clip's own pace).
    lookahead_s : the stabilizer's ``--lookahead``.
    size : (width, height) to scale the clip to (e.g. 1280x720), or None.
    max_frames : frames sent (None: the whole clip).
    motion : ``--motion`` (None: the default estimator).
    realtime : send at the clip's frame rate (False: as fast as the pipe takes them).
    """
    info = video_io.probe_video(source)
    frames = list(_frames(source, size, max_frames))  # decoded up front: the feeder only paces
    if len(frames) < 2:
        raise SynthstabError(f"'{source}' has fewer than 2 frames")
    h, w = frames[0].shape[:2]
    fps = float(info.fps) or 30.0
    cmd = [sys.executable, "-m", "pipeline.cli", "stabilize", "-", "-o", "-", "-q", "--lookahead", str(lookahead_s)]
    if motion:
        cmd += ["--motion", motion]
    # unbuffered: the reader gets each packet as it arrives (a buffered read waits to fill up)
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
    sent: list[float] = []
    errors: list[BaseException] = []

    def feed() -> None:
        try:
            with video_io.VideoWriter(proc.stdin, fps=fps, width=w, height=h, crf=18, preset="ultrafast",
                                      tune="zerolatency", container_format="nut") as writer:
                t0 = time.perf_counter()
                for i, frame in enumerate(frames):
                    if realtime:
                        delay = t0 + i / fps - time.perf_counter()
                        if delay > 0:
                            time.sleep(delay)
                    writer.write(frame, i / fps)
                    sent.append(time.perf_counter())
        except BaseException as err:  # reported after the run
            errors.append(err)
        finally:
            try:
                proc.stdin.close()
            except OSError:
                pass

    received: list[float] = []
    start = time.perf_counter()
    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        reader = video_io.VideoReader(proc.stdout)
        for _ in reader.frames():
            received.append(time.perf_counter())
    except video_io.VideoError as err:
        errors.append(err)
    feeder.join(timeout=60)
    stderr = proc.stderr.read().decode(errors="replace")
    code = proc.wait(timeout=60)
    if code != 0 or (errors and not received):
        last = (stderr.strip().splitlines() or [str(errors[0]) if errors else "no output"])[-1]
        raise SynthstabError(f"live run failed on '{source}' (exit {code}): {last}")
    n = min(len(sent), len(received))
    latency = np.array(received[:n]) - np.array(sent[:n])
    return LiveRun(source=os.path.basename(os.fspath(source)), width=w, height=h, fps=fps, lookahead_s=lookahead_s,
                   latency_s=latency, startup_s=float(received[0] - start) if received else 0.0,
                   frames_in=len(sent), frames_out=len(received), wall_s=time.perf_counter() - start)


def format_rows(rows: list[dict], *, markdown: bool = False) -> str:
    """The runs as a table (plain or Markdown)."""
    cols = ["clip", "size", "fps", "lookahead_s", "frames_in", "frames_out", "startup_s", "latency_median_s",
            "latency_p95_s", "latency_max_s", "bound_s", "within_bound", "keeps_up"]
    table = [[str(r[c]) for c in cols] for r in rows]
    if markdown:
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in table])
    widths = [max(len(c), *(len(row[i]) for row in table)) for i, c in enumerate(cols)]
    out = ["  ".join(c.ljust(wd) for c, wd in zip(cols, widths))]
    return "\n".join(out + ["  ".join(v.ljust(wd) for v, wd in zip(row, widths)) for row in table])
