"""Training data of the flow network: Silver frames with their exact, visible static flow.

One :class:`FlowVideo` per rendered Silver video (:func:`make_flow_video`, from the arrays
:func:`pipeline.silver.generate.render_flow_truth` reads):

- ``grays``: the video's frames as the pipeline reads them (decoded from ``frames.mp4``,
  grayscale), under its rendered weather, plus **screen-space variants** of the same clip
  (:data:`AUGMENTATIONS`): drops on the lens, dense uneven fog, night sensor noise under a
  block codec, and an H.264 re-encode at a low quality. Each damages the whole clip, so
  the damage stays fixed to the screen from frame to frame as it does in a real camera;
- ``flows``: for every pair ``(i, i + s)`` (``s`` in ``strides``) the exact flow of the
  static scene from depth and poses, NaN wherever frame ``i + s`` does not show the same
  static point (:func:`pipeline.silver.exact_flow.visible_static_flow`: occlusions, the
  frame's edge, and moving people and cars are *masked*, not given their own motion).

The target is the scene's flow under every variant: the network learns to see through the
weather and the damage, never to follow it.

:func:`sample_batch` draws random crops for training (flips, brightness, gamma and noise
jitter on top); :func:`hold_out_pairs` gives the fixed full-frame pairs the accuracy
tables score.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from pipeline.core import degrade
from pipeline.core.video_io import codec_roundtrip

__all__ = ["AUGMENTATIONS", "FlowVideo", "make_flow_video", "augment_clip", "gray_clip", "sample_batch",
           "hold_out_pairs"]

#: Screen-space damage a training clip can get on top of its rendered weather. ``h264``:
#: libx264 at a fixed quantiser of :data:`H264_QP` (a low-bitrate phone or webcam stream).
AUGMENTATIONS = ("lens-drops", "dense-fog", "night-codec", "h264")
H264_QP = 38
#: Variants a night clip may get (it is dark already: no second night, a block codec instead).
NIGHT_AUGMENTATIONS = ("lens-drops", "block-codec", "h264")


def augment_clip(frames_bgr: np.ndarray, name: str, rng: np.random.Generator, *, fps: float = 24.0) -> np.ndarray:
    """``(N, H, W, 3)`` uint8 BGR clip under one of :data:`AUGMENTATIONS` (or ``block-codec``)."""
    if name == "h264":
        return codec_roundtrip(frames_bgr, codec="libx264", quantiser=H264_QP, fps=max(1, round(fps)))
    if name == "block-codec":
        return degrade.block_codec(frames_bgr, fps=fps)
    return degrade.degrade(frames_bgr, name, rng, fps=fps)


def gray_clip(frames_bgr: np.ndarray) -> np.ndarray:
    """``(N, H, W, 3)`` BGR frames as ``(N, H, W)`` uint8 grayscale."""
    return np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames_bgr])


@dataclass
class FlowVideo:
    """One video's frames (per variant) and the exact flow of its pairs.

    Attributes
    ----------
    name, condition : the video's key and its rendered condition.
    grays : variant name -> ``(N, H, W)`` uint8 frames (``"rendered"`` is always there).
    flows : ``(P, 2, H, W)`` float16 visible static flow of the pairs, NaN where masked.
    pairs : ``(P, 2)`` frame indices ``(i, j)`` of each flow.
    """

    name: str
    condition: str
    grays: dict[str, np.ndarray]
    flows: np.ndarray
    pairs: np.ndarray
    info: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.flows.shape[2:])


def make_flow_video(frames_bgr: np.ndarray, flows: np.ndarray, pairs: np.ndarray, *, name: str, condition: str,
                    variants: int = 2, seed: int = 0, fps: float = 24.0, info: dict | None = None) -> FlowVideo:
    """A video's frames, ``variants`` screen-space variants of them and its exact flows.

    Parameters
    ----------
    frames_bgr : ``(N, H, W, 3)`` uint8 frames as rendered (with their weather).
    flows, pairs : ``(P, 2, H, W)`` flows (NaN where masked) of the frame pairs ``(P, 2)``
        (:func:`pipeline.silver.generate.render_flow_truth`).
    variants : how many of :data:`AUGMENTATIONS` to add (drawn with ``seed``; a night clip
        draws from :data:`NIGHT_AUGMENTATIONS`), 0 for none.
    """
    frames_bgr = np.asarray(frames_bgr)
    if frames_bgr.ndim != 4 or frames_bgr.shape[-1] != 3 or frames_bgr.dtype != np.uint8:
        raise ValueError(f"frames must be an (N, H, W, 3) uint8 clip, got {frames_bgr.dtype} {frames_bgr.shape}")
    flows = np.asarray(flows)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if flows.ndim != 4 or flows.shape[1] != 2 or flows.shape[2:] != frames_bgr.shape[1:3] or len(flows) != len(pairs):
        raise ValueError(f"flows {flows.shape} do not match {len(pairs)} pairs of {frames_bgr.shape[1:3]} frames")
    if len(pairs) and (pairs.min() < 0 or pairs.max() >= len(frames_bgr)):
        raise ValueError("a pair names a frame the clip does not have")
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    pool = NIGHT_AUGMENTATIONS if condition == "night" else AUGMENTATIONS
    chosen = [pool[i] for i in rng.permutation(len(pool))[:max(0, int(variants))]]
    clips = {"rendered": frames_bgr, **{v: augment_clip(frames_bgr, v, rng, fps=fps) for v in chosen}}
    grays = {k: gray_clip(clip) for k, clip in clips.items()}
    return FlowVideo(name=name, condition=condition, grays=grays, flows=flows.astype(np.float16, copy=False),
                     pairs=pairs, info={**(info or {}), "variants": list(grays)})


def _jitter(image: np.ndarray, gain: float, gamma: float) -> np.ndarray:
    return np.clip((image / 255.0) ** gamma * gain, 0.0, 1.0).astype(np.float32)


def sample_batch(videos: list[FlowVideo], rng: np.random.Generator, *, batch: int, crop: tuple[int, int],
                 max_tries: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random training crops: ``(gray0, gray1, flow)``, ``(B, 1, h, w)`` float32 images in
    [0, 1] and ``(B, 2, h, w)`` float32 flows (NaN = masked), ``crop = (h, w)``.

    Each item: a random video, variant, pair and window (one with at least a third of its
    flow valid, else the best of ``max_tries``), flipped left-right half the time (the
    flow's x negated), then a brightness and gamma jitter shared by both frames, a small
    brightness change between them and Gaussian noise of a random strength.
    """
    ch, cw = crop
    g0 = np.empty((batch, 1, ch, cw), np.float32)
    g1 = np.empty_like(g0)
    fl = np.empty((batch, 2, ch, cw), np.float32)
    for b in range(batch):
        video = videos[int(rng.integers(len(videos)))]
        variant = list(video.grays)[int(rng.integers(len(video.grays)))]
        frames = video.grays[variant]
        h, w = video.shape
        best = None
        for _ in range(max_tries):
            k = int(rng.integers(len(video.pairs)))
            y, x = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
            window = video.flows[k, :, y:y + ch, x:x + cw]
            share = float(np.isfinite(window[0]).mean())
            if best is None or share > best[0]:
                best = (share, k, y, x)
            if share >= 1 / 3:
                break
        _, k, y, x = best
        i, j = video.pairs[k]
        a = frames[i, y:y + ch, x:x + cw]
        c = frames[j, y:y + ch, x:x + cw]
        f = video.flows[k, :, y:y + ch, x:x + cw].astype(np.float32)
        if rng.random() < 0.5:
            a, c, f = a[:, ::-1], c[:, ::-1], f[:, :, ::-1] * np.array([-1, 1], np.float32)[:, None, None]
        gain, gamma = float(rng.uniform(0.6, 1.3)), float(np.exp(rng.normal(0, 0.25)))
        sigma = float(rng.choice([0.0, rng.uniform(0, 0.02)]))
        a = _jitter(a, gain, gamma)
        c = _jitter(c, gain * float(rng.uniform(0.97, 1.03)), gamma)
        if sigma:
            a = a + rng.normal(0, sigma, a.shape).astype(np.float32)
            c = c + rng.normal(0, sigma, c.shape).astype(np.float32)
        g0[b, 0], g1[b, 0], fl[b] = a, c, f
    return g0, g1, fl


def hold_out_pairs(video: FlowVideo, *, per_video: int = 8, stride: int = 1):
    """Yield ``(variant, gray0, gray1, flow)`` for ``per_video`` evenly spaced pairs of one
    stride, for every variant (pair by pair, the variants in order): the full-frame pairs
    the accuracy tables score (:func:`pipeline.evaluation.flow_accuracy.silver_pairs`)."""
    idx = np.flatnonzero(video.pairs[:, 1] - video.pairs[:, 0] == stride)
    for k in idx[np.linspace(0, len(idx) - 1, min(per_video, len(idx))).astype(int)]:
        i, j = video.pairs[k]
        for variant, frames in video.grays.items():
            yield variant, frames[i], frames[j], video.flows[k].astype(np.float32)
