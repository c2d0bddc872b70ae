"""The yardstick's weather: the shared screen-space degradations over its exact renders.

Fog, rain and snow are :mod:`pipeline.core.degrade`'s, painted over the clean shaky frames.
Night is rendered rather than painted: the still in linear light with street lamps in it,
filmed through a 1/30 s exposure (motion-blurred sub-frames along the known camera path),
then recorded by the night camera (:func:`pipeline.core.degrade.night_sensor`). Every
condition is seeded per ``(seed, condition)``.

What a frame shows (:func:`seen_shake`) is the truth the measures are taken against. A
sharp frame shows the camera at its own instant; a motion-blurred night frame shows the
camera's mean pose over its exposure: registering the blurred frames (no noise) to the
still finds that pose to 0.03 px, and the mid-exposure pose only to 0.16 px, on this shake.
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.core import conditions as vocabulary
from pipeline.core import degrade
from pipeline.core.errors import SynthstabError
from pipeline.evaluation.yardstick.rendering import Scene, render_clean, render_views, still_trajectory
from pipeline.evaluation.yardstick.trajectory import Trajectory

#: The conditions the yardstick renders by default (the vocabulary's, in its order: normal first).
CONDITIONS = vocabulary.CONDITIONS
#: Rendered on request: dense uneven fog, drops on the lens, night under a block codec.
HARD_CONDITIONS = vocabulary.HARD_CONDITIONS
_ALL = CONDITIONS + HARD_CONDITIONS
#: Motion blur of a night frame: sub-frames over the exposed fraction of the frame interval.
NIGHT_SUBFRAMES, NIGHT_SHUTTER = 5, 1.0


def canonical(condition: str) -> str:
    """The vocabulary's name of a yardstick condition (``clean`` is read as ``normal``);
    :class:`SynthstabError` for one it does not render."""
    try:
        name = vocabulary.canonical_condition(condition)
    except ValueError:
        name = None
    if name not in _ALL:
        raise SynthstabError(f"unknown condition {condition!r}; choose from {', '.join(_ALL)}")
    return name


def condition_rng(seed: int, condition: str) -> np.random.Generator:
    """The generator of ``condition``'s overlay for ``seed`` (the same draws in every test bed)."""
    return np.random.default_rng([int(seed), 11, _ALL.index(condition)])


def _lamps(rng: np.random.Generator, h: int, w: int, scale: float) -> np.ndarray:
    """Linear radiance of a few street lamps (sodium and LED), still-sized, BGR float32."""
    layer = np.zeros((h, w, 3), np.float32)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for _ in range(int(rng.integers(4, 8))):
        x, y = rng.uniform(0.05 * w, 0.95 * w), rng.uniform(0.05 * h, 0.6 * h)
        colour = np.array([0.25, 0.65, 1.0] if rng.random() < 0.6 else [1.0, 0.95, 0.9], np.float32)
        core, glow = rng.uniform(2.0, 4.5) * scale, rng.uniform(10.0, 24.0) * scale
        r2 = (xx - x) ** 2 + (yy - y) ** 2
        layer += (40.0 * np.exp(-r2 / (2 * core ** 2)) + 0.6 * np.exp(-r2 / (2 * glow ** 2)))[..., None] * colour
    return layer


#: The sub-frame times (frames, about the frame's own) a night exposure averages.
NIGHT_OFFSETS = (np.arange(NIGHT_SUBFRAMES) + 0.5) / NIGHT_SUBFRAMES * NIGHT_SHUTTER - NIGHT_SHUTTER / 2


def lit_still(scene: Scene, still_traj: Trajectory, rng: np.random.Generator) -> np.ndarray:
    """The still in linear light with its street lamps (drawn from ``rng``), BGR float32;
    ``still_traj`` is :func:`~pipeline.evaluation.yardstick.rendering.still_trajectory`'s."""
    h, w = scene.image.shape[:2]
    linear = degrade.to_linear(scene.image)
    linear += _lamps(rng, h, w, still_traj.height / 270.0)
    return linear


def render_night(scene: Scene, traj: Trajectory, rng: np.random.Generator) -> np.ndarray:
    """(N, H, W, 3) uint8 night frames: the lit still in linear light, motion-blurred along the
    camera path, through :func:`pipeline.core.degrade.night_sensor` frame by frame."""
    t = still_trajectory(scene.image, traj)
    linear = lit_still(scene, t, rng)
    out = np.empty((t.n_frames, t.height, t.width, 3), np.uint8)
    for i in range(t.n_frames):
        views = render_views(linear, t.frames_at(i + NIGHT_OFFSETS), t.width, t.height, interpolation=cv2.INTER_CUBIC)
        out[i] = degrade.night_sensor(views.mean(axis=0), rng)
    return out


def exposure_offsets(condition: str) -> np.ndarray:
    """The sub-frame times (frames, about the frame's own) one frame of ``condition`` averages:
    :data:`NIGHT_OFFSETS` for the rendered nights, ``[0.0]`` for a sharp frame."""
    return NIGHT_OFFSETS if canonical(condition) in ("night", "night-codec") else np.zeros(1)


def motion_blurred(condition: str) -> bool:
    """Whether a frame of ``condition`` averages several instants (:func:`exposure_offsets`)."""
    return len(exposure_offsets(condition)) > 1


def seen_shake(traj: Trajectory, condition: str) -> np.ndarray:
    """(N, 3, 3) intended view -> what frame ``i`` of ``condition`` shows.

    A sharp frame: ``traj.shake`` (the shake at the frame's instant). A motion-blurred one:
    the mean of the still -> frame maps over its exposure (:func:`exposure_offsets`), the
    pose at which the blur's content registers (to first order in the motion within the
    exposure), times the inverse of the instant's intended view.
    """
    if not motion_blurred(condition):
        return traj.shake
    offsets = exposure_offsets(condition)
    n = traj.n_frames
    mean_maps = np.stack([traj.frames_at(i + offsets).mean(axis=0) for i in range(n)])
    return mean_maps @ np.linalg.inv(traj.intended_at(np.arange(n)))


def render_condition(scene: Scene, traj: Trajectory, condition: str, *, seed: int = 0,
                     clean: np.ndarray | None = None) -> np.ndarray:
    """(N, H, W, 3) uint8 shaky frames under ``condition`` (deterministic per ``seed``).

    ``condition`` is one of :data:`CONDITIONS` or :data:`HARD_CONDITIONS` (an alias such as
    ``clean`` is read; ``night-codec`` is the rendered night through the block codec);
    ``clean`` (the output of :func:`pipeline.evaluation.yardstick.rendering.render_clean`)
    saves re-rendering it.
    """
    condition = canonical(condition)
    rng = condition_rng(seed, condition)
    if condition in ("night", "night-codec"):
        dark = render_night(scene, traj, rng)
        return dark if condition == "night" else degrade.block_codec(dark, fps=traj.fps)
    clean = render_clean(scene, traj) if clean is None else clean
    return degrade.degrade(clean, condition, rng, fps=traj.fps)
