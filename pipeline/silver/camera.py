"""The first-person camera: an agent walking the route, looking ahead, panning, with shake.

The paper records with a Cinemachine camera on a navigation agent and shakes it with a
noise profile whose amplitude and frequency are drawn uniformly per video, applied to both
translation and rotation. Here:

- **Intentional motion** (``CameraTrack.smooth_poses``): the agent walks the route polyline
  at ``walk_speed_mps`` (corners rounded by averaging the path over +-``CORNER_RADIUS_M``
  of arc length), eyes at ``eye_height_m``; its heading points at the route point
  ``look_ahead_m`` further on (so it turns smoothly before a corner); a slow sinusoidal pan
  (``pan_amplitude_deg``, ``pan_period_s``) and a gentle tilt swing look around; a small
  walking bob (vertical at step frequency, lateral sway at half of it) rides on top.
- **Shake** (``CameraTrack.poses`` = smooth pose @ shake): a noise profile in the camera's
  own frame, one channel each for yaw / pitch / roll (amplitude ``shake_rotation_deg``) and
  x / y / z (amplitude ``shake_translation_m``). Each channel is a sum of a few sinusoids at
  frequencies spread around ``shake_frequency_hz`` with random phases, plus 1-D gradient
  (Perlin) noise at the same frequency, scaled so that the channel's RMS is
  ``amplitude / sqrt(2)`` (the RMS of a sinusoid of that amplitude). Doubling an amplitude
  doubles the shake exactly; the seed is ``recipe.seed`` (its own stream).

Poses are 4x4 camera-to-world matrices in the OpenGL convention of :mod:`.world`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.silver.recipe import SceneRecipe
from pipeline.silver.world import intrinsics

CORNER_RADIUS_M = 1.5       # half-width of the arc-length window that rounds route corners
STEP_LENGTH_M = 0.7         # one step; the bob runs at walk_speed / STEP_LENGTH_M Hz
BOB_VERTICAL_M = 0.012      # walking bob (part of the intentional motion, kept small)
BOB_LATERAL_M = 0.006
TILT_DOWN_DEG = 3.0         # people look slightly down while walking
TILT_SWING_FRACTION = 0.25  # tilt swing amplitude as a fraction of the pan amplitude
_RNG_STREAM = 0xCA3E7A      # keeps the camera's random stream apart from the scene's


@dataclass
class CameraTrack:
    """Camera poses of one video. ``poses[i]`` is the camera at ``times[i]`` (frame ``i`` at
    ``i / fps`` unless :func:`camera_trajectory` was given other instants)."""

    poses: np.ndarray            # (N, 4, 4) shaky camera-to-world (OpenGL)
    smooth_poses: np.ndarray     # (N, 4, 4) the same without shake (the intentional motion)
    K: np.ndarray                # (3, 3) OpenCV intrinsics, see world.intrinsics
    times: np.ndarray            # (N,) seconds
    width: int
    height: int
    fps: float
    shake_rotation_deg: np.ndarray | None = None   # (N, 3) the shake: yaw, pitch, roll (degrees)
    shake_translation_m: np.ndarray | None = None  # (N, 3) the shake along camera x, y, z (GL)

    def __len__(self) -> int:
        return len(self.poses)


# --------------------------------------------------------------------------- pose helpers

def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world pose (OpenGL: looks down -z, +y up) at ``eye`` looking at ``target``."""
    eye = np.asarray(eye, dtype=np.float64)
    fwd = np.asarray(target, dtype=np.float64) - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(up, dtype=np.float64))
    n = np.linalg.norm(right)
    if n < 1e-9:  # looking straight along `up`: pick any right vector
        right = np.cross(fwd, [1.0, 0.0, 0.0] if abs(fwd[0]) < 0.9 else [0.0, 1.0, 0.0])
        n = np.linalg.norm(right)
    right /= n
    cam_up = np.cross(right, fwd)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, cam_up, -fwd, eye
    return pose


