"""The training loop of every motion network: one process, or one rank of a distributed job.

:func:`train_head` trains one head with MSE on its normalised targets (the paper) or the
corner loss (:func:`corner_loss`), checkpoints after every epoch
(:func:`pipeline.estimation.checkpoints.save_checkpoint`) and resumes from its last one.

Distributed: when the caller has initialised :mod:`torch.distributed` with more than one
process (``scripts/train_ddp.py`` under torchrun does), every process calls
:func:`train_head` with the same arguments. The model is wrapped in
``DistributedDataParallel`` (gradients averaged over the processes); every epoch's training
pairs are sharded by a ``DistributedSampler`` (a new permutation per epoch, ``set_epoch``;
it repeats a few pairs so that every shard has the same length); ``config.batch_size`` is
the global batch (each process takes ``ceil(batch_size / world_size)`` pairs of it); rank 0
validates and writes the checkpoint while the others wait for it; and every process resumes
from the same checkpoint (so it must lie on a filesystem that all of them read).

History: one record per epoch, with ``epoch``, ``lr``, ``train_loss`` (the training loss,
averaged over the epoch's pairs of all processes), ``val_loss`` (MSE on the normalised
targets, whatever the training loss; ``None`` without validation pairs), ``val_rmse`` (per
output) and ``seconds``. The checkpoint holds all records, the weights, the optimizer state,
the configurations, the data description and ``world_size``.

Reproducibility: the weights are initialised from ``seed``; every epoch reseeds torch (for
dropout) and the shuffling / mirroring generator from ``(seed, epoch)`` (and the rank, in a
distributed job), and the learning rate is a function of the epoch, so a run resumed from
its per-epoch checkpoint ends with the same weights as an uninterrupted one (on CPU; for a
distributed job, with the same number of processes). A distributed run is not bitwise equal
to a single-process one: the shards change which pairs meet in a batch, and each process's
batch norm sees its own share of the batch.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, Subset

from pipeline.core.errors import SynthstabError
from pipeline.estimation.checkpoints import (
    CHECKPOINT_FORMAT,
    build_model,
    plain_values,
    read_checkpoint,
    resolve_device,
    save_checkpoint,
)
from pipeline.estimation.model import FlowFitConfig, ModelConfig
from pipeline.estimation.network_input import NETWORK_SIZE, RS_SCALE_SCALE, RS_THETA_SCALE, TR_SCALE, head_columns
from pipeline.training.config import TrainConfig
from pipeline.training.data import PairDataset, split_indices

# --------------------------------------------------------------------------- training

@dataclass
class TrainResult:
    """Outcome of :func:`train_head` (the same on every rank of a distributed job)."""

    model: nn.Module                      # trained AffineNet / FlowFitNet (eval mode, on CPU)
    head: str
    history: list[dict[str, Any]]         # one record per epoch (all epochs, resumed ones included)
    checkpoint_path: Path
    epochs_run: int                       # epochs trained by this call (0: already finished)
    resumed_from: int | None              # epochs already done when this call started, if resumed
    n_train: int = 0
    n_val: int = 0

    @property
    def final_val_loss(self) -> float | None:
        return self.history[-1]["val_loss"] if self.history else None


def _check_resume(ckpt: dict[str, Any], path: Path, head: str, model_config: ModelConfig | FlowFitConfig,
                  config: TrainConfig,
                  data: dict[str, Any]) -> None:
    def differ(what: str) -> SynthstabError:
        return SynthstabError(f"checkpoint {path} was trained with a different {what}; "
                              f"delete it or pass resume=False to start over")

    if ckpt.get("head") != head:
        raise differ(f"head ({ckpt.get('head')!r}, not {head!r})")
    if ckpt.get("model_config") != plain_values(asdict(model_config)):
        raise differ("model configuration")
    ignore = ("epochs", "device")  # more epochs extend a run; the device does not change the result's meaning
    saved = {k: v for k, v in ckpt.get("train_config", {}).items() if k not in ignore}
    if saved != {k: v for k, v in plain_values(asdict(config)).items() if k not in ignore}:
        raise differ("training configuration")
    if ckpt.get("data") != plain_values(data):
        raise differ("data description")


def _mirror_half(x: torch.Tensor, y: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror a random half of a batch left-right: images and flow flip, ``flow_x``, ``tx``, ``theta`` negate."""
    pick = torch.rand(len(x), generator=gen) < 0.5
    if not pick.any():
        return x, y
    x, y = x.clone(), y.clone()
    xm = torch.flip(x[pick], dims=[-1])
    if xm.shape[1] == 4:
        xm[:, 2] = -xm[:, 2]
    x[pick] = xm
    y[pick, 0] = -y[pick, 0]   # tx
    y[pick, 2] = -y[pick, 2]   # theta (y points down: a mirror reverses the turning sense)
    return x, y


