"""The yardstick's known camera: an intended smooth path plus band-limited hand shake.

``G_i`` (:meth:`Trajectory.intended_at`) maps the still to the intended view of frame i,
``S_i`` (:meth:`Trajectory.shake_at`) the intended view to the shaky frame i, both 3x3 pixel
maps in :mod:`pipeline.core.motion`'s convention, at any (fractional) time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core import geometry, motion

DEFAULT_SIZE = (480, 270)
DEFAULT_FRAMES = 120
DEFAULT_FPS = 30.0


@dataclass(frozen=True)
class MotionSpec:
    """The camera: an intended smooth path plus band-limited hand shake.

    Amplitudes are given for a 270 px short side and scale with the frame. ``shake_px`` is
    the RMS per axis of the shake's translation, ``shake_deg`` of its roll, ``shake_zoom``
    of its log scale; the shake is a sum of sinusoids between ``band_hz`` (hand tremor and
    walking jitter), amplitude falling as 1/f.
    """

    shake_px: float = 4.0
    shake_deg: float = 0.6
    shake_zoom: float = 0.002
    band_hz: tuple[float, float] = (1.5, 8.0)
    components: int = 16
    pan_fraction: float = 0.12      # horizontal pan over the clip, as a fraction of the width
    tilt_fraction: float = 0.03     # vertical swing, as a fraction of the height
    zoom_end: float = 1.05          # intended zoom at the end (1 at the start)


class Trajectory:
    """The known camera of one rendered clip, at any time (in frames, fractional allowed).

    ``intended_at(t)`` are the maps still -> intended view ``G``, ``shake_at(t)`` the maps
    intended view -> shaky frame ``S`` (3x3 each); frame ``i`` shows ``S_i @ G_i`` of the still.
    """

    def __init__(self, width: int, height: int, n_frames: int, fps: float, spec: MotionSpec, seed: int,
                 still_centre: tuple[float, float] = (0.0, 0.0)):
        self.width, self.height, self.n_frames, self.fps = int(width), int(height), int(n_frames), float(fps)
        self.spec, self.seed = spec, int(seed)
        self.still_centre = np.asarray(still_centre, dtype=np.float64)
        rng = np.random.default_rng([self.seed, 7])
        k = spec.components
        self._freq = rng.uniform(*spec.band_hz, size=(4, k)) / self.fps         # cycles per frame
        self._phase = rng.uniform(0.0, 2.0 * np.pi, size=(4, k))
        amp = rng.uniform(0.5, 1.0, size=(4, k)) / (self._freq * self.fps)
        unit = self._shake_raw(np.arange(self.n_frames), amp)
        scale = height / 270.0
        target = np.array([spec.shake_px * scale, spec.shake_px * scale, np.deg2rad(spec.shake_deg), spec.shake_zoom])
        rms = np.sqrt(np.mean(unit ** 2, axis=0))
        self._amp = amp * (target / np.where(rms > 0, rms, 1.0))[:, None]

    def _shake_raw(self, t: np.ndarray, amp: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        return np.einsum("ck,nck->nc", amp, np.sin(2 * np.pi * self._freq[None] * t[:, None, None]
                                                  + self._phase[None]))

    def shake_components(self, t) -> np.ndarray:
        """(n, 4): ``tx, ty`` in px, roll in rad, log scale of the shake at times ``t``."""
        return self._shake_raw(t, self._amp)

    def shake_params(self, t) -> np.ndarray:
        """(n, 4) shake similarities in the motion convention ``(tx, ty, theta, s)``."""
        c = self.shake_components(t)
        ref = motion.reference_length(self.width, self.height)
        return np.column_stack([c[:, 0] / ref, c[:, 1] / ref, c[:, 2], np.exp(c[:, 3])])

    def shake_at(self, t) -> np.ndarray:
        """(n, 3, 3) intended view -> shaky frame."""
        return geometry.homogeneous(motion.params_to_matrix(self.shake_params(t), self.width, self.height))

    def _ease(self, t) -> np.ndarray:
        u = np.clip(np.asarray(t, dtype=np.float64).reshape(-1) / max(self.n_frames - 1, 1), 0.0, 1.0)
        return u * u * (3.0 - 2.0 * u)  # smoothstep: starts and ends at rest

    def intended_at(self, t) -> np.ndarray:
        """(n, 3, 3) still -> intended view: ``p = z (X - c - pan) + c_view``."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        e = self._ease(t)
        pan_x = self.spec.pan_fraction * self.width * (e - 0.5)
        pan_y = self.spec.tilt_fraction * self.height * np.sin(np.pi * e)
        z = np.exp(np.log(self.spec.zoom_end) * e)
        cv = motion.image_centre(self.width, self.height)
        m = np.zeros((len(t), 3, 3))
        m[:, 0, 0] = m[:, 1, 1] = z
        m[:, 0, 2] = cv[0] - z * (self.still_centre[0] + pan_x)
        m[:, 1, 2] = cv[1] - z * (self.still_centre[1] + pan_y)
        m[:, 2, 2] = 1.0
        return m

    def frames_at(self, t) -> np.ndarray:
        """(n, 3, 3) still -> shaky frame."""
        return self.shake_at(t) @ self.intended_at(t)

    @property
    def intended(self) -> np.ndarray:
        return self.intended_at(np.arange(self.n_frames))

    @property
    def shake(self) -> np.ndarray:
        return self.shake_at(np.arange(self.n_frames))

    def recentred(self, still_centre) -> Trajectory:
        return Trajectory(self.width, self.height, self.n_frames, self.fps, self.spec, self.seed, still_centre)

    def footprint(self, margin_px: float = 4.0) -> tuple[float, float]:
        """Half extents (x, y) in still px, about the still's centre, that every frame (and the
        sub-frame times of a motion-blurred exposure) sees, plus ``margin_px``."""
        t = np.linspace(-1.0, self.n_frames, 4 * (self.n_frames + 2))
        back = np.linalg.inv(self.recentred((0.0, 0.0)).frames_at(t))
        w, h = self.width - 1.0, self.height - 1.0
        corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1.0]])
        pts = np.einsum("nij,kj->nki", back, corners)[..., :2]
        return float(np.abs(pts[..., 0]).max() + margin_px), float(np.abs(pts[..., 1]).max() + margin_px)


def make_trajectory(width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1], n_frames: int = DEFAULT_FRAMES, *,
                    fps: float = DEFAULT_FPS, spec: MotionSpec | None = None, seed: int = 0) -> Trajectory:
    """A seeded :class:`Trajectory` centred on still coordinate (0, 0) (see :func:`fit_still`)."""
    return Trajectory(width, height, n_frames, fps, spec or MotionSpec(), seed)
