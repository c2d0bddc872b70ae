"""The motion-estimation network (paper, "Motion Estimation"): one readable file.

Both heads of the paper, ``f_tr`` -> (tx, ty) and ``f_rs`` -> (theta, s), are instances of
:class:`AffineNet` with separate weights. The paper's description, and how we fill in what
it leaves to its (unavailable) figure:

- input ``I = [v_i; v_{i+1}; O_i]``, ``(B, 4, 256, 256)``
  (:mod:`pipeline.network_input` defines the normalisation);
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

from .network_input import NETWORK_SIZE

__all__ = ["ModelConfig", "AffineNet", "count_parameters"]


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