def corner_loss(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """Mean corner distance (network pixels) between ``(B, 4)`` normalised targets ``concat(tr, rs)``."""
    half = (NETWORK_SIZE - 1) / 2.0
    corners = torch.tensor([[-half, -half], [half, -half], [-half, half], [half, half]], dtype=pred.dtype,
                           device=pred.device)                                     # (4, 2), about the centre

    def moved(y: torch.Tensor) -> torch.Tensor:                                    # (B, 4, 2)
        theta = torch.deg2rad(y[:, 2] * RS_THETA_SCALE)
        s = 1.0 + y[:, 3] / RS_SCALE_SCALE
        c, sn = s * torch.cos(theta), s * torch.sin(theta)
        x = c[:, None] * corners[None, :, 0] - sn[:, None] * corners[None, :, 1]
        yy = sn[:, None] * corners[None, :, 0] + c[:, None] * corners[None, :, 1]
        return torch.stack([x, yy], dim=-1) + (y[:, None, 0:2] * TR_SCALE)

    return torch.sqrt(((moved(pred) - moved(true)) ** 2).sum(-1) + 1e-12).mean()


def _evaluate(model: nn.Module, loader: DataLoader, cols: slice, device: torch.device) -> tuple[float | None, list]:
    if len(loader.dataset) == 0:
        return None, []
    model.eval()
    sq = None
    n = 0
    with torch.no_grad():
        for x, y in loader:
            pred = model(x.to(device))
            err = (pred - y[:, cols].to(device)).double() ** 2
            sq = err.sum(0) if sq is None else sq + err.sum(0)
            n += len(x)
    per_col = (sq / n).cpu()
    return float(per_col.mean()), [float(v) for v in per_col.sqrt()]


# --------------------------------------------------------------------------- distributed helpers

def _world() -> tuple[int, int]:
    """``(rank, world_size)`` of the initialised process group, ``(0, 1)`` without one."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _rank_seed(epoch_seed: int, rank: int) -> int:
    """A distinct, reproducible seed per (epoch, rank): dropout and mirroring differ between processes."""
    return int(np.random.SeedSequence([epoch_seed, rank]).generate_state(1, dtype=np.uint64)[0])


def _any_rank(flag: bool, device: torch.device) -> bool:
    """True on every rank when ``flag`` is true on any (so all raise together instead of hanging)."""
    t = torch.tensor([1.0 if flag else 0.0], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item())


def _same_on_every_rank(value: int, device: torch.device) -> bool:
    t = torch.tensor([value, -value], dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return int(t[0].item()) == -int(t[1].item())


def _from_rank0(obj: Any, device: torch.device) -> Any:
    box = [obj]
    dist.broadcast_object_list(box, src=0, device=device if device.type == "cuda" else None)
    return box[0]


# --------------------------------------------------------------------------- the loop

def train_head(head: str, dataset: PairDataset, config: TrainConfig, *,
               model_config: ModelConfig | FlowFitConfig | None = None,
               checkpoint_path: str | os.PathLike, data: dict[str, Any] | None = None, resume: bool = True,
               progress: bool = True, on_epoch: Callable[[dict[str, Any]], None] | None = None) -> TrainResult:
    """Train one head; checkpoint after every epoch, resume from the last one.

    In one process, or as one rank of an initialised :mod:`torch.distributed` group of
    several processes (every rank calls it with the same arguments; see the module docstring).

    Parameters
    ----------
    head : ``"tr"`` (tx, ty), ``"rs"`` (theta, s), ``"all"`` (single-network ablation) or
        ``"fit"`` (:class:`FlowFitNet`, needs flow).
    dataset : the pairs; split into train / validation by ``config`` (:func:`split_indices`).
    config : optimisation settings (e.g. ``SCHEDULES["default"][head]``); ``batch_size`` is the
        global batch of all processes together. In a distributed job on CUDA, ``"auto"`` /
        ``"cuda"`` mean each process's current device (``torch.cuda.set_device``).
    model_config : architecture; default ``ModelConfig`` with ``in_channels`` from the dataset,
        ``input_size`` from its images and ``out_features`` from the head (``FlowFitConfig``
        with the images' size for head ``"fit"``).
    checkpoint_path : written atomically after every epoch (by rank 0 in a distributed job,
        on a filesystem every process reads).
    data : plain description of the training data, stored in the checkpoint (and compared
        on resume).
    resume : continue from ``checkpoint_path`` when it exists (at the next epoch; a finished
        run returns at once). ``False`` starts over and overwrites it.
    progress : show a tqdm bar (rank 0 only).
    on_epoch : called with each epoch's history record after its checkpoint is written (on
        every rank, with rank 0's record).

    Returns
    -------
    TrainResult
        The trained model (on CPU, eval mode) and the history of all epochs.

    Raises
    ------
    ValueError
        The model configuration does not fit the head or the data.
    SynthstabError
        No training pairs, a checkpoint of a different run, or a diverged loss.
    """
    cols = head_columns(head)
    n_out = len(range(4)[cols])
    model_config = _model_config_for(head, dataset, model_config, n_out)
    data = dict(data or {})
    path = Path(checkpoint_path)
    rank, world = _world()
    device = resolve_device(config.device)
    if world > 1 and device.type == "cuda" and device.index is None:
        device = torch.device("cuda", torch.cuda.current_device())

    torch.manual_seed(config.seed)  # the same initial weights on every rank (DDP also broadcasts rank 0's)
    model = build_model(head, model_config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, betas=config.betas, eps=config.eps)
    history: list[dict[str, Any]] = []
    start = 0
    resumed_from = None
    if resume and path.exists():
        ckpt = read_checkpoint(path, map_location=device)
        _check_resume(ckpt, path, head, model_config, config, data)
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        history = list(ckpt["history"])
        start = resumed_from = int(ckpt["epoch"]) + 1
    if world > 1 and not _same_on_every_rank(start, device):
        raise SynthstabError(f"the processes found different checkpoints at {path}: a distributed job needs a "
                             f"filesystem that every process shares")

    train_idx, val_idx = split_indices(dataset, config)  # deterministic: the same on every rank
    if len(train_idx) == 0:
        raise SynthstabError(f"no training pairs (dataset has {len(dataset)} usable pairs)")
    val_loader = DataLoader(Subset(dataset, val_idx.tolist()), batch_size=config.batch_size, shuffle=False)

    def result(epochs_run: int) -> TrainResult:
        model.eval()
        return TrainResult(model.cpu(), head, history, path, epochs_run, resumed_from, len(train_idx), len(val_idx))

    if start >= config.epochs:
        return result(0)
    if config.loss == "corner" and n_out != 4:
        raise ValueError(f"loss 'corner' needs all four outputs; head {head!r} predicts {n_out}")
    run = _EpochRunner(model, optimizer, dataset, train_idx, config, cols, device, head, rank, world)
    saved = {"model_config": model_config, "data": data, "n_train": len(train_idx), "n_val": len(val_idx)}
    from tqdm.auto import tqdm

    bar = tqdm(total=(config.epochs - start) * run.steps_per_epoch, desc=f"train {head}", unit="step",
               disable=not progress or rank != 0, leave=False)
    try:
        for epoch in range(start, config.epochs):
            t0 = time.perf_counter()
            lr = config.lr_at(epoch)
            total, count = run.epoch(epoch, lr, bar)
            record = None
            if rank == 0:
                val_loss, val_rmse = _evaluate(model, val_loader, cols, device)
                record = {"epoch": epoch, "lr": lr, "train_loss": total / count, "val_loss": val_loss,
                          "val_rmse": val_rmse, "seconds": time.perf_counter() - t0}
                history.append(record)
                _save_epoch(path, model, optimizer, epoch, history, head, config, world, **saved)
            if world > 1:  # the others wait here until rank 0 has written the checkpoint
                record = _from_rank0(record, device)
                if rank != 0:
                    history.append(record)
            if on_epoch is not None:
                on_epoch(record)
    finally:
        bar.close()
    return result(config.epochs - start)


def _model_config_for(head: str, dataset: PairDataset, model_config: ModelConfig | FlowFitConfig | None,
                      n_out: int) -> ModelConfig | FlowFitConfig:
    """``model_config`` (or the default one for ``head`` and ``dataset``), checked against both."""
    if head == "fit":
        model_config = model_config or FlowFitConfig(input_size=dataset.size)
        if not dataset.use_flow:
            raise ValueError("head 'fit' (FlowFitNet) fits the flow: the dataset needs use_flow=True")
    else:
        if model_config is None:
            model_config = ModelConfig(in_channels=dataset.in_channels, input_size=dataset.size, out_features=n_out)
        if model_config.out_features != n_out:
            raise ValueError(f"head {head!r} predicts {n_out} values, model_config.out_features is "
                             f"{model_config.out_features}")
        if model_config.in_channels != dataset.in_channels:
            raise ValueError(f"model_config.in_channels={model_config.in_channels} but the dataset gives "
                             f"{dataset.in_channels}-channel inputs (use_flow={dataset.use_flow})")
        if dataset.shape[0] != dataset.shape[1]:
            raise ValueError(f"AffineNet takes square centre crops; the dataset's images are {dataset.shape}")
    if model_config.input_size != dataset.size:
        raise ValueError(f"model_config.input_size={model_config.input_size} but the dataset's images are "
                         f"{dataset.size}x{dataset.size}")
    return model_config


class _EpochRunner:
    """One epoch of training steps, in one process or on one rank of a distributed job:
    the loader (a fresh seeded shuffle per epoch, or this rank's shard), dropout and
    mirroring seeds, the optimizer steps and the divergence check."""

    def __init__(self, model: nn.Module, optimizer: torch.optim.Optimizer, dataset: PairDataset,
                 train_idx: np.ndarray, config: TrainConfig, cols: slice, device: torch.device, head: str,
                 rank: int, world: int):
        self.model, self.optimizer, self.config, self.cols, self.device = model, optimizer, config, cols, device
        self.head, self.rank, self.world = head, rank, world
        self.train_set = Subset(dataset, train_idx.tolist())
        self.loss_fn = corner_loss if config.loss == "corner" else nn.MSELoss()
        if world > 1:
            self.net: nn.Module = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda"
                                                          else None)
            batch_size = math.ceil(config.batch_size / world)
            if batch_size * world != config.batch_size and rank == 0:
                warnings.warn(f"batch_size {config.batch_size} does not split evenly over {world} processes: "
                              f"the global batch is {batch_size * world}", stacklevel=3)
            self.sampler = DistributedSampler(self.train_set, num_replicas=world, rank=rank, shuffle=True,
                                              seed=config.seed)
            self.shard_loader = DataLoader(self.train_set, batch_size=batch_size, sampler=self.sampler)
            self.steps_per_epoch = len(self.shard_loader)
        else:
            self.net = model
            self.steps_per_epoch = math.ceil(len(train_idx) / config.batch_size)

    def epoch(self, epoch: int, lr: float, bar) -> tuple[float, int]:
        """Train one epoch at ``lr``; the summed loss and the pairs seen (all processes)."""
        config, device = self.config, self.device
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        epoch_seed = config.seed * 1_000_003 + epoch
        if self.world > 1:
            seed = _rank_seed(epoch_seed, self.rank)
            torch.manual_seed(seed)  # dropout
            gen = torch.Generator().manual_seed(seed)  # mirroring
            self.sampler.set_epoch(epoch)  # a new permutation per epoch, the same on every rank
            loader = self.shard_loader
        else:
            torch.manual_seed(epoch_seed)  # dropout
            gen = torch.Generator().manual_seed(epoch_seed)  # shuffling, mirroring
            loader = DataLoader(self.train_set, batch_size=config.batch_size, shuffle=True, generator=gen)
        self.net.train()
        total, count = 0.0, 0
        for x, y in loader:
            if config.hflip:
                x, y = _mirror_half(x, y, gen)
            x, y = x.to(device), y[:, self.cols].to(device)
            self.optimizer.zero_grad(set_to_none=True)
            loss = self.loss_fn(self.net(x), y)
            diverged = not torch.isfinite(loss)
            if self.world > 1:
                diverged = _any_rank(diverged, device)
            if diverged:
                where = f"loss {loss.item()}" if not torch.isfinite(loss) else "on another process"
                raise SynthstabError(f"training of head {self.head!r} diverged ({where}) at epoch {epoch}; "
                                     f"lower the learning rate")
            loss.backward()  # DistributedDataParallel averages the gradients over the processes here
            self.optimizer.step()
            total += loss.item() * len(x)
            count += len(x)
            bar.update(1)
            bar.set_postfix(epoch=epoch, loss=f"{loss.item():.4f}")
        if self.world > 1:
            sums = torch.tensor([total, count], dtype=torch.float64, device=device)
            dist.all_reduce(sums)
            total, count = float(sums[0]), int(sums[1])
        return total, count


def _save_epoch(path: Path, model: nn.Module, optimizer: torch.optim.Optimizer, epoch: int,
                history: list[dict[str, Any]], head: str, config: TrainConfig, world: int, *,
                model_config: ModelConfig | FlowFitConfig, data: dict[str, Any], n_train: int, n_val: int) -> None:
    """The checkpoint after ``epoch`` (:func:`pipeline.estimation.checkpoints.save_checkpoint`)."""
    save_checkpoint({
        "format": CHECKPOINT_FORMAT,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "epoch": epoch,
        "history": plain_values(history),
        "model_config": plain_values(asdict(model_config)),
        "train_config": plain_values(asdict(config)),
        "data": plain_values(data),
        "head": head,
        "n_train": n_train,
        "n_val": n_val,
        "world_size": world,
        "torch_version": str(torch.__version__),
    }, path)
