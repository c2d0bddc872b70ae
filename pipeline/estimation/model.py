"""The motion-estimation network (paper, "Motion Estimation"): one readable file.

Both heads of the paper, ``f_tr`` -> (tx, ty) and ``f_rs`` -> (theta, s), are instances of
:class:`AffineNet` with separate weights. The paper's description, and how we fill in what
it leaves to its (unavailable) figure:

- input ``I = [v_i; v_{i+1}; O_i]``, ``(B, 4, 256, 256)``
  (:mod:`pipeline.estimation.network_input` defines the normalisation);
- feature extractor: **four convolutional layers**, then **pooling** and **dropout**;
- regressor: **three linear layers** -> 2 outputs.

Each conv layer is ``Conv2d(stride 2) -> BatchNorm2d -> ReLU``. Downsampling is the
convolution's own stride, not a max-pool after a stride-1 conv: (a) a stride-2 conv is
evaluated at a quarter of the positions, which is what makes training feasible on a small
CPU, and (b) the network regresses *displacements* (flow values) that should be averaged,
not rank-selected; max-pooling keeps the largest activation of each window and is a
poorer, aliasing low-pass for a regression target than a learned strided filter.

The pooling is an adaptive **average** to a small ``pool_size x pool_size`` grid rather than
a global pool, because rotation and scale are only visible in how the flow varies *across*
the image (``flow(p) = (s R - I)(p - c) + t``): the mean flow of each grid cell is a linear
function of ``(t, theta, s)``, and the linear layers can read it off, while a global
average would keep the translation and erase rotation and scale.

Ablations: ``in_channels=2`` is the "no optical flow" network (grayscale pair only);
``out_features=4`` is the "single network" that predicts ``(tr, rs)`` together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from pipeline.estimation.network_input import (
    FLOW_SCALE,
    FLOWFIT_SIZE,
    NETWORK_SIZE,
    RS_SCALE_SCALE,
    RS_THETA_SCALE,
    TR_SCALE,
)

__all__ = ["ModelConfig", "AffineNet", "count_parameters", "FlowFitConfig", "FlowFitNet",
           "weighted_similarity_fit", "similarity_to_targets", "huber_weights"]


@dataclass
class ModelConfig:
    """Architecture of :class:`AffineNet` (defaults: the network we train and ship).

    Attributes
    ----------
    in_channels : 4 = ``[v_i; v_{i+1}; flow_x; flow_y]``; 2 for the no-flow ablation.
    input_size : side ``S`` of the square input (256; tests use smaller).
    conv_channels : output channels of the four conv layers.
    kernel_sizes : kernel of each conv layer (the first sees raw pixels: larger).
    pool_size : side of the adaptive-average grid after the convs.
    dropout : dropout probability after pooling.
    hidden : widths of the first two linear layers (the third outputs ``out_features``).
    out_features : 2 per head; 4 for the single-network ablation.
    """

    in_channels: int = 4
    input_size: int = NETWORK_SIZE
    conv_channels: tuple[int, int, int, int] = (16, 32, 64, 128)
    kernel_sizes: tuple[int, int, int, int] = (5, 3, 3, 3)
    pool_size: int = 4
    dropout: float = 0.2
    hidden: tuple[int, int] = (256, 64)
    out_features: int = 2

    def __post_init__(self):
        self.conv_channels = tuple(int(c) for c in self.conv_channels)
        self.kernel_sizes = tuple(int(k) for k in self.kernel_sizes)
        self.hidden = tuple(int(h) for h in self.hidden)
        if len(self.conv_channels) != 4 or len(self.kernel_sizes) != 4:
            raise ValueError("the feature extractor has four conv layers: give 4 conv_channels and 4 kernel_sizes")
        if len(self.hidden) != 2:
            raise ValueError("the regressor has three linear layers: give 2 hidden widths")
        if self.in_channels not in (2, 4):
            raise ValueError(f"in_channels must be 4 (grays + flow) or 2 (grays only), got {self.in_channels}")
        if self.input_size < 16:
            raise ValueError(f"input_size must be >= 16 (four stride-2 convs), got {self.input_size}")

    @property
    def uses_flow(self) -> bool:
        return self.in_channels == 4


def _conv_block(cin: int, cout: int, kernel: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride=2, padding=kernel // 2, bias=False),  # BN supplies the bias
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class AffineNet(nn.Module):
    """Four strided conv blocks -> adaptive average pool -> dropout -> three linear layers."""

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = config = config or ModelConfig()
        chans = (config.in_channels,) + config.conv_channels
        # (B, C_in, S, S) -> (B, C4, S/16, S/16)
        self.features = nn.Sequential(*[_conv_block(chans[k], chans[k + 1], config.kernel_sizes[k]) for k in range(4)])
        # (B, C4, S/16, S/16) -> (B, C4, P, P)
        self.pool = nn.AdaptiveAvgPool2d(config.pool_size)
        self.dropout = nn.Dropout(config.dropout)
        h1, h2 = config.hidden
        # (B, C4 * P * P) -> (B, out_features)
        self.regressor = nn.Sequential(
            nn.Linear(config.conv_channels[-1] * config.pool_size ** 2, h1),
            nn.ReLU(inplace=True),
            nn.Linear(h1, h2),
            nn.ReLU(inplace=True),
            nn.Linear(h2, config.out_features),
        )
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.Linear)):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        # The last layer starts near zero: the initial prediction is "no motion" (targets ~ 0).
        last = self.regressor[-1]
        nn.init.normal_(last.weight, std=1.0 / math.sqrt(last.in_features) * 0.1)

    def check_input(self, x: torch.Tensor) -> None:
        """Raise ``ValueError`` unless ``x`` is ``(B, C, H, W)`` with this network's C, H, W."""
        c, s = self.config.in_channels, self.config.input_size
        expected = f"(B, C={c}, H={s}, W={s})"
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"AffineNet expects a tensor of shape {expected}, got {type(x).__name__}")
        if x.ndim != 4:
            raise ValueError(f"AffineNet expects a 4-D input of shape {expected}, got {tuple(x.shape)} ({x.ndim}-D)")
        _, cx, hx, wx = x.shape
        wrong = [f"{name}={got} (expected {want})" for name, got, want in (("C", cx, c), ("H", hx, s), ("W", wx, s))
                 if got != want]
        if wrong:
            raise ValueError(f"AffineNet expects input of shape {expected}, got {tuple(x.shape)}: {', '.join(wrong)}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.check_input(x)
        x = self.features(x)            # (B, C4, S/16, S/16)
        x = self.pool(x)                # (B, C4, P, P)
        x = self.dropout(torch.flatten(x, 1))  # (B, C4 * P * P)
        return self.regressor(x)        # (B, out_features)


def count_parameters(model: nn.Module, trainable_only: bool = True) -> int:
    """Number of (trainable) parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


# =========================================================================== beyond the paper
# FlowFitNet: a learned *robust fit* instead of a direct regression.
#
# AffineNet has to learn the geometry "flow field -> (t, theta, s)" from a few thousand
# pairs, and its error stays several pixels. The geometry is known exactly: a similarity
# moves a pixel p by ``flow(p) = (s R - I)(p - c) + t``, which is *linear* in
# ``u = (s cos(theta) - 1, s sin(theta), tx, ty)``. What is hard, and what feature-based
# estimators get wrong in rain, snow and fog, is *which* pixels to trust: rain streaks and
# snow flakes move on their own, cars and people move, fog and night leave low-contrast areas
# where the flow is noise. FlowFitNet therefore learns only a per-cell confidence map and
# solves the similarity in closed form by weighted least squares on the flow (differentiable,
# so the confidence net is trained end to end on the motion error). It is unrolled IRLS:
# a Huber fit gives first residuals; the net sees the frames, the flow and those residuals,
# outputs confidences; a weighted fit gives new residuals; repeat ``iterations`` times.


@dataclass
class FlowFitConfig:
    """Architecture of :class:`FlowFitNet`.

    Attributes
    ----------
    input_size : the *shorter* side ``S`` of the ``[v_i; v_{i+1}; flow]`` input
        (:data:`~pipeline.estimation.network_input.FLOWFIT_SIZE`, 96: the coarse motion only
        has to be right to a pixel or two, tracks refine it; measured against 128, as precise
        after refinement and 15 % faster end to end; tests use smaller). The input is the full frame (``network_input.to_network_gray(...,
        full_frame=True)``): ``(B, 4, S, W)`` or ``(B, 4, H, S)``, sides multiples of ``cell``.
    cell : the fit uses one flow sample (the mean) per ``cell x cell`` block, weighted by one
        confidence each.
    channels : widths of the shared image/flow encoder (two stride-2 convs, S -> S / 4) and
        of the per-iteration confidence head (two 3x3 convs on encoder + residual features);
        (8, 16, 16, 16) with one iteration runs in ~1 ms per pair on one CPU thread at
        172x96 (numpy inference).
    iterations : learned reweighting steps after the Huber initialisation (0: the Huber
        fit alone, no learned part — the ``flowfit-huber`` baseline).
    huber_px : Huber threshold (network pixels) of the initial fit and of the prior weights.
    ridge : Tikhonov weight (relative to the total confidence) pulling ``u`` towards the
        identity, so a nearly all-zero confidence map cannot make the system singular.
    """

    input_size: int = FLOWFIT_SIZE
    cell: int = 4
    channels: tuple[int, int, int, int] = (8, 16, 16, 16)
    iterations: int = 1
    huber_px: float = 1.0
    ridge: float = 1e-4

    def __post_init__(self):
        self.channels = tuple(int(c) for c in self.channels)
        if len(self.channels) != 4:
            raise ValueError("give 4 channel widths: two encoder convs, two confidence convs")
        if self.cell != 4:
            raise ValueError(f"cell must be 4 (the encoder downsamples by 4), got {self.cell}")
        if self.input_size % self.cell or self.input_size < 16:
            raise ValueError(f"input_size must be a multiple of {self.cell} and >= 16, got {self.input_size}")
        if self.iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {self.iterations}")


def _cell_coordinates(n_y: int, n_x: int, cell: float, device, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """``(n_y*n_x,)`` x and y of the centres of an ``n_y x n_x`` grid of ``cell``-pixel cells,
    about the image centre, over half the shorter side (for conditioning)."""
    h, w = n_y * cell, n_x * cell
    half = min(h, w) / 2
    ys = ((torch.arange(n_y, device=device, dtype=dtype) + 0.5) * cell - 0.5 - (h - 1) / 2) / half
    xs = ((torch.arange(n_x, device=device, dtype=dtype) + 0.5) * cell - 0.5 - (w - 1) / 2) / half
    py, px = torch.meshgrid(ys, xs, indexing="ij")
    return px.reshape(-1), py.reshape(-1)


def weighted_similarity_fit(flow_cells: torch.Tensor, weights: torch.Tensor, *, cell: float = 4.0,
                            ridge: float = 1e-4) -> tuple[torch.Tensor, torch.Tensor]:
    """Closed-form weighted least-squares similarity from a flow field (differentiable).

    The model is ``flow(p) = [[a, -b], [b, a]] p + t`` at the cell centres ``p`` (about the
    image centre): rows ``[px, -py, 1, 0]`` for ``flow_x`` and ``[py, px, 0, 1]`` for
    ``flow_y``. Its 4x4 normal matrix needs only the weighted moments of the cell
    positions, so the fit is a handful of weighted sums and one 4x4 solve per pair.

    Parameters
    ----------
    flow_cells : (B, 2, n_y, n_x) flow (network pixels) at the centres of the ``cell x cell``
        blocks of an ``(n_y * cell) x (n_x * cell)`` image (e.g. the blocks' mean flow).
    weights : (B, n_y, n_x) non-negative confidences.
    cell : block side in pixels.
    ridge : Tikhonov weight relative to ``weights.sum()``.

    Returns
    -------
    u : (B, 4) ``(s cos(theta) - 1, s sin(theta), tx_px, ty_px)``, about the image centre
        (translation in network pixels).
    residual : (B, 2, n_y, n_x) ``flow - A u``, network pixels.
    """
    b, _, n_y, n_x = flow_cells.shape
    dtype = torch.float64  # the 4x4 normal equations lose digits in float32
    px, py = _cell_coordinates(n_y, n_x, cell, flow_cells.device, dtype)     # (N,)
    fx, fy = flow_cells.to(dtype).flatten(2).unbind(1)                       # (B, N) each
    w = weights.to(dtype).reshape(b, -1)                                      # (B, N)
    r2 = px * px + py * py
    sw, swx, swy, swr = w.sum(1), w @ px, w @ py, w @ r2                       # (B,) moments
    zero = torch.zeros_like(sw)
    normal = torch.stack([torch.stack([swr, zero, swx, swy], -1), torch.stack([zero, swr, -swy, swx], -1),
                          torch.stack([swx, -swy, sw, zero], -1), torch.stack([swy, swx, zero, sw], -1)], 1)
    wfx, wfy = w * fx, w * fy
    rhs = torch.stack([wfx @ px + wfy @ py, wfy @ px - wfx @ py, wfx.sum(1), wfy.sum(1)], 1)  # (B, 4)
    # ridge towards the identity, shaped like the unweighted normal matrix per cell
    n = px.numel()
    mean_r2, mean_x, mean_y = r2.sum() / n, px.sum() / n, py.sum() / n
    one, z = torch.ones((), dtype=dtype, device=px.device), torch.zeros((), dtype=dtype, device=px.device)
    ata = torch.stack([torch.stack([mean_r2, z, mean_x, mean_y]), torch.stack([z, mean_r2, -mean_y, mean_x]),
                       torch.stack([mean_x, -mean_y, one, z]), torch.stack([mean_y, mean_x, z, one])])
    eye = torch.eye(4, dtype=dtype, device=px.device)
    v = torch.linalg.solve(normal + ridge * sw[:, None, None] * ata + 1e-9 * eye, rhs)   # (B, 4)
    res_x = fx - (v[:, 0:1] * px - v[:, 1:2] * py + v[:, 2:3])
    res_y = fy - (v[:, 0:1] * py + v[:, 1:2] * px + v[:, 3:4])
    residual = torch.stack([res_x, res_y], 1).reshape(b, 2, n_y, n_x)
    half = min(n_y, n_x) * cell / 2
    u = torch.stack([v[:, 0] / half, v[:, 1] / half, v[:, 2], v[:, 3]], dim=1)
    return u.to(flow_cells.dtype), residual.to(flow_cells.dtype)


def similarity_to_targets(u: torch.Tensor, *, size: int) -> torch.Tensor:
    """``(B, 4)`` fit ``u`` -> the normalised targets ``concat(tr, rs)`` of :mod:`pipeline.estimation.network_input`
    (``size``: the image's shorter side in pixels, one translation unit)."""
    a, b = 1.0 + u[:, 0], u[:, 1]
    theta = torch.atan2(b, a)
    scale = torch.sqrt(a * a + b * b)
    tr = u[:, 2:4] * (NETWORK_SIZE / size) / TR_SCALE  # targets are relative to the 256-px frame
    return torch.stack([tr[:, 0], tr[:, 1], torch.rad2deg(theta) / RS_THETA_SCALE,
                        (scale - 1.0) * RS_SCALE_SCALE], dim=1)


def huber_weights(residual: torch.Tensor, threshold: float) -> torch.Tensor:
    """``(B, 2, n, n)`` residual -> ``(B, n, n)`` IRLS weights of the Huber loss."""
    r = torch.sqrt((residual ** 2).sum(1) + 1e-12)
    return threshold / torch.clamp(r, min=threshold)


HUBER_STEPS = 3  # IRLS steps of the initial Huber fit


class FlowFitNet(nn.Module):
    """Learned confidences + weighted least-squares similarity (unrolled IRLS); 4 outputs like head "all"."""

    def __init__(self, config: FlowFitConfig | None = None):
        super().__init__()
        self.config = config = config or FlowFitConfig()
        c1, c2, c3, c4 = config.channels
        # (B, 4, S, S) -> (B, c2, S/4, S/4): image + flow evidence per cell, computed once.
        # The input is averaged 2x2 first (then a stride-1 conv) rather than convolved at
        # stride 2: the same receptive field, and 3x cheaper in numpy inference.
        self.encoder = nn.Sequential(
            nn.AvgPool2d(2), nn.Conv2d(4, c1, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1), nn.ReLU(inplace=True),
        )
        # (B, c2 + 3, n, n) -> (B, 1, n, n) confidence logits, per iteration (shared weights)
        self.confidence = nn.Sequential(
            nn.Conv2d(c2 + 3, c3, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(c3, c4, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(c4, 1, 1),
        )
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                nn.init.zeros_(m.bias)
        last = self.confidence[-1]
        nn.init.normal_(last.weight, std=1e-3)
        nn.init.constant_(last.bias, 2.0)  # sigmoid(2) ~ 0.88: starts as plain IRLS-Huber

    def check_input(self, x: torch.Tensor) -> None:
        s, c = self.config.input_size, self.config.cell
        ok = isinstance(x, torch.Tensor) and x.ndim == 4 and x.shape[1] == 4
        ok = ok and min(x.shape[2:]) == s and x.shape[2] % c == 0 and x.shape[3] % c == 0
        if not ok:
            got = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            raise ValueError(f"FlowFitNet expects input of shape (B, C=4, H, W) with min(H, W) = {s} and H, W "
                             f"multiples of {c}, got {got}")

    def forward(self, x: torch.Tensor, *, return_weights: bool = False):
        self.check_input(x)
        cfg = self.config
        flow = x[:, 2:4] * FLOW_SCALE                               # (B, 2, H, W) network pixels
        flow_cells = nn.functional.avg_pool2d(flow, cfg.cell)       # (B, 2, h, w), h = H / cell
        weights = torch.ones_like(flow_cells[:, 0])                 # (B, h, w)
        for _ in range(HUBER_STEPS):  # Huber initialisation (no learned parameters)
            u, residual = weighted_similarity_fit(flow_cells, weights, cell=cfg.cell, ridge=cfg.ridge)
            weights = huber_weights(residual, cfg.huber_px)
        features = self.encoder(x)                                  # (B, c2, h, w)
        for _ in range(cfg.iterations):
            r = residual / cfg.huber_px
            evidence = torch.cat([features, torch.tanh(r), torch.tanh(r.norm(dim=1, keepdim=True))], dim=1)
            logits = self.confidence(evidence)[:, 0]                # (B, h, w)
            weights = torch.sigmoid(logits) * huber_weights(residual, cfg.huber_px)
            u, residual = weighted_similarity_fit(flow_cells, weights, cell=cfg.cell, ridge=cfg.ridge)
        targets = similarity_to_targets(u, size=cfg.input_size)     # (B, 4)
        return (targets, weights) if return_weights else targets
