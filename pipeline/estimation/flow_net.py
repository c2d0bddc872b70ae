"""SilverFlow: a small coarse-to-fine optical-flow network trained on Silver's exact flow.

The design asks for FlowNet-style flow; the paper feeds FlowNet2 flow to f_tr / f_rs. No
pretrained flow weights can be loaded here, and the public flow sets have no night noise,
snow or codec damage, so this network is trained from scratch on Silver's exact static
flow (:mod:`pipeline.training.flow_data`), under every weather and the screen-fixed
damage of real cameras. One readable file, in the spirit of PWC-Net (Sun et al. 2018):

- **input**: two ``(H, W)`` uint8 grayscale frames. Each is normalised twice, globally
  (zero mean, unit deviation over the frame) and locally (a Gaussian high-pass divided by
  the local deviation, :data:`LOCAL_SIGMA` px), so a thin fog layer and a dark night frame
  arrive at the convolutions with the contrast of a clear day;
- **encoder**: one shared pyramid of stride-2 convolutions, levels ``1/2 .. 1/2**levels``;
- **decoder**, from the coarsest level up: the previous level's flow, upsampled, warps the
  second frame's features; a local cost volume (correlation over ``(2r + 1)**2`` shifts)
  between them, the first frame's features and the flow go through a small CNN that
  predicts the flow's update;
- **output**: the finest decoder's flow (1/4 resolution by default: the static scene's flow
  is smooth between depth edges, and the stabilizer reads it in cells of 4 x 4 pixels or
  more), resampled to the input's size.

Flows are in :mod:`pipeline.core.flow`'s layout and, at every level, in *input* pixels.
Pixel centres are at integers and a level-``l`` pixel ``j`` sits at input pixel
``2**l * j`` (a stride-2 convolution with padding 1 centres output ``j`` on input ``2j``),
so resampling between levels is a ``grid_sample`` at exact positions, and a level's
target is the full-resolution target subsampled every ``2**l`` pixels.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from pipeline.core.errors import SynthstabError
from pipeline.estimation.checkpoint_files import FLOW_CHECKPOINT_FORMAT, read_checkpoint

__all__ = ["FlowNetConfig", "SilverFlowNet", "flow_between", "load_flow_model", "LOCAL_SIGMA"]

#: Standard deviation (input pixels) of the local contrast normalisation.
LOCAL_SIGMA = 6.0
_EPS = 0.01


@dataclass
class FlowNetConfig:
    """Architecture of :class:`SilverFlowNet`.

    Attributes
    ----------
    channels : encoder widths of levels 1/2, 1/4, 1/8, 1/16 (one entry per level).
    radius : cost-volume search radius (level pixels) of each decoder, coarsest first
        (one per decoded level).
    decoder : hidden widths of each decoder CNN.
    finest : the finest decoded level (0 = 1/2, 1 = 1/4, ...).
    """

    channels: tuple[int, ...] = (16, 24, 32, 48)
    radius: tuple[int, ...] = (3, 3, 3)
    decoder: tuple[int, ...] = (48, 32, 24)
    finest: int = 1

    def __post_init__(self):
        self.channels = tuple(int(c) for c in self.channels)
        self.radius = tuple(int(r) for r in self.radius)
        self.decoder = tuple(int(c) for c in self.decoder)
        self.finest = int(self.finest)
        if len(self.channels) < 2 or not 0 <= self.finest < len(self.channels):
            raise ValueError(f"need >= 2 levels and 0 <= finest < levels, got {self.channels}, finest {self.finest}")
        if len(self.radius) != len(self.channels) - self.finest:
            raise ValueError(f"radius needs one entry per decoded level ({len(self.channels) - self.finest}), "
                             f"got {self.radius}")
        if min(self.channels + self.decoder) < 1 or min(self.radius) < 1:
            raise ValueError("widths and radii must be positive")

    @property
    def levels(self) -> int:
        return len(self.channels)

    @property
    def decoded(self) -> list[int]:
        """The decoded levels, coarsest first."""
        return list(range(self.levels - 1, self.finest - 1, -1))

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.LeakyReLU(0.1, inplace=True))


def _gaussian_kernel(sigma: float) -> torch.Tensor:
    half = int(math.ceil(3 * sigma))
    x = torch.arange(-half, half + 1, dtype=torch.float32)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def normalise(gray: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """``(B, 1, H, W)`` images in [0, 1] (sides multiples of 4) -> ``(B, 2, H, W)``: globally
    and locally normalised. The local mean and deviation are smooth, so they are computed
    at quarter resolution (a 4 x 4 mean, then the Gaussian ``kernel``) and resampled."""
    mean = gray.mean(dim=(2, 3), keepdim=True)
    std = gray.std(dim=(2, 3), keepdim=True)
    glob = (gray - mean) / (std + _EPS)
    pad = kernel.numel() // 2
    h, w = gray.shape[2:]

    def blur(x):
        x = F.avg_pool2d(x, 4)
        x = F.conv2d(F.pad(x, (pad, pad, 0, 0), mode="replicate"), kernel.view(1, 1, 1, -1))
        x = F.conv2d(F.pad(x, (0, 0, pad, pad), mode="replicate"), kernel.view(1, 1, -1, 1))
        return F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)

    high = gray - blur(gray)
    local = high / (blur(high * high).sqrt() + _EPS)
    return torch.cat([glob, local], dim=1)


def resample_flow(flow: torch.Tensor, height: int, width: int, scale: float) -> torch.Tensor:
    """A flow on a grid whose pixel ``j`` sits at ``scale * j`` of a finer grid, sampled on
    that finer ``(height, width)`` grid (bilinear, edges clamped). Values are unchanged
    (flows are in input pixels at every level)."""
    b, _, h, w = flow.shape
    ys = torch.arange(height, dtype=flow.dtype, device=flow.device) / scale
    xs = torch.arange(width, dtype=flow.dtype, device=flow.device) / scale
    gx = (2 * xs / max(w - 1, 1) - 1).view(1, 1, width).expand(b, height, width)
    gy = (2 * ys / max(h - 1, 1) - 1).view(1, height, 1).expand(b, height, width)
    grid = torch.stack([gx, gy], dim=-1)
    return F.grid_sample(flow, grid, mode="bilinear", padding_mode="border", align_corners=True)


def warp(features: torch.Tensor, flow: torch.Tensor, scale: float) -> torch.Tensor:
    """``features`` sampled at ``p + flow(p) / scale`` (``flow`` in input pixels, ``features``
    on a grid ``scale`` input pixels apart); zero outside."""
    b, _, h, w = features.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=flow.dtype, device=flow.device),
                            torch.arange(w, dtype=flow.dtype, device=flow.device), indexing="ij")
    px = xs + flow[:, 0] / scale
    py = ys + flow[:, 1] / scale
    grid = torch.stack([2 * px / max(w - 1, 1) - 1, 2 * py / max(h - 1, 1) - 1], dim=-1)
    return F.grid_sample(features, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def _unit(features: torch.Tensor) -> torch.Tensor:
    centred = features - features.mean(dim=1, keepdim=True)
    return centred / (centred.norm(dim=1, keepdim=True) + 1e-6)


def cost_volume(f1: torch.Tensor, f2: torch.Tensor, radius: int) -> torch.Tensor:
    """Correlation of ``f1`` with ``f2`` shifted by every ``(dx, dy)`` in ``[-r, r]**2``:
    ``(B, (2r + 1)**2, H, W)``, the cosine similarity of the feature vectors (each centred
    over its channels). Measured at initialisation on Silver crops, the plain channel mean
    of the products peaks at the true shift no more often than chance (its size follows
    the features' common level, not their match); the cosine does ten times as often, which
    is what lets training start."""
    b, c, h, w = f1.shape
    k = 2 * radius + 1
    patches = F.unfold(_unit(f2), k, padding=radius).view(b, c, k * k, h, w)
    return (patches * _unit(f1).unsqueeze(2)).sum(dim=1)


class _Decoder(nn.Module):
    def __init__(self, cin: int, widths: tuple[int, ...]):
        super().__init__()
        layers, c = [], cin
        for width in widths:
            layers.append(_conv(c, width))
            c = width
        self.body = nn.Sequential(*layers)
        self.out = nn.Conv2d(c, 2, 3, 1, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.body(x))


class SilverFlowNet(nn.Module):
    """Coarse-to-fine flow from frame ``i`` to frame ``i + 1`` (module doc).

    ``forward(gray0, gray1)`` takes ``(B, 1, H, W)`` float images in [0, 1] (any size; padded
    inside to a multiple of ``2**levels``) and returns the list of flows, coarsest first,
    the last one ``(B, 2, H, W)`` at the input's size; :func:`flow_between` is the numpy
    entry point.
    """

    def __init__(self, config: FlowNetConfig | None = None):
        super().__init__()
        self.config = config or FlowNetConfig()
        cfg = self.config
        self.register_buffer("kernel", _gaussian_kernel(LOCAL_SIGMA / 4), persistent=False)
        enc, c = [], 2
        for width in cfg.channels:
            enc.append(nn.Sequential(_conv(c, width, 2), _conv(width, width)))
            c = width
        self.encoder = nn.ModuleList(enc)
        decs = [_Decoder((2 * r + 1) ** 2 + cfg.channels[level] + 2, cfg.decoder)
                for r, level in zip(cfg.radius, cfg.decoded)]
        self.decoders = nn.ModuleList(decs)
        # He initialisation for the leaky ReLUs: PyTorch's default shrinks the activations
        # by ~1.7x a layer, so after the encoder's eight convolutions the features, and the
        # cost volume (their products), are ~1e-4 and the decoders see no correlation.
        heads = {d.out for d in self.decoders}
        for module in self.modules():
            if isinstance(module, nn.Conv2d) and module not in heads:
                nn.init.kaiming_normal_(module.weight, a=0.1, nonlinearity="leaky_relu")
                nn.init.zeros_(module.bias)

    def pyramid(self, x: torch.Tensor) -> list[torch.Tensor]:
        feats = []
        for stage in self.encoder:
            x = stage(x)
            feats.append(x)
        return feats

    def forward(self, gray0: torch.Tensor, gray1: torch.Tensor) -> list[torch.Tensor]:
        if gray0.ndim != 4 or gray0.shape[1] != 1 or gray0.shape != gray1.shape:
            raise ValueError(f"expected two (B, 1, H, W) images of one shape, got {tuple(gray0.shape)} "
                             f"and {tuple(gray1.shape)}")
        cfg = self.config
        h, w = gray0.shape[2:]
        m = 2 ** cfg.levels
        ph, pw = (-h) % m, (-w) % m
        both = torch.cat([gray0, gray1], dim=0)
        if ph or pw:
            both = F.pad(both, (0, pw, 0, ph), mode="replicate")
        feats = self.pyramid(normalise(both, self.kernel))
        b = gray0.shape[0]
        flows, flow = [], None
        for k, level in enumerate(cfg.decoded):
            f1, f2 = feats[level][:b], feats[level][b:]
            scale = 2.0 ** (level + 1)
            lh, lw = f1.shape[2:]
            if flow is None:
                flow = f1.new_zeros((b, 2, lh, lw))
            else:
                flow = resample_flow(flow, lh, lw, 2.0)
            cost = cost_volume(f1, warp(f2, flow, scale), cfg.radius[k])
            flow = flow + self.decoders[k](torch.cat([cost, f1, flow / scale], dim=1)) * scale
            flows.append(flow)
        full = resample_flow(flow, h + ph, w + pw, 2.0 ** (cfg.finest + 1))[:, :, :h, :w]
        flows.append(full)
        return flows


def flow_between(model: SilverFlowNet, prev_gray, next_gray):
    """``(2, H, W)`` float32 numpy flow from ``prev_gray`` to ``next_gray`` (``(H, W)`` uint8)."""
    with torch.inference_mode():
        a = torch.from_numpy(np.ascontiguousarray(prev_gray)).float().div_(255.0)[None, None]
        b = torch.from_numpy(np.ascontiguousarray(next_gray)).float().div_(255.0)[None, None]
        return model(a, b)[-1][0].numpy().astype(np.float32)


def load_flow_model(path) -> tuple[SilverFlowNet, dict]:
    """A trained network and its checkpoint dict (one-line :class:`SynthstabError` for
    anything that is not plainly a SilverFlow checkpoint)."""
    ckpt = read_checkpoint(path, expected_format=FLOW_CHECKPOINT_FORMAT)
    try:
        model = SilverFlowNet(FlowNetConfig(**ckpt["config"]))
        model.load_state_dict(ckpt["model"])
    except (TypeError, ValueError, KeyError, RuntimeError) as exc:
        raise SynthstabError(f"{path}: not a usable SilverFlow checkpoint ({str(exc).splitlines()[0]})") from None
    model.eval()
    return model, ckpt
