"""Pair-motion estimation (paper, "Motion Estimation"): consecutive frames -> one 4-DoF
similarity per pair, in :mod:`pipeline.core.motion`'s convention.

- :mod:`~pipeline.estimation.protocol`: the estimator protocol, :class:`PairMotion`,
  :class:`MotionTrack`, :func:`estimate_motion` (a whole video) and gap bridging;
- :mod:`~pipeline.estimation.classical`: KLT and ORB/SIFT x RANSAC/MAGSAC/LMEDS (paper Table 5);
- :mod:`~pipeline.estimation.dense_flow`: DIS / Farneback optical flow;
- :mod:`~pipeline.estimation.network_input`: the networks' input and targets;
- :mod:`~pipeline.estimation.model`: AffineNet (the paper's f_tr / f_rs) and FlowFitNet;
- :mod:`~pipeline.estimation.checkpoints`: the checkpoint format, loading and validation;
- :mod:`~pipeline.estimation.learned`: the networks as an estimator;
- :mod:`~pipeline.estimation.factory`: :func:`make_estimator`, one factory for all.
"""

from pipeline.estimation.factory import CLASSICAL_METHODS, DEFAULT_METHOD, ESTIMATORS, LEARNED_VARIANTS, make_estimator
from pipeline.estimation.protocol import MotionTrack, PairMotion, bridge_failures, estimate_motion

__all__ = ["CLASSICAL_METHODS", "DEFAULT_METHOD", "ESTIMATORS", "LEARNED_VARIANTS", "make_estimator", "MotionTrack",
           "PairMotion", "bridge_failures", "estimate_motion"]
