"""Peak memory of ``synthstab stabilize`` against clip length (``synthstab memory-benchmark``).

The stabilizer holds only the frames of its lookahead (one pipelined pass), so its peak
resident set should not depend on how long the video is. This generates shaky clips of each length (:mod:`pipeline.evaluation.shaky_clips`),
stabilizes each in a fresh subprocess and reads that process's own peak RSS from
``wait4`` (the kernel's ``ru_maxrss``: exact, no polling, threads included;
:func:`pipeline.evaluation.benchmark.run_process`).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

from pipeline.core.console import print_result
from pipeline.core.errors import SynthstabError
from pipeline.evaluation.benchmark import run_process, work_folder
from pipeline.evaluation.cli_runs import synthstab_command, synthstab_env


@dataclass(frozen=True)
class MemoryRun:
    """One ``synthstab stabilize`` subprocess: its peak RSS (MiB) and wall time (s)."""

    frames: int
    peak_rss_mib: float
    seconds: float


def stabilize_peak_rss(source: str | os.PathLike, output: str | os.PathLike, *, motion: str = "klt",
                       extra_args: tuple[str, ...] = ()) -> MemoryRun:
    """Run ``synthstab stabilize source -o output`` in a subprocess; its peak RSS and time.

    Raises
    ------
    SynthstabError
        The subprocess failed (its last stderr line is in the message).
    """
    from pipeline.core.video_io import count_frames

    run = run_process([*synthstab_command(), "stabilize", os.fspath(source), "-o", os.fspath(output), "-q",
                       "--motion", motion, *extra_args], env=synthstab_env())
    if run.error:
        raise SynthstabError(f"stabilize failed on '{source}' ({run.error})")
    return MemoryRun(frames=count_frames(source), peak_rss_mib=run.peak_rss_mib, seconds=run.wall_s)


def format_table(rows: list[dict], *, markdown: bool = False) -> str:
    """Rows of :func:`run_memory_benchmark` as text or Markdown."""
    head = ["clip", "size", "frames", "peak RSS (MiB)", "vs shortest (MiB)", "wall s", "fps"]
    table = [[r["clip"], r["size"], str(r["frames"]), f"{r['peak_rss_mib']:.1f}", f"{r['delta_mib']:+.1f}",
              f"{r['seconds']:.1f}", f"{r['frames'] / r['seconds']:.1f}"] for r in rows]
    if markdown:
        return "\n".join(["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|",
                          *("| " + " | ".join(row) + " |" for row in table)])
    widths = [max(len(x) for x in col) for col in zip(head, *table)]
    return "\n".join("  ".join(x.ljust(w) for x, w in zip(row, widths)) for row in [head, *table])


def run_memory_benchmark(*, seconds=(10.0, 60.0), size: str = "1920x1080", fps: float = 30.0,
                         motion: str = "klt", out_dir=None, markdown: bool = False, seed: int = 0) -> list[dict]:
    """Generate a clip per length, stabilize each in a subprocess, print peak RSS per length.

    Parameters
    ----------
    seconds : clip lengths in seconds.
    size : ``"WxH"``.
    out_dir : keep the clips here and reuse them on the next run (default: a temporary
        folder, removed afterwards).

    Returns
    -------
    list of dict (also printed as a table).
    """
    from pipeline.evaluation.shaky_clips import parse_size, write_shaky_video

    try:
        width, height = parse_size(size)
    except ValueError as err:
        raise SynthstabError(str(err)) from None
    if not seconds or min(seconds) <= 0 or fps <= 0:
        raise SynthstabError("--seconds and --fps must be positive")
    rows: list[dict] = []
    with work_folder(out_dir, prefix="synthstab-memory-") as out:
        for length in sorted(seconds):
            n_frames = max(2, round(length * fps))
            clip = out / f"shaky_{size}_{length:g}s_{fps:g}fps_seed{seed}.mp4"
            if not clip.is_file():  # written atomically: an existing clip is complete (reused with --out)
                print(f"generating {clip.name} ({n_frames} frames)", file=sys.stderr)
                write_shaky_video(clip, width=width, height=height, n_frames=n_frames, fps=fps, seed=seed)
            print(f"stabilizing {clip.name}", file=sys.stderr)
            run = stabilize_peak_rss(clip, out / f"{clip.stem}.stable.mp4", motion=motion)
            rows.append({"clip": f"{length:g} s", "size": size, "frames": run.frames,
                         "peak_rss_mib": run.peak_rss_mib, "seconds": run.seconds})
            (out / f"{clip.stem}.stable.mp4").unlink(missing_ok=True)
    for r in rows:
        r["delta_mib"] = r["peak_rss_mib"] - rows[0]["peak_rss_mib"]
    print_result(format_table(rows, markdown=markdown))
    return rows