def heading_pose(eye, yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Pose at ``eye`` looking along world heading ``yaw`` (radians, counter-clockwise from
    +x), tilted up by ``pitch`` and rolled by ``roll`` (radians; positive roll lifts the
    camera's right side, about its +z axis, so the image content turns clockwise)."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    fwd = np.array([cy * cp, sy * cp, sp])
    right = np.array([sy, -cy, 0.0])
    up = np.cross(right, fwd)
    cr, sr = np.cos(roll), np.sin(roll)
    right, up = cr * right + sr * up, -sr * right + cr * up
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, up, -fwd, np.asarray(eye, float)
    return pose


def _rot(axis: int, angle: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations about a coordinate axis by ``angle`` (N,) radians."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((len(angle), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[:, axis, axis] = 1.0
    R[:, i, i], R[:, j, j], R[:, i, j], R[:, j, i] = c, c, -s, s
    return R


def local_offset(yaw_pitch_roll_rad: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(N, 4, 4) camera-local transforms: yaw about the camera's +y (up), pitch about +x
    (right), roll about +z (backwards), then translation in camera axes (OpenGL)."""
    ypr = np.atleast_2d(yaw_pitch_roll_rad)
    R = _rot(1, ypr[:, 0]) @ _rot(0, ypr[:, 1]) @ _rot(2, ypr[:, 2])
    T = np.tile(np.eye(4), (len(ypr), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = np.atleast_2d(translation)
    return T


# --------------------------------------------------------------------------- route

def _dedupe(route: np.ndarray) -> np.ndarray:
    pts = [route[0]]
    for p in route[1:]:
        if np.linalg.norm(p - pts[-1]) > 1e-9:
            pts.append(p)
    if len(pts) < 2:
        raise ValueError("route needs at least two distinct points")
    return np.asarray(pts)


def _route_points_at(route: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points (M, 2) at arc lengths ``s`` (M,) along the polyline, extended straight
    beyond both ends (the agent keeps walking if the route is short)."""
    pts = _dedupe(route)
    seg = np.diff(pts, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    starts = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
    idx = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(seg) - 1)
    return pts[idx] + seg[idx] * ((s - starts[idx]) / seg_len[idx])[:, None]


def _smoothed_route(route: np.ndarray, s: np.ndarray, radius: float, n: int = 15) -> np.ndarray:
    """Route points averaged over arc length ``[s - radius, s + radius]`` (rounds corners)."""
    offs = np.linspace(-radius, radius, n)
    pts = _route_points_at(route, (s[:, None] + offs[None, :]).ravel())
    return pts.reshape(len(s), n, 2).mean(axis=1)


# --------------------------------------------------------------------------- noise profile

def _perlin_1d(x: np.ndarray, gradients: np.ndarray) -> np.ndarray:
    """Classic 1-D gradient noise on lattice gradients (periodic in len(gradients))."""
    i0 = np.floor(x).astype(np.int64)
    f = x - i0
    g0 = gradients[i0 % len(gradients)]
    g1 = gradients[(i0 + 1) % len(gradients)]
    fade = f * f * f * (f * (f * 6 - 15) + 10)
    return (1 - fade) * g0 * f + fade * g1 * (f - 1)


# RMS of _perlin_1d with gradients uniform in [-1, 1] (measured: 0.141-0.143 over 2e6 samples).
_PERLIN_RMS = 0.142


def noise_profile(times: np.ndarray, frequency_hz: float, amplitudes: np.ndarray,
                  rng: np.random.Generator, n_sines: int = 3, perlin_weight: float = 0.5) -> np.ndarray:
    """Smooth band-limited noise, one column per entry of ``amplitudes`` -> (N, C).

    Each channel: ``n_sines`` sinusoids at frequencies log-uniform in
    [0.5, 2] x ``frequency_hz`` with random phases and weights, plus a Perlin component at
    ``frequency_hz``; normalised so the expected RMS is ``amplitude / sqrt(2)``.
    """
    t = np.asarray(times, dtype=np.float64)
    amps = np.asarray(amplitudes, dtype=np.float64)
    out = np.zeros((len(t), len(amps)))
    for c, a in enumerate(amps):
        freqs = frequency_hz * np.exp(rng.uniform(np.log(0.5), np.log(2.0), n_sines))
        freqs[0] = frequency_hz * rng.uniform(0.9, 1.1)  # one dominant component near f
        w = rng.uniform(0.4, 1.0, n_sines)
        w[0] = 1.0
        phases = rng.uniform(0, 2 * np.pi, n_sines)
        sines = (w[None, :] * np.sin(2 * np.pi * freqs[None, :] * t[:, None] + phases[None, :])).sum(1)
        sines_rms = np.sqrt((w ** 2).sum() / 2.0)
        grads = rng.uniform(-1.0, 1.0, 4096)
        perlin = _perlin_1d(t * frequency_hz + rng.uniform(0, 4096), grads) / _PERLIN_RMS
        # independent parts: RMS^2 adds; blend to unit RMS, then scale to a / sqrt(2)
        sig = (np.sqrt(1 - perlin_weight ** 2) * sines / sines_rms + perlin_weight * perlin)
        out[:, c] = sig * (a / np.sqrt(2.0))
    return out


# --------------------------------------------------------------------------- trajectory

def camera_trajectory(recipe: SceneRecipe, route: np.ndarray, *, start_m: float = 0.0,
                      times: np.ndarray | None = None) -> CameraTrack:
    """Camera poses of ``recipe`` walking ``route`` ((K, 2) waypoints), from ``start_m`` m
    along it. Deterministic per ``recipe.seed``.

    ``times`` : optional (M,) instants in seconds at which to evaluate the poses (default
    the frame times ``arange(n_frames) / fps``). Every component is an analytic function of
    time and the random draws do not depend on the instants, so any instant gets the pose
    the same camera has then (a rolling shutter's row times, :mod:`.rolling_shutter`). Pass
    them ascending: the heading is unwrapped along the sequence (a pose is unchanged by the
    branch, its last bits are not).
    """
    cam = recipe.camera
    route = np.asarray(route, dtype=np.float64).reshape(-1, 2)
    if times is None:
        n = int(recipe.n_frames)
        times = np.arange(n, dtype=np.float64) / float(recipe.fps)
    else:
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(times)):
            raise ValueError("camera times must be finite")
        n = len(times)
    rng = np.random.default_rng([int(recipe.seed), _RNG_STREAM])

    # --- intentional motion
    s = start_m + cam.walk_speed_mps * times
    pos2 = _smoothed_route(route, s, CORNER_RADIUS_M)
    ahead = _smoothed_route(route, s + max(cam.look_ahead_m, 0.5), CORNER_RADIUS_M)
    d = ahead - pos2
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    pan_phase, tilt_phase, bob_phase = rng.uniform(0, 2 * np.pi, 3)
    pan_amp = np.deg2rad(cam.pan_amplitude_deg)
    yaw = heading + pan_amp * np.sin(2 * np.pi * times / cam.pan_period_s + pan_phase)
    pitch = (-np.deg2rad(TILT_DOWN_DEG)
             + TILT_SWING_FRACTION * pan_amp * np.sin(2 * np.pi * times / (1.37 * cam.pan_period_s) + tilt_phase))
    step_hz = cam.walk_speed_mps / STEP_LENGTH_M
    bob_z = BOB_VERTICAL_M * np.sin(2 * np.pi * step_hz * times + bob_phase)
    sway = BOB_LATERAL_M * np.sin(np.pi * step_hz * times + bob_phase)
    lateral = np.column_stack([np.sin(heading), -np.cos(heading)])  # walking direction's right
    eye = np.column_stack([pos2 + sway[:, None] * lateral, cam.eye_height_m + bob_z])
    smooth = np.stack([heading_pose(eye[i], yaw[i], pitch[i]) for i in range(n)]) if n else np.zeros((0, 4, 4))

    # --- shake (noise profile in the camera frame)
    rot_amp = np.deg2rad(cam.shake_rotation_deg)
    ypr = noise_profile(times, cam.shake_frequency_hz, [rot_amp] * 3, rng)
    trans = noise_profile(times, cam.shake_frequency_hz, [cam.shake_translation_m] * 3, rng)
    poses = smooth @ local_offset(ypr, trans) if n else smooth.copy()

    K = intrinsics(recipe.width, recipe.height, cam.fov_y_deg)
    return CameraTrack(poses=poses, smooth_poses=smooth, K=K, times=times, width=int(recipe.width),
                       height=int(recipe.height), fps=float(recipe.fps),
                       shake_rotation_deg=np.rad2deg(ypr), shake_translation_m=trans)


def relative_rotation_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) of the rotation between poses ``a`` and ``b`` ((N, 4, 4) each)."""
    R = np.swapaxes(a[:, :3, :3], 1, 2) @ b[:, :3, :3]
    c = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    return np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0)))
