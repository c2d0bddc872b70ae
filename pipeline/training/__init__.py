"""Training the motion networks on Silver (paper, "Motion Estimation" and "Implementation Details").

- :mod:`~pipeline.training.config`: schedules (:class:`TrainConfig`, :data:`SCHEDULES`);
- :mod:`~pipeline.training.data`: flow caches and the pair dataset;
- :mod:`~pipeline.training.loop`: :func:`train_head`, the one training loop, in one process
  (the Dagster training assets) or on every rank of a torchrun job (``scripts/train_ddp.py``);
- :mod:`~pipeline.training.flow_data`, :mod:`~pipeline.training.flow_loop`: the flow
  network SilverFlow's data (exact flow, screen-fixed damage) and training;
- :mod:`~pipeline.training.plots`: loss curves.

Checkpoints (format, loading, export) belong to inference: :mod:`pipeline.estimation.checkpoints`.
"""

from pipeline.training.config import SCHEDULES, TrainConfig, schedule_name
from pipeline.training.data import (
    PairDataset,
    VideoPairs,
    build_flow_cache,
    cache_flow_method,
    flow_on_network_crop,
    load_video_pairs,
    save_video_pairs,
    split_indices,
    video_pairs_from_frames,
)
from pipeline.training.loop import TrainResult, corner_loss, train_head
from pipeline.training.plots import plot_flow_history, plot_history

__all__ = ["SCHEDULES", "TrainConfig", "schedule_name", "PairDataset", "VideoPairs", "build_flow_cache", "cache_flow_method",
           "flow_on_network_crop", "load_video_pairs", "save_video_pairs", "split_indices", "video_pairs_from_frames",
           "TrainResult", "corner_loss", "train_head", "plot_history", "plot_flow_history"]
