"""Train one motion head on several processes / GPUs with DistributedDataParallel.

Run it with torchrun, one process per GPU (or per CPU socket, with gloo)::

    .venv/bin/torchrun --nproc_per_node 4 scripts/train_ddp.py --head tr --schedule paper \\
        --data data/synthetic/paper/vsnc35-*/flow_cache --out data/models/ddp/f_tr.pt
    .venv/bin/torchrun --nproc_per_node 4 scripts/train_ddp.py --head fit --schedule paper \\
        --data data/synthetic/paper/vsnc35-*/flow_cache_full --out data/models/ddp/f_fit.pt

``--data`` names flow-cache folders (:func:`pipeline.training.data.save_video_pairs`), as
the ``flow_cache_synthetic`` asset writes them for every synthetic video:
``synthetic/<profile>/<video>/flow_cache`` (centre crops, heads ``tr``, ``rs``, ``all``) and
``.../flow_cache_full`` (full frames, head ``fit``), see :mod:`pipeline.core.layout`.

This is only a launcher: it initialises the process group (NCCL on CUDA, else gloo), picks
``SCHEDULES[schedule][head]`` with the overrides given, and every process calls
:func:`pipeline.training.loop.train_head`, which shards the epochs, averages the gradients,
lets rank 0 validate and write the checkpoint after every epoch, and resumes from it
(``--no-resume`` starts over). ``--batch-size`` is the global batch. The checkpoint loads with
:func:`pipeline.estimation.checkpoints.load_model`. Without torchrun it trains in one process,
exactly like ``train_head``.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace
from pathlib import Path

import torch
import torch.distributed as dist

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from pipeline.core.errors import SynthstabError  # noqa: E402
from pipeline.core.layout import CROP_CACHE, FULL_FRAME_CACHE  # noqa: E402
from pipeline.estimation.model import FlowFitConfig, ModelConfig  # noqa: E402
from pipeline.training import SCHEDULES, PairDataset, train_head  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="+", required=True, help="flow-cache folders (grays.npy, flows.npy, params.npy)")
    p.add_argument("--head", default="tr", choices=("tr", "rs", "all", "fit"))
    p.add_argument("--schedule", "--profile", dest="schedule", default="default", choices=sorted(SCHEDULES),
                   help="training schedule (pipeline.training.config.SCHEDULES; --profile is its old name)")
    p.add_argument("--epochs", type=int, default=None, help="override the schedule's epochs")
    p.add_argument("--batch-size", type=int, default=None, help="global batch (all processes together)")
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--no-flow", action="store_true", help="grayscale-only inputs (ablation; not for --head fit)")
    p.add_argument("--conv-channels", type=int, nargs=4, default=None,
                   help="architecture override (tests): AffineNet's conv_channels, FlowFitNet's channels")
    p.add_argument("--hidden", type=int, nargs=2, default=None, help="AffineNet architecture override (tests)")
    p.add_argument("--iterations", type=int, default=None, help="FlowFitNet architecture override (tests)")
    p.add_argument("--device", default="auto", choices=("auto", "cuda", "cpu"),
                   help="auto: each process's GPU (LOCAL_RANK) when CUDA is available, else the CPU")
    p.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="continue from --out when it exists (default); --no-resume starts over")
    p.add_argument("--out", required=True, help="checkpoint written by rank 0 after every epoch")
    return p.parse_args(argv)


def _video_name(folder: Path) -> str:
    """``synthetic/<profile>/<video>/flow_cache`` -> ``<video>``; any other folder: its own name."""
    return folder.parent.name if folder.name in (CROP_CACHE, FULL_FRAME_CACHE) else folder.name


def _model_config(args: argparse.Namespace, dataset: PairDataset) -> ModelConfig | FlowFitConfig:
    if args.head == "fit":
        if args.hidden:
            raise SynthstabError("--hidden is an AffineNet setting; FlowFitNet (--head fit) has none")
        config = FlowFitConfig(input_size=dataset.size)
        if args.conv_channels:
            config = replace(config, channels=tuple(args.conv_channels))
        return replace(config, iterations=args.iterations) if args.iterations is not None else config
    if args.iterations is not None:
        raise SynthstabError("--iterations is a FlowFitNet setting (--head fit)")
    config = ModelConfig(in_channels=dataset.in_channels, input_size=dataset.size,
                         out_features=4 if args.head == "all" else 2)
    if args.conv_channels:
        config = replace(config, conv_channels=tuple(args.conv_channels))
    return replace(config, hidden=tuple(args.hidden)) if args.hidden else config


def train(args: argparse.Namespace, device: torch.device) -> None:
    rank, world = (dist.get_rank(), dist.get_world_size()) if dist.is_initialized() else (0, 1)
    folders = [Path(d) for d in args.data]
    wrong = CROP_CACHE if args.head == "fit" else FULL_FRAME_CACHE
    if any(f.name == wrong for f in folders):
        need = "full-frame caches (flow_cache_full)" if args.head == "fit" else "centre-crop caches (flow_cache)"
        raise SynthstabError(f"head {args.head!r} trains on {need}, got {wrong} folders")
    overrides = {k: v for k, v in (("epochs", args.epochs), ("batch_size", args.batch_size), ("lr", args.lr),
                                   ("seed", args.seed)) if v is not None}
    config = replace(SCHEDULES[args.schedule][args.head], **overrides, device=str(device))
    dataset = PairDataset(folders, use_flow=not args.no_flow)
    data = {**dataset.describe(), "videos": [_video_name(f) for f in folders]}

    def report(record: dict) -> None:
        if rank == 0:
            print(f"epoch {record['epoch']}: train {record['train_loss']:.4f} val {record['val_loss']} "
                  f"({record['seconds']:.1f} s, {world} processes)", flush=True)

    result = train_head(args.head, dataset, config, model_config=_model_config(args, dataset),
                        checkpoint_path=args.out, data=data, resume=args.resume, progress=sys.stderr.isatty(),
                        on_epoch=report)
    if rank == 0:
        done = f"resumed from a checkpoint of {result.resumed_from} epochs, " if result.resumed_from else ""
        print(f"{done}trained {result.epochs_run} epochs on {result.n_train} pairs: {result.checkpoint_path}",
              flush=True)


def main(argv=None) -> int:
    args = parse_args(argv)
    distributed = "RANK" in os.environ  # set by torchrun
    local_rank = int(os.environ.get("LOCAL_RANK", 0))
    use_cuda = args.device == "cuda" or (args.device == "auto" and torch.cuda.is_available())
    device = torch.device("cuda", local_rank) if use_cuda else torch.device("cpu")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if distributed:
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    try:
        train(args, device)
    finally:
        if distributed:
            dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except SynthstabError as err:
        print(f"train_ddp: error: {err}", file=sys.stderr)
        sys.exit(2)
