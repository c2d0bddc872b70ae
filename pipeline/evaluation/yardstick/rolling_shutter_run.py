"""The rolling-shutter yardstick run: our rolling-shutter-aware method beside the others.

:func:`stabilize_rolling_shutter` is the whole method offline on one video: the default
estimator's global pair motions (or a given track), per-pair row-band motions from tracks
started where those put the corners (:mod:`pipeline.estimation.rolling_shutter`), the
clip's readout and camera path at sub-frame times, the whole-clip plan
(:func:`pipeline.stabilizer.plan.plan_stabilization`) and the per-row corrections that
rectify each row to its frame's mid-exposure instant (:mod:`pipeline.stabilizer.rs_warp`).

:func:`run_rolling_shutter_yardstick` renders each scene with the rolling-shutter camera
(:mod:`pipeline.evaluation.yardstick.rolling_shutter`) at each readout and condition and
measures the input, ``learned`` (the streaming pass with one similarity a frame), the
default (:data:`STREAMING_METHOD`: the streaming pass with ``--rolling-shutter auto``), the
offline method (:data:`RS_METHOD`) and vid.stab: wobble and shake (px), and the estimated
readouts (ms).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.core import geometry, video_io
from pipeline.core.atomic import atomic_write_json
from pipeline.estimation import rolling_shutter as rs
from pipeline.estimation.network_input import declutter
from pipeline.estimation.protocol import MotionTrack
from pipeline.estimation.refine import find_corners
from pipeline.evaluation import baselines
from pipeline.evaluation.yardstick import rolling_shutter as bed
from pipeline.evaluation.yardstick.conditions import CONDITIONS, canonical, exposure_offsets
from pipeline.evaluation.yardstick.measures import VIDSTAB_OPTIONS, residual_measures
from pipeline.evaluation.yardstick.registration import gray_frames, register_outputs, valid_mask
from pipeline.evaluation.yardstick.rendering import fit_scene, pick_scenes, render_intended
from pipeline.evaluation.yardstick.run import INPUT, VIDSTAB, clean_json, write_input
from pipeline.evaluation.yardstick.trajectory import DEFAULT_FPS, DEFAULT_FRAMES, DEFAULT_SIZE, MotionSpec
from pipeline.stabilizer import rs_warp
from pipeline.stabilizer.options import MIN_CROP_RATIO
from pipeline.stabilizer.plan import StabilizationPlan, plan_stabilization

#: Our rolling-shutter-aware method's name in the tables (offline, :func:`stabilize_rolling_shutter`).
RS_METHOD = "learned+rs"
#: The stabilizer as a user runs it: the streaming pass with ``--rolling-shutter auto``
#: (:mod:`pipeline.stabilizer.shutter`). ``learned`` is the same pass with it off: one
#: similarity a frame.
STREAMING_METHOD = "default"
DEFAULT_METHODS = (INPUT, "learned", STREAMING_METHOD, RS_METHOD, VIDSTAB)
#: Longer side of the tracking images (the default estimator's).
TRACK_SIDE = 480


@dataclass
class RollingShutterResult:
    """What :func:`stabilize_rolling_shutter` decided.

    Attributes
    ----------
    track : the pair motions the plan follows: between mid-exposure instants
        (:func:`pipeline.estimation.rolling_shutter.mid_exposure_track` of the default
        estimator's global motions).
    plan : the whole-clip plan of ``track``.
    readout : the estimate (:class:`pipeline.estimation.rolling_shutter.ReadoutEstimate`).
    matrices : (N, R, 2, 3) per-row input -> output maps at input ``rows`` (R,).
    width, height : the video's frame size.
    """

    track: MotionTrack
    plan: StabilizationPlan
    readout: rs.ReadoutEstimate
    matrices: np.ndarray
    rows: np.ndarray
    width: int
    height: int

    def backward(self, i: int, q: np.ndarray) -> np.ndarray:
        """Input pixels that output pixels ``q`` (G, 2) of frame ``i`` sample."""
        return rs_warp.backward_points(q, self.matrices[i], self.rows)

    def readout_ms(self, fps: float) -> float:
        return 1000.0 * self.readout.readout / fps


def tracking_images(video: Path, *, max_side: int = TRACK_SIDE) -> tuple[list[np.ndarray], tuple[int, int]]:
    """Grayscale tracking images of every frame (longer side at most ``max_side``) and the video's (W, H)."""
    images, size = [], None
    for frame in video_io.iter_frames(video):
        h, w = frame.shape[:2]
        size = (w, h)
        gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if max(h, w) > max_side:
            k = max_side / max(h, w)
            gray = cv2.resize(gray, (max(2, round(w * k)), max(2, round(h * k))), interpolation=cv2.INTER_AREA)
        images.append(gray)
    return images, size or (0, 0)


def clip_band_motions(images: Sequence[np.ndarray], track: MotionTrack, *,
                      n_bands: int = rs.BAND_COUNT) -> list[rs.BandMotions | None]:
    """Band motions of every pair (:func:`pipeline.estimation.rolling_shutter.pair_band_motions`
    on the frame and its decluttered copy), tracked from the track's global motions
    (None: a failed pair)."""
    clear = [declutter(g) for g in images]
    corners = [(find_corners(g), find_corners(c)) for g, c in zip(images, clear)]
    bands: list[rs.BandMotions | None] = []
    for i in range(len(images) - 1):
        if not track.ok[i]:
            bands.append(None)
            continue
        bands.append(rs.pair_band_motions(images[i], images[i + 1], corners[i][0], track.params[i], n_bands=n_bands,
                                          decluttered=(clear[i], clear[i + 1], corners[i][1])))
    return bands


def stabilize_rolling_shutter(video: Path, *, track: MotionTrack | None = None, weights=None,
                              output: Path | None = None, n_rows: int = 16, crop="auto") -> RollingShutterResult:
    """The rolling-shutter-aware stabilizer, offline, on one video.

    Parameters
    ----------
    video : input video.
    track : its global pair motions (default: the ``learned`` estimator's, computed here).
    weights : checkpoint folder of the learned estimator.
    output : write the stabilized video there (BGR frames warped by
        :func:`pipeline.stabilizer.rs_warp.warp_frame_rolling`), optional.
    n_rows : sample rows of the per-row corrections.
    crop : the plan's crop (``"auto"`` or a ratio).
    """
    images, (width, height) = tracking_images(video)
    if track is None:
        from pipeline.estimation.factory import make_estimator
        from pipeline.estimation.protocol import estimate_motion

        track = estimate_motion(iter(video_io.iter_frames(video)), make_estimator("learned", weights=weights))
    bands = clip_band_motions(images, track)
    estimate = rs.estimate_readout(bands)
    track = rs.mid_exposure_track(estimate.path, track, bands)
    plan = plan_stabilization(track, crop=crop)
    matrices, rows = rs_warp.plan_corrections(estimate.path, plan.delta, plan.crop, width, height, n_rows=n_rows)
    if any(rs_warp.border_rows(m, rows, width, height) for m in matrices):
        # the plan's window holds the frames' corrections, not the rows' rectification on
        # top: plan again with a window that much smaller on each side
        margin = rs_warp.rectification_margin(estimate.path, len(matrices), width, height, n_rows=n_rows)
        tighter = max(MIN_CROP_RATIO, plan.crop - 2.0 * margin / min(width, height))
        plan = plan_stabilization(track, crop=tighter)
        matrices, rows = rs_warp.plan_corrections(estimate.path, plan.delta, plan.crop, width, height, n_rows=n_rows)
    result = RollingShutterResult(track, plan, estimate, matrices, rows, width, height)
    if output is not None:
        info = video_io.probe_video(video)
        with video_io.VideoWriter(output, fps=info.fps or DEFAULT_FPS, width=width, height=height) as writer:
            for i, frame in enumerate(video_io.iter_frames(video)):
                writer.write(rs_warp.warp_frame_rolling(frame, matrices[i], rows))
    return result


def _vidstab_measures(video: Path, work: Path, traj, clean: np.ndarray, references: np.ndarray) -> dict:
    """vid.stab detected on ``video``, replayed on the clean frames, registered per frame and per band."""
    w, h, n = traj.width, traj.height, traj.n_frames
    opts = VIDSTAB_OPTIONS
    trf = baselines.vidstab_detect(video, work / "vidstab.trf", shakiness=opts["shakiness"], accuracy=opts["accuracy"])
    replay = {"fps": traj.fps, "smoothing": opts["smoothing"], "optzoom": opts["optzoom"]}
    outputs = baselines.vidstab_transform_frames(trf, gray_frames(clean), crop="black", **replay)
    border = baselines.vidstab_border_mask(trf, n, w, h, **replay)
    valid = np.stack([cv2.erode((~b).astype(np.uint8) * 255, np.ones((5, 5), np.uint8)) for b in border])
    return registered_measures(references, outputs, valid, w, h)


def registered_measures(references: np.ndarray, outputs: np.ndarray, valid: np.ndarray | None,
                        width: int, height: int) -> dict:
    """Shake and wobble of output frames registered to their intended views (per frame, then per band)."""
    maps = register_outputs(references, outputs, valid)
    bands = np.stack([bed.register_bands(r, o, m, mask=None if valid is None else v)
                      for r, o, m, v in zip(references, outputs, maps,
                                            valid if valid is not None else [None] * len(outputs))])
    out = residual_measures(maps, width, height)
    out["wobble_px"] = bed.wobble_px(bands)
    return out


def _measure_all(methods: Sequence[str], video: Path, work: Path, traj, clean: np.ndarray, references: np.ndarray,
                 *, weights, check: bool, offsets=(0.0,)) -> dict[str, dict]:
    """{method: measures} of one degraded input, against what its frames show (``offsets``:
    the sub-frame times a motion-blurred frame averages)."""
    from pipeline.stabilizer.driver import stabilize_video

    rows: dict[str, dict] = {}
    if INPUT in methods:
        rows[INPUT] = bed.analytic_measures(traj, lambda i, q: q, offsets)
    if STREAMING_METHOD in methods:
        result = stabilize_video(video, work / "default.mp4", motion_method="learned", weights=weights,
                                 rolling_shutter="auto")
        (work / "default.mp4").unlink(missing_ok=True)
        rows[STREAMING_METHOD] = bed.analytic_measures(traj, bed.run_backward(result), offsets)
        border = 0.0
        if result.row_corrections is not None:
            matrices, at_rows = result.row_corrections
            border = float(np.mean([rs_warp.border_rows(m, at_rows, traj.width, traj.height) for m in matrices]))
        rows[STREAMING_METHOD]["border"] = border
        rows[STREAMING_METHOD]["readout_ms"] = result.readout_ms
    need_learned = "learned" in methods or RS_METHOD in methods
    if need_learned:
        result = stabilize_video(video, work / "learned.mp4", motion_method="learned", weights=weights,
                                 rolling_shutter="off")
        (work / "learned.mp4").unlink(missing_ok=True)
        if "learned" in methods:
            rows["learned"] = bed.analytic_measures(traj, bed.similarity_backward(result.plan.matrices), offsets)
            if check:  # the registration agrees with the analytic measure on our own output
                m = geometry.homogeneous(result.plan.matrices)
                warped = np.stack([cv2.warpAffine(f, mi[:2], (traj.width, traj.height), flags=cv2.INTER_CUBIC,
                                                  borderMode=cv2.BORDER_REPLICATE)
                                   for f, mi in zip(gray_frames(clean), m)])
                masks = np.stack([valid_mask(mi, traj.width, traj.height) for mi in m])
                reg = registered_measures(references, warped, masks, traj.width, traj.height)
                rows["learned"]["registered_wobble_px"] = reg["wobble_px"]
                rows["learned"]["registered_shake_px"] = reg["shake_px"]
        if RS_METHOD in methods:
            ours = stabilize_rolling_shutter(video, track=result.track, weights=weights)
            rows[RS_METHOD] = bed.analytic_measures(traj, ours.backward, offsets)
            rows[RS_METHOD]["readout_ms"] = ours.readout_ms(traj.fps)
            rows[RS_METHOD]["border"] = float(np.mean([rs_warp.border_rows(m, ours.rows, traj.width, traj.height)
                                                       for m in ours.matrices]))
    if VIDSTAB in methods:
        if len(offsets) > 1:  # blurred frames: its exact maps (registering ghosted bands reads 0.07 px of wobble)
            backward = bed.vidstab_backward(video, work, traj.n_frames, traj.width, traj.height, fps=traj.fps)
            rows[VIDSTAB] = bed.analytic_measures(traj, backward, offsets)
        else:
            rows[VIDSTAB] = _vidstab_measures(video, work, traj, clean, references)
    return rows


def _cell(value, digits: int = 2) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def format_rolling_tables(rows: list[dict], readouts_ms: Sequence[float], conditions: Sequence[str],
                          methods: Sequence[str]) -> str:
    """One Markdown table per readout (wobble / shake px, mean over scenes), and the readout estimates."""
    def mean(method, readout, condition, key):
        v = [r[key] for r in rows if r["method"] == method and r["readout_ms"] == readout
             and r["condition"] == condition and r.get(key) is not None]
        return float(np.mean(v)) if v else None

    head = "| method | " + " | ".join(conditions) + " |\n|---|" + "---|" * len(conditions)
    parts = []
    for readout in readouts_ms:
        lines = [f"**Readout {readout:g} ms: wobble px / shake px**\n", head]
        for method in methods:
            cells = [f"{_cell(mean(method, readout, c, 'wobble_px'))} / {_cell(mean(method, readout, c, 'shake_px'))}"
                     for c in conditions]
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
        parts.append("\n".join(lines))
    for method in (STREAMING_METHOD, RS_METHOD):
        if method not in methods:
            continue
        for title, key, digits in (("Estimated readout, ms", "est_readout_ms", 1),
                                   ("Border (fraction of frames showing one)", "border", 2)):
            lines = [f"**{title} ({method})**\n", "| true readout, ms | " + " | ".join(conditions) + " |",
                     "|---|" + "---|" * len(conditions)]
            for readout in readouts_ms:
                lines.append(f"| {readout:g} | " + " | ".join(_cell(mean(method, readout, c, key), digits)
                                                            for c in conditions) + " |")
            parts.append("\n".join(lines))
    return "\n\n".join(parts)


def run_rolling_shutter_yardstick(*, readouts_ms: Sequence[float] = (0, 15, 30),
                                  conditions: Sequence[str] = CONDITIONS, methods: Sequence[str] = DEFAULT_METHODS,
                                  n_scenes: int = 1, seed: int = 0, width: int = DEFAULT_SIZE[0],
                                  height: int = DEFAULT_SIZE[1], n_frames: int = DEFAULT_FRAMES,
                                  fps: float = DEFAULT_FPS, spec: MotionSpec | None = None,
                                  vibration: bed.VibrationSpec | None = None, weights=None,
                                  check: bool = False, markdown: bool = True, json_path=None) -> dict:
    """Render, stabilize and measure every (scene, readout, condition); print the tables.

    Parameters
    ----------
    readouts_ms : rolling-shutter readouts (0: a global shutter).
    conditions : yardstick conditions (:data:`pipeline.evaluation.yardstick.conditions.CONDITIONS`).
    methods : of :data:`DEFAULT_METHODS` (vid.stab is skipped without FFmpeg's vid.stab).
    n_scenes, seed : scenes (:func:`pipeline.evaluation.yardstick.rendering.pick_scenes`) and
        the seed of the shake, the vibration and the weather.
    check : also register ``learned``'s output (clean frames) like vid.stab's and report its
        wobble and shake beside the analytic ones.
    json_path : also write the rows and the tables there (strict JSON, atomically).

    Returns
    -------
    ``{"rows": [...], "tables": str}``; a row per (scene, readout, condition, method).
    """
    methods = [VIDSTAB if m == "vidstab" else m for m in methods]
    if VIDSTAB in methods and not baselines.has_vidstab():
        print("ffmpeg with vid.stab not found: skipping it", file=sys.stderr)
        methods.remove(VIDSTAB)
    conditions = list(dict.fromkeys(canonical(c) for c in conditions))
    base = bed.make_rolling_trajectory(width, height, n_frames, fps=fps, spec=spec, vibration=vibration, seed=seed)
    scenes = pick_scenes(base, n=n_scenes, seed=seed)
    rows: list[dict] = []
    work_root = Path(tempfile.mkdtemp(prefix="synthstab-rolling-"))
    try:
        for si, scene in enumerate(scenes):
            for readout in readouts_ms:
                traj = bed.make_rolling_trajectory(width, height, n_frames, fps=fps, spec=spec, vibration=vibration,
                                                   seed=seed * 1000 + si, readout_s=readout / 1000.0)
                scene = fit_scene(scene, traj)
                clean = bed.render_rolling_clean(scene, traj)
                references = render_intended(scene, traj)
                for condition in conditions:
                    print(f"rolling shutter: {scene.key} / {readout:g} ms / {condition}", file=sys.stderr)
                    frames = bed.render_rolling_condition(scene, traj, condition, seed=seed * 1000 + si, clean=clean)
                    work = work_root / f"{scene.key}-{readout:g}-{condition}"
                    work.mkdir(parents=True, exist_ok=True)
                    video = write_input(frames, work / "input.mp4", fps=fps)
                    measured = _measure_all(methods, video, work, traj, clean, references, weights=weights,
                                            check=check and condition == "normal",
                                            offsets=exposure_offsets(condition))  # a night frame: its exposure's mean
                    for method, m in measured.items():
                        est = m.pop("readout_ms", None)
                        rows.append({"scene": scene.key, "readout_ms": readout, "condition": condition,
                                     "method": method, **m, "est_readout_ms": est})
                        print(f"  {method}: wobble {_cell(m.get('wobble_px'))} px, shake {_cell(m.get('shake_px'))} px"
                              + (f", readout {est:.1f} ms" if est is not None else "")
                              + (f", registered wobble {_cell(m['registered_wobble_px'])} px"
                                 if "registered_wobble_px" in m else ""), file=sys.stderr)
                    shutil.rmtree(work, ignore_errors=True)
    finally:
        shutil.rmtree(work_root, ignore_errors=True)
    tables = format_rolling_tables(rows, readouts_ms, conditions, methods)
    print(tables if markdown else tables.replace("**", ""))
    results = {"config": {"readouts_ms": list(readouts_ms), "conditions": conditions, "methods": methods,
                          "scenes": [s.key for s in scenes], "seed": seed, "width": width, "height": height,
                          "frames": n_frames, "fps": fps, "motion": vars(spec or MotionSpec()),
                          "vibration": vars(vibration or bed.VibrationSpec())},
               "rows": rows, "tables": tables}
    if json_path:
        atomic_write_json(json_path, clean_json(results))
    return results
