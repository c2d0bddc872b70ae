"""The stabilizer (paper, "Video Stabilization"): camera path -> smoothing -> warp -> crop.

- :mod:`~pipeline.stabilizer.smoothing`: the paper's envelope + Savitzky-Golay smoother,
  Grundmann et al.'s L1-optimal path, a Gaussian;
- :mod:`~pipeline.stabilizer.plan`: shot cuts, paths, crop, corrections (between the passes);
- :mod:`~pipeline.stabilizer.warp`: border-free warp and crop (BGR and YUV 4:2:0);
- :mod:`~pipeline.stabilizer.driver`: the two streaming passes over a video file.
"""

from pipeline.stabilizer.driver import (
                                        StabilizationJob,
                                        StabilizationResult,
                                        prepare_stabilization,
                                        run_stabilization,
                                        stabilize_video,
                                        write_transforms_csv,
)
from pipeline.stabilizer.plan import (
                                        DEFAULT_MIN_CROP,
                                        DEFAULT_SMOOTHING,
                                        MIN_CROP_RATIO,
                                        StabilizationPlan,
                                        check_crop_ratio,
                                        find_cuts,
                                        parse_crop,
                                        plan_stabilization,
)

__all__ = ["StabilizationJob", "StabilizationResult", "prepare_stabilization", "run_stabilization", "stabilize_video",
           "write_transforms_csv", "DEFAULT_MIN_CROP", "DEFAULT_SMOOTHING", "MIN_CROP_RATIO", "StabilizationPlan",
           "check_crop_ratio", "find_cuts", "parse_crop", "plan_stabilization"]
