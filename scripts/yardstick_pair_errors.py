"""Pair-motion error of an estimator on the yardstick's scenes, against the exact motion.

The yardstick scores a whole stabilization; this looks one step earlier, at the pair
motions the estimator hands the planner, run over each degraded clip (encoded as the
yardstick encodes it) in sequence as ``stabilize`` runs it (``estimate_motion``, revisions
included). The yardstick's scenes and conditions, but every scene moved along the one shake
path of ``seed`` (``synthstab yardstick`` gives each scene a shake of its own), so these
clips are not the yardstick run's inputs. Per scene and condition:
the mean and 90th percentile of the corner error (px) against what the frames show (a
motion-blurred night frame: the mean pose of its exposure) and the slope of the estimated
against the true horizontal translation (1: unbiased; below 1: motions read short, as when
something fixed to the screen holds the tracks).

    SYNTHSTAB_REAL_VIDEOS=/path/to/clips python scripts/yardstick_pair_errors.py fog-drops lens-drops
    SYNTHSTAB_REAL_VIDEOS=/path/to/clips python scripts/yardstick_pair_errors.py snow --crf 0   # lossless inputs
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from pipeline.core import geometry, motion, video_io
from pipeline.estimation.factory import make_estimator
from pipeline.estimation.protocol import estimate_motion
from pipeline.evaluation.yardstick import fit_scene, make_trajectory, pick_scenes, render_condition, seen_shake
from pipeline.evaluation.yardstick.run import INPUT_CRF, write_input


def pair_errors(condition: str, *, method: str = "learned", scenes: int = 3, seed: int = 0,
                crf: int = INPUT_CRF) -> list[dict]:
    traj = make_trajectory(seed=seed)
    w, h = traj.width, traj.height
    rows = []
    for scene in pick_scenes(traj, seed=seed)[:scenes]:
        scene = fit_scene(scene, traj)
        # what each frame shows (a night frame: its exposure's mean pose); the still's centre cancels
        frames_at = seen_shake(traj, condition) @ traj.intended
        true = np.array([b @ np.linalg.inv(a) for a, b in zip(frames_at, frames_at[1:])])[:, :2]
        with tempfile.TemporaryDirectory() as work:
            video = write_input(render_condition(scene, traj, condition, seed=seed), Path(work) / "input.mp4", crf=crf)
            track = estimate_motion(video_io.iter_frames(video), make_estimator(method))
        est = motion.params_to_matrix(track.params, w, h)
        err = geometry.corner_distances(est, true, w, h).mean(axis=-1)
        slope = float(np.polyfit(true[:, 0, 2], est[:, 0, 2], 1)[0])
        rows.append({"scene": scene.key, "condition": condition, "mean_px": float(err.mean()),
                     "p90_px": float(np.percentile(err, 90)), "first10_px": float(err[:10].mean()), "slope": slope})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("conditions", nargs="+")
    parser.add_argument("--method", default="learned")
    parser.add_argument("--scenes", type=int, default=3)
    parser.add_argument("--crf", type=int, default=INPUT_CRF, help="x264 crf of the inputs (0: lossless)")
    args = parser.parse_args()
    print("| scene | condition | mean px | p90 px | first 10 pairs px | slope |")
    print("|---|---|---|---|---|---|")
    for condition in args.conditions:
        for r in pair_errors(condition, method=args.method, scenes=args.scenes, crf=args.crf):
            print(f"| {r['scene']} | {r['condition']} | {r['mean_px']:.3f} | {r['p90_px']:.3f} | "
                  f"{r['first10_px']:.3f} | {r['slope']:.3f} |")


if __name__ == "__main__":
    main()
