"""The stabilizer (paper, "Video Stabilization"): camera path -> smoothing -> warp -> crop.

- :mod:`~pipeline.stabilizer.smoothing`: the paper's envelope + Savitzky-Golay smoother, a Gaussian;
- :mod:`~pipeline.stabilizer.planner`: the path planned inside the crop window (a banded QP
  towards the smoother's path, or Grundmann et al.'s L1-optimal path), and ``--crop auto``;
- :mod:`~pipeline.stabilizer.plan`: shot cuts, paths, crop and corrections of a whole clip;
- :mod:`~pipeline.stabilizer.rolling`: the same, decided frame by frame with bounded lookahead;
- :mod:`~pipeline.stabilizer.warp`: border-free warp and crop (BGR and the decoded planes);
- :mod:`~pipeline.stabilizer.driver`: the one pipelined pass over a video (a file or a stream).

The names below are loaded when first used, so importing a light module of this package
(the CLI's option defaults) does not import the video I/O, OpenCV or the estimators.
"""

from importlib import import_module

_EXPORTS = {
    "StabilizationJob": "driver", "StabilizationResult": "driver", "prepare_stabilization": "driver",
    "run_stabilization": "driver", "stabilize_video": "driver", "write_transforms_csv": "driver",
    "DEFAULT_MIN_CROP": "plan", "DEFAULT_SMOOTHING": "plan", "MIN_CROP_RATIO": "plan",
    "StabilizationPlan": "plan", "check_crop_ratio": "plan", "find_cuts": "plan", "parse_crop": "plan",
    "plan_stabilization": "plan",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'pipeline.stabilizer' has no attribute {name!r}")
    return getattr(import_module(f"pipeline.stabilizer.{module}"), name)
