"""Does a better coarse flow help the default estimator? Pair-motion error on the yardstick.

Runs the default estimator (``--motion learned``) on the yardstick's clips, once with its
coarse flow from DIS (as shipped) and once from SilverFlow, and prints the mean and 90th
percentile corner error (px) of every pair motion against the exact one::

    .venv/bin/python scripts/compare_coarse_flow.py --conditions normal night lens-drops \\
        night-codec dense-fog --scenes 2
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pipeline.core import motion, video_io
from pipeline.estimation import flowfit
from pipeline.estimation.dense_flow import estimate_flow
from pipeline.estimation.factory import make_estimator
from pipeline.estimation.protocol import estimate_motion
from pipeline.evaluation.yardstick import fit_scene, make_trajectory, pick_scenes, render_condition, write_input
from pipeline.evaluation.yardstick.rendering import still_trajectory

W, H = 480, 270
CORNERS = np.array([[0, 0, 1], [W - 1, 0, 1], [0, H - 1, 1], [W - 1, H - 1, 1]], float)


def pair_errors(video: Path, true: np.ndarray) -> np.ndarray:
    track = estimate_motion(iter(video_io.iter_frames(video)), make_estimator("learned"))
    est = motion.params_to_matrix(track.params, W, H)
    return np.array([np.sqrt(np.mean(np.sum((CORNERS @ m.T - CORNERS @ t[:2].T) ** 2, 1))) for m, t in zip(est, true)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--conditions", nargs="+", default=["normal", "night", "lens-drops", "night-codec", "dense-fog"])
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--flows", nargs="+", default=["dis-ultrafast", "silverflow"],
                        help="coarse flow methods (dis-ultrafast is what the default fits)")
    args = parser.parse_args()
    shipped = flowfit.fit_flow
    traj = make_trajectory(W, H, 120, seed=0)
    print("| condition | scene | " + " | ".join(f"{f}: mean / p90 px (s)" for f in args.flows) + " |")
    print("|---|---|" + "---|" * len(args.flows))
    for condition in args.conditions:
        for scene in pick_scenes(traj, n=3, seed=0)[:args.scenes]:
            scene = fit_scene(scene, traj)
            frames_at = still_trajectory(scene.image, traj).frames_at(np.arange(traj.n_frames))
            true = np.array([frames_at[i + 1] @ np.linalg.inv(frames_at[i]) for i in range(len(frames_at) - 1)])
            video = write_input(render_condition(scene, traj, condition, seed=0), Path(tempfile.mkdtemp()) / "in.mp4")
            cells = []
            for method in args.flows:
                flowfit.fit_flow = lambda a, b, decluttered=False, m=method: estimate_flow(a, b, method=m)
                t0 = time.perf_counter()
                err = pair_errors(video, true)
                cells.append(f"{np.nanmean(err):.3f} / {np.nanpercentile(err, 90):.3f} ({time.perf_counter() - t0:.1f})")
            flowfit.fit_flow = shipped
            print(f"| {condition} | {scene.key} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
