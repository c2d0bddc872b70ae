"""Rerun recordings (``.rrd``) of one stabilization: trajectories and before/after frames.

One recording per stabilized video, on a single sequence timeline ``frame``:

- ``trajectory/<p>/<layer>`` for ``p`` in ``tx, ty, theta, log_s`` (the additive camera
  path of :mod:`pipeline.core.motion`: ``tx, ty`` in units of the shorter side, ``theta`` in
  radians) and ``layer`` in ``raw`` (the summed pair motions), ``upper`` / ``lower`` (the
  signal envelopes), ``average`` (their mean) and ``smooth`` (the followed path) -- scalars,
  one row per frame. The envelope layers are the plan's own (only the paper's
  ``envelope_savgol`` makes them); nothing is recomputed.
- ``video/input`` and ``video/output``: JPEG-encoded, downscaled frames (one row per
  recorded frame).
- ``info``: a static Markdown note (method, smoothing, crop, ...).

Open one with ``.venv/bin/rerun file.rrd`` (the viewer binary ships with ``rerun-sdk``).
Files are written atomically (temp file + rename). Pure: no Dagster.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterable, Mapping
from pathlib import Path

import cv2
import numpy as np

from pipeline.core.atomic import atomic_path

TIMELINE = "frame"
PARAMS = ("tx", "ty", "theta", "log_s")
LAYERS = ("raw", "upper", "lower", "average", "smooth")
# Viewer colours per layer (RGB): raw dark, envelopes light, average and smooth strong.
_COLOURS = {"raw": (90, 90, 90), "upper": (120, 170, 230), "lower": (230, 160, 110), "average": (150, 100, 200),
            "smooth": (20, 150, 60)}


def _small_jpeg(frame_bgr: np.ndarray, width: int, quality: int) -> bytes:
    size = _jpeg_size(frame_bgr, width)
    if size[0] != frame_bgr.shape[1]:  # only ever shrink: the recording is for looking, not for measuring
        frame_bgr = cv2.resize(frame_bgr, size, interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", frame_bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding of a recording frame failed")
    return buf.tobytes()


def _blueprint(params: Iterable[str]):
    """Default viewer layout: input | output on top, one time-series panel per parameter."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(rrb.Spatial2DView(origin="/video/input", name="input"),
                           rrb.Spatial2DView(origin="/video/output", name="output")),
            rrb.Grid(*[rrb.TimeSeriesView(origin=f"/trajectory/{p}", name=p) for p in params]),
            row_shares=[1, 1]),
        collapse_panels=True)


def write_recording(path: str | os.PathLike, layers: Mapping[str, np.ndarray], *,
                    input_frames: Iterable[np.ndarray] | None = None,
                    output_frames: Iterable[np.ndarray] | None = None, width: int = 320, jpeg_quality: int = 60,
                    frame_step: int = 1, info: Mapping[str, object] | None = None,
                    filled_masks: Iterable[np.ndarray] | None = None,
                    application_id: str = "synthstab") -> dict[str, int]:
    """Write a recording of trajectory ``layers`` and frame streams to ``path``, atomically.

    Parameters
    ----------
    path : path of the ``.rrd`` file (its folder must exist).
    layers : mapping of layer name (a subset of :data:`LAYERS`) to an ``(N, 4)`` array;
        other keys are ignored.
    input_frames, output_frames : iterables of BGR uint8 frames, optional; frame ``i`` is
        logged at ``frame = i`` (only every ``frame_step``-th, at most N of them).
    width : frames wider than this are downscaled to it (aspect kept).
    jpeg_quality : 1..100.
    frame_step : log every n-th frame (>= 1), to keep long clips small.
    info : shown as a static Markdown note at ``info``.
    filled_masks : full-frame mode: per frame, an (h, w) uint8 weight (255 = filled from
        neighbours) at any size; drawn over the output frames as ``video/output/filled``.

    Returns
    -------
    dict of entity path to number of rows written.
    """
    import rerun as rr

    if frame_step < 1:
        raise ValueError(f"frame_step must be >= 1, got {frame_step}")
    series = {k: np.asarray(v, dtype=np.float64) for k, v in layers.items() if k in LAYERS}
    if "raw" not in series:
        raise ValueError("a recording needs at least the 'raw' trajectory layer")
    n = len(series["raw"])
    counts: dict[str, int] = {}
    # A fresh recording id per file: the default id is shared by the whole process.
    rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4(), send_properties=False)
    with atomic_path(path, mkdir=False) as tmp:
        try:
            rec.save(tmp, default_blueprint=_blueprint(PARAMS))
            if info:
                note = "\n".join(f"- **{k}**: {v}" for k, v in info.items())
                rec.log("info", rr.TextDocument(note, media_type="text/markdown"), static=True)
            frames_index = [rr.TimeColumn(TIMELINE, sequence=np.arange(n))]
            sizes: dict[int, tuple[int, int]] = {}  # output frame -> its logged (width, height)
            for p_i, p in enumerate(PARAMS):
                for layer in LAYERS:
                    if layer not in series:
                        continue
                    entity = f"trajectory/{p}/{layer}"
                    rec.log(entity, rr.SeriesLines(colors=[_COLOURS[layer]], names=[layer],
                                                   widths=[2.0 if layer in ("raw", "smooth") else 1.0]), static=True)
                    rec.send_columns(entity, indexes=frames_index,
                                     columns=rr.Scalars.columns(scalars=series[layer][:, p_i]))
                    counts[entity] = n
            for entity, frames in (("video/input", input_frames), ("video/output", output_frames)):
                if frames is None:
                    continue
                counts[entity] = 0
                for i, frame in enumerate(frames):
                    if i >= n:
                        break
                    if i % frame_step:
                        continue
                    rec.set_time(TIMELINE, sequence=i)
                    jpeg = _small_jpeg(frame, width, jpeg_quality)
                    rec.log(entity, rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))
                    counts[entity] += 1
                    if entity == "video/output":
                        sizes[i] = _jpeg_size(frame, width)
            if filled_masks is not None:
                _log_masks(rec, filled_masks, sizes, n, frame_step, counts)
            rec.flush()
        finally:
            rec.disconnect()  # closes and finalizes the file (footer) before the rename
    return counts


