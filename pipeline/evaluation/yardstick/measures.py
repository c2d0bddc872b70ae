"""What the yardstick measures of a method's maps, and how it gets them from each method.

- :func:`residual_measures`: shake (px), roll (deg) and zoom of the maps ``T_i`` (intended
  view -> output frame i);
- :func:`border_from_matrices`: which output frames show a border;
- :func:`measure_ours`: our stabilizer, exactly from ``plan.matrices`` (and optionally
  registered, to check the registration and the encoded output);
- :func:`measure_vidstab`: vid.stab, whose transforms are replayed on clean frames and
  registered (:mod:`pipeline.evaluation.yardstick.registration`).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.core import geometry, motion, video_io
from pipeline.evaluation import baselines
from pipeline.evaluation.yardstick.registration import gray_frames, register_outputs, valid_mask
from pipeline.evaluation.yardstick.trajectory import Trajectory

#: Moving-average window (frames) of the high-pass that separates shake from intended motion.
HP_WINDOW = 15
#: A pixel is border when its centre maps more than this outside the input frame (px).
BORDER_TOLERANCE_PX = 0.5
#: vid.stab options (those of :func:`pipeline.evaluation.baselines.run_vidstab`).
VIDSTAB_OPTIONS = {"shakiness": 5, "accuracy": 15, "smoothing": 30, "optzoom": 1}


def residual_measures(view_to_output: np.ndarray, width: int, height: int, *, window: int = HP_WINDOW) -> dict:
    """Shake (px), roll (deg), zoom of maps ``T_i``: intended view -> output frame i.

    Maps are (N, 2, 3) or (N, 3, 3); each is taken as its closest similarity (as
    :func:`pipeline.core.motion.matrix_to_params`). Frames whose map is NaN (a failed
    registration) are left out and counted in ``failed``.
    """
    t = geometry.homogeneous(view_to_output)[:, :2, :]
    ok = np.isfinite(t).all(axis=(1, 2))
    params = motion.matrix_to_params(t[ok], width, height)
    sim = motion.params_to_matrix(params, width, height)
    if len(sim) < 2:
        return {"shake_px": None, "roll_deg": None, "zoom": None, "failed": int((~ok).sum())}
    q = geometry.frame_corners(width, height)
    disp = np.einsum("nij,kj->nki", sim[:, :, :2], q) + sim[:, None, :, 2] - q[None]  # (N, 4, 2)
    hp = geometry.high_pass(disp, window)
    roll = geometry.high_pass(np.rad2deg(params[:, 2]), window)
    return {"shake_px": float(np.sqrt(np.mean(np.sum(hp ** 2, axis=-1)))),
            "roll_deg": float(np.sqrt(np.mean(roll ** 2))),
            "zoom": float(np.mean(params[:, 3])), "failed": int((~ok).sum())}


def border_from_matrices(input_to_output: np.ndarray, width: int, height: int, *,
                         tolerance: float = BORDER_TOLERANCE_PX) -> np.ndarray:
    """(N,) bool: output frames of which some pixel maps outside the input (more than ``tolerance``)."""
    inv = np.linalg.inv(geometry.homogeneous(input_to_output))
    q = geometry.frame_corners(width, height)
    src = np.einsum("nij,kj->nki", inv[:, :2, :2], q) + inv[:, None, :2, 2]
    lo, hi = -tolerance, np.array([width - 1.0, height - 1.0]) + tolerance
    return ((src < lo) | (src > hi)).any(axis=(1, 2))


def measure_ours(method: str, degraded_video: Path, work: Path, traj: Trajectory, *, weights=None,
                 clean: np.ndarray | None = None, references: np.ndarray | None = None,
                 check_output: bool = False, keep_output: bool = False, lookahead="auto",
                 seen: np.ndarray | None = None) -> tuple[dict, dict]:
    """Stabilize ``degraded_video`` with estimator ``method``; (measures, extras).

    The measures come from ``plan.matrices`` (exact), against ``seen`` (N, 3, 3), what each
    motion-blurred input frame shows (:func:`~pipeline.evaluation.yardstick.conditions.seen_shake`;
    then ``mid_exposure_shake_px`` is the figure against ``traj.shake`` too); None: sharp
    frames, ``traj.shake``. With ``clean`` and ``references`` the
    clean frames warped by ``plan.matrices`` are also registered like vid.stab's outputs and
    compared with the analytic maps (``registration_check_px``). With ``check_output`` (for
    a clean input) the encoded output itself is decoded and registered
    (``output_check_px``): it proves that the driver's output is ``plan.matrices`` applied,
    the contract the exact measure rests on.
    """
    from pipeline.stabilizer.driver import stabilize_video

    out = work / f"{method}.mp4"
    result = stabilize_video(degraded_video, out, motion_method=method, weights=weights, lookahead=lookahead)
    w, h = traj.width, traj.height
    m = geometry.homogeneous(result.plan.matrices)
    measures = residual_measures(m @ (traj.shake if seen is None else seen), w, h)
    view_to_output = m @ traj.shake  # the clean frames' maps, which the checks below register
    extra = {"border": float(np.mean(border_from_matrices(m, w, h))), "crop": float(result.plan.crop),
             "crop_first": float(result.plan.crops[0] if result.plan.crops is not None else result.plan.crop),
             "failed_pairs": int(result.track.n_failed)}
    if seen is not None:  # a blurred input: the mid-exposure truth's figure too
        extra["mid_exposure_shake_px"] = residual_measures(view_to_output, w, h)["shake_px"]
    if references is not None:
        masks = np.stack([valid_mask(mi, w, h) for mi in m])
        if clean is not None:
            warped = np.stack([cv2.warpAffine(f, mi[:2], (w, h), flags=cv2.INTER_LINEAR,
                                              borderMode=cv2.BORDER_REPLICATE) for f, mi in zip(gray_frames(clean), m)])
            measured = register_outputs(references, warped, masks)
            extra["registration_check_px"] = _agreement(measured, view_to_output, w, h)
            extra["registered"] = residual_measures(measured, w, h)
        if check_output:
            decoded = gray_frames(np.stack(list(video_io.iter_frames(out, max_frames=len(m)))))
            if len(decoded) == len(m):
                extra["output_check_px"] = _agreement(register_outputs(references, decoded, masks),
                                                      view_to_output, w, h)
            else:
                extra["output_check_px"] = {"error": f"decoded {len(decoded)} of {len(m)} frames"}
    if not keep_output:
        out.unlink(missing_ok=True)
    return measures, extra


def _agreement(measured: np.ndarray, analytic: np.ndarray, width: int, height: int) -> dict:
    # RMS over the four corners per frame
    diff = np.sqrt(np.mean(geometry.corner_distances(measured, analytic, width, height) ** 2, axis=-1))
    ok = np.isfinite(diff)
    return {"rms": float(np.sqrt(np.mean(diff[ok] ** 2))) if ok.any() else None,
            "max": float(diff[ok].max()) if ok.any() else None, "failed": int((~ok).sum())}


def measure_vidstab(degraded_video: Path, work: Path, traj: Trajectory, clean: np.ndarray,
                    references: np.ndarray, *, keep_output: bool = False,
                    seen: np.ndarray | None = None) -> tuple[dict, dict]:
    """vid.stab on ``degraded_video``: detect there, replay on the clean frames, register.

    The clean frames show ``traj.shake``; the measures are of vid.stab's maps applied to
    ``seen`` (as :func:`measure_ours`): the registered maps times ``shake^-1 seen``.
    """
    w, h, n = traj.width, traj.height, traj.n_frames
    opts = VIDSTAB_OPTIONS
    trf = baselines.vidstab_detect(degraded_video, work / "vidstab.trf", shakiness=opts["shakiness"],
                                   accuracy=opts["accuracy"])
    replay = {"fps": traj.fps, "smoothing": opts["smoothing"], "optzoom": opts["optzoom"]}
    outputs = baselines.vidstab_transform_frames(trf, gray_frames(clean), crop="black", **replay)
    border = baselines.vidstab_border_mask(trf, n, w, h, **replay)
    valid = np.stack([cv2.erode((~b).astype(np.uint8) * 255, np.ones((5, 5), np.uint8)) for b in border])
    measured = register_outputs(references, outputs, valid)
    # vid.stab's input -> output map is T_i S_i^-1 (the clean frames show S_i = traj.shake)
    input_to_output = measured @ np.linalg.inv(traj.shake)
    measures = residual_measures(measured if seen is None else input_to_output @ seen, w, h)
    # its border by the same rule as ours (the table's number); the rim mask flags a superset
    # (conservative by under a pixel)
    ok = np.isfinite(measured).all(axis=(1, 2))
    analytic_border = border_from_matrices(input_to_output[ok], w, h)
    extra = {"border": float(analytic_border.mean()) if ok.any() else None,
             "border_mask": float(border.any(axis=(1, 2)).mean())}
    if seen is not None:
        extra["mid_exposure_shake_px"] = residual_measures(measured, w, h)["shake_px"]
    if keep_output:
        baselines.run_vidstab(degraded_video, work / "vid.stab.mp4", smoothing=opts["smoothing"],
                              optzoom=opts["optzoom"], shakiness=opts["shakiness"], accuracy=opts["accuracy"])
    return measures, extra
