"""Training schedules of the motion networks (paper, "Implementation Details").

Each head (``"tr"`` -> (tx, ty), ``"rs"`` -> (theta, s), ``"all"`` for the single-network
ablation, ``"fit"`` for FlowFitNet) has a :class:`TrainConfig` per schedule
(:data:`SCHEDULES`). The paper trains ``f_tr`` 65 epochs (lr 1e-4 -> 1e-5 after epoch 10) and
``f_rs`` 2 epochs, Adam (betas (0.9, 0.999), eps 1e-8), batches of 40, MSE on the
normalised targets of :mod:`pipeline.estimation.network_input`.
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.core import settings

# --------------------------------------------------------------------------- configuration

@dataclass
class TrainConfig:
    """Optimisation settings of one head.

    Attributes
    ----------
    epochs : number of passes over the training pairs.
    batch_size : pairs per step (paper: 40); in a distributed run the global batch, all
        processes together.
    lr, betas, eps : Adam (paper: 1e-4, (0.9, 0.999), 1e-8).
    lr_drop_epoch : from this 0-based epoch on, the learning rate is ``lr_after_drop``
        (paper, f_tr: 10, i.e. epochs 0-9 at 1e-4, then 1e-5); ``None``: never.
    seed : initial weights, subsampling, shuffling, dropout, mirroring.
    device : ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``, ``"cuda:1"``...
    max_pairs : train + validate on at most this many pairs (a seeded random subset).
    val_fraction : the last ``ceil(val_fraction * n)`` selected pairs of every video are the
        validation set (a contiguous tail, so validation pairs are not the immediate
        neighbours of training pairs); 0 disables validation.
    hflip : mirror a random half of every batch left-right (frames, flow; ``tx`` and
        ``theta`` change sign): twice the data for free, and no left/right bias.
    loss : ``"mse"`` on the normalised targets (the paper), or ``"corner"``: the mean
        distance (network pixels) between the four image corners moved by the predicted and
        the true similarity — the affine benchmark's error, robust to the ground truth's
        outlier pairs (an L1-type loss), and it weighs rotation and scale by what they do
        to the image. Needs all four outputs (heads ``"all"`` and ``"fit"``).
    """

    epochs: int = 40
    batch_size: int = 40
    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    lr_drop_epoch: int | None = None
    lr_after_drop: float = 1e-5
    seed: int = 0
    device: str = "auto"
    max_pairs: int | None = None
    val_fraction: float = 0.1
    hflip: bool = False
    loss: str = "mse"

    def __post_init__(self):
        self.betas = tuple(float(b) for b in self.betas)
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError(f"epochs and batch_size must be >= 1, got {self.epochs} and {self.batch_size}")
        if self.loss not in ("mse", "corner"):
            raise ValueError(f"loss must be 'mse' or 'corner', got {self.loss!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")

    def lr_at(self, epoch: int) -> float:
        """Learning rate of 0-based ``epoch``."""
        if self.lr_drop_epoch is not None and epoch >= self.lr_drop_epoch:
            return self.lr_after_drop
        return self.lr


def _paper(epochs: int, drop: int | None) -> TrainConfig:
    return TrainConfig(epochs=epochs, batch_size=40, lr=1e-4, lr_drop_epoch=drop, lr_after_drop=1e-5,
                       max_pairs=None, val_fraction=0.05)


#: Training schedules: ``SCHEDULES[schedule][head]``; a data profile (:data:`pipeline.silver.datasets.PROFILES`)
#: trains on the schedule of its own name unless ``SYNTHSTAB_SCHEDULE`` names another (:func:`schedule_name`).
#:
#: - ``"paper"``: the paper's schedule (f_tr 65 epochs, lr 1e-4 -> 1e-5 after 10; f_rs 2
#:   epochs; the single network gets f_tr's schedule). Meant for a GPU and the full data.
#: - ``"default"``: what a 2-core CPU trains in well under an hour: at most 1000 pairs,
#:   ~23 steps of 40 per epoch at ~0.6 s (forward + backward, one thread) plus ~0.1 s of
#:   input assembly per step; 20 epochs are ~5-8 min per head (seven AffineNet checkpoints:
#:   the paper's two and five ablations, so the schedule is half the 40 epochs used before). With ~1000 steps instead of
#:   the paper's ~23k, lr starts at 1e-3 and drops to 1e-4 for the last quarter: on 100
#:   make_shaky_frames pairs, 60 steps at 1e-3 vs 1e-4 reached validation MSE 0.021 vs
#:   0.018 for tr (a tie) and 0.111 vs 0.156 for rs, whose 1e-4 run had barely started.
#: - ``"tiny"``: seconds, for tests and smoke runs.
SCHEDULES: dict[str, dict[str, TrainConfig]] = {
    "paper": {"tr": _paper(65, 10), "rs": _paper(2, None), "all": _paper(65, 10)},
    "default": {head: TrainConfig(epochs=20, lr=1e-3, lr_drop_epoch=15, lr_after_drop=1e-4, max_pairs=1000,
                                  val_fraction=0.1) for head in ("tr", "rs", "all")},
    "tiny": {head: TrainConfig(epochs=2, batch_size=4, lr=1e-3, max_pairs=16, val_fraction=0.25, device="cpu")
             for head in ("tr", "rs", "all", "fit")},
}
#: FlowFitNet (head ``"fit"``, beyond the paper) has ~6.5k parameters (96 px input) and starts
#: as a Huber fit; an epoch of the default data (~1,030 training pairs) takes ~3 s on one
#: CPU core, so it gets 40 epochs (lr drop for the last quarter; ~2 min). Mirrored pairs
#: double the data; the corner loss is the benchmark's error.
for _name, _epochs in (("paper", 60), ("default", 40)):
    SCHEDULES[_name]["fit"] = TrainConfig(epochs=_epochs, batch_size=16, lr=3e-4, lr_drop_epoch=_epochs * 3 // 4,
                                         lr_after_drop=3e-5, max_pairs=None, val_fraction=0.1, hflip=True,
                                         loss="corner")



#: ``"paper-cpu"``: the paper-profile data on this project's 2-core CPU in about 1.8 h for all
#: eight checkpoints (measured per step: ~0.7 s for a batch of 40 through AffineNet on one
#: thread; FlowFitNet ~3 ms per pair). How it differs from the paper's schedule: f_tr and
#: the single network 3 epochs instead of 65 (~1,050 steps instead of ~23k), f_rs its 2
#: epochs; lr 1e-3 dropping to 1e-4 for the last epoch instead of 1e-4 -> 1e-5, because at
#: ~1k steps 1e-4 has barely started (see ``"default"``); the "more data" ablation
#: (VSNC35 + VSAC65, ~2.9x the pairs) is capped at the same number of pairs as VSNC35 so
#: that it gets the same number of steps, not the same epochs; FlowFitNet 10 epochs.
#: Every epoch is a checkpoint, so an interrupted run resumes (``make train`` again).
_PAPER_VSNC35_PAIRS = 35 * 399
SCHEDULES["paper-cpu"] = {
    "tr": TrainConfig(epochs=3, batch_size=40, lr=1e-3, lr_drop_epoch=2, lr_after_drop=1e-4,
                      max_pairs=_PAPER_VSNC35_PAIRS, val_fraction=0.05),
    "rs": TrainConfig(epochs=2, batch_size=40, lr=1e-3, lr_drop_epoch=1, lr_after_drop=1e-4,
                      max_pairs=_PAPER_VSNC35_PAIRS, val_fraction=0.05),
    "all": TrainConfig(epochs=3, batch_size=40, lr=1e-3, lr_drop_epoch=2, lr_after_drop=1e-4,
                       max_pairs=_PAPER_VSNC35_PAIRS, val_fraction=0.05),
    "fit": TrainConfig(epochs=10, batch_size=16, lr=3e-4, lr_drop_epoch=8, lr_after_drop=3e-5, max_pairs=None,
                       val_fraction=0.1, hflip=True, loss="corner"),
}


def schedule_name(profile: str) -> str:
    """The training schedule of a data profile: ``SYNTHSTAB_SCHEDULE`` when set (e.g.
    ``paper-cpu`` for the paper-profile data on a CPU), else the profile's own name."""
    name = settings.current().schedule or profile
    if name not in SCHEDULES:
        raise ValueError(f"unknown training schedule {name!r}; choose one of {', '.join(SCHEDULES)}")
    return name


def schedule_of(head: str, train_config: dict) -> str | None:
    """The name of the schedule (:data:`SCHEDULES`) whose ``head`` configuration is
    ``train_config`` (a checkpoint's ``train_config``), ignoring the device; ``None`` if none is."""
    from dataclasses import asdict

    from pipeline.estimation.checkpoints import plain_values  # the form a checkpoint stores (torch)

    def stored(cfg: dict) -> dict:
        return {k: v for k, v in plain_values(cfg).items() if k != "device"}

    want = stored(dict(train_config))
    for name, heads in SCHEDULES.items():
        if head in heads and stored(asdict(heads[head])) == want:
            return name
    return None