def _jpeg_size(frame: np.ndarray, width: int) -> tuple[int, int]:
    """(width, height) a frame is logged at: at most ``width`` wide, aspect kept."""
    h, w = frame.shape[:2]
    return (width, max(2, round(h * width / w))) if w > width else (w, h)


def _log_masks(rec, masks: Iterable[np.ndarray], sizes: dict[int, tuple[int, int]], n: int, frame_step: int,
               counts: dict[str, int]) -> None:
    """The filled pixels as a segmentation layer over the output frames (class 1: filled)."""
    import rerun as rr

    entity = "video/output/filled"
    rec.log(entity, rr.AnnotationContext([(1, "filled from neighbours", (255, 0, 255))]), static=True)
    counts[entity] = 0
    for i, mask in enumerate(masks):
        if i >= n:
            break
        if i % frame_step or mask is None:
            continue
        size = sizes.get(i, (mask.shape[1], mask.shape[0]))
        classes = (cv2.resize(mask, size, interpolation=cv2.INTER_LINEAR) > 127).astype(np.uint8)
        rec.set_time(TIMELINE, sequence=i)
        rec.log(entity, rr.SegmentationImage(classes, opacity=0.35))
        counts[entity] += 1


def record_stabilization(path: str | os.PathLike, result, input_video: str | os.PathLike,
                         output_video: str | os.PathLike | None, *, width: int = 320, jpeg_quality: int = 60,
                         frame_step: int = 1, info: Mapping[str, object] | None = None) -> dict[str, int]:
    """Recording of one :class:`pipeline.stabilizer.StabilizationResult` (see module doc).

    The plan describes itself: its raw and smooth paths, the smoother's own intermediate
    signals (the paper's envelopes, when it used them) and its name are recorded as they are.

    Parameters
    ----------
    path : the ``.rrd`` to write.
    result : what :func:`pipeline.stabilizer.stabilize_video` returned.
    input_video, output_video : the shaky input and the stabilized output (``None``: no
        output frames).
    width, jpeg_quality, frame_step, info : as :func:`write_recording`.

    Returns
    -------
    dict of entity path to number of rows written.
    """
    from pipeline.core import video_io

    plan = result.plan
    layers = {"raw": plan.raw_path, "smooth": plan.smooth_path,
              **{k: v for k, v in plan.layers.items() if k in LAYERS}}
    n = len(plan.raw_path)
    note = {"input": Path(input_video).name, "estimator": result.estimator, "smoothing": plan.smoothing,
            **{f"smoothing {k}": v for k, v in plan.smoothing_options.items()},
            "crop": round(float(plan.crop), 4), "frames": n, "shot cuts": int(np.sum(plan.cuts)), **(info or {})}
    masks = None
    if getattr(result, "fill", "none") != "none":
        note["fill"] = f"{result.fill} ({100 * np.mean([f.filled for f in result.fill_stats]):.1f} % filled)"
        masks = [f.mask for f in result.fill_stats]
    return write_recording(
        path, layers, input_frames=video_io.iter_frames(input_video, max_frames=n),
        output_frames=video_io.iter_frames(output_video, max_frames=n) if output_video else None,
        width=width, jpeg_quality=jpeg_quality, frame_step=frame_step, info=note, filled_masks=masks)


def read_recording(path: str | os.PathLike) -> dict[str, int]:
    """Entity path (no leading ``/``) -> number of rows on the ``frame`` timeline.

    Static rows (styles, the info note) are not counted; entities with only static data
    map to 0. Uses rerun's chunk reader (``rerun.chunk.RrdReader``), first recording store.
    """
    import rerun as rr

    counts: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        entity = chunk.entity_path.lstrip("/")
        counts.setdefault(entity, 0)
        if not chunk.is_static and TIMELINE in chunk.timeline_names:
            counts[entity] += chunk.num_rows
    return counts


def read_scalars(path: str | os.PathLike, entity: str) -> np.ndarray:
    """The scalar series of ``entity`` ordered by frame, shape (rows,)."""
    import rerun as rr

    frames, values = [], []
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path.lstrip("/") != entity.lstrip("/") or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        column = next(name for name in batch.schema.names if name.endswith("Scalars:scalars"))
        frames += batch.column(TIMELINE).to_pylist()
        values += [v[0] for v in batch.column(column).to_pylist()]
    order = np.argsort(frames, kind="stable")
    return np.asarray(values, dtype=np.float64)[order]
