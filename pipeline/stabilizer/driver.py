"""The stabilizer: motion -> trajectory -> smoothing -> corrections -> warp + crop, in one pass.

Each frame is decoded once, and the stages run side by side on separate threads, joined by
small bounded queues:

1. **read**: demux and decode (audio and subtitle packets kept for the writer): the planes
   and the estimator's image (the small grayscale frame);
2. **motion and plan**: the estimator's per-frame work (``prepare``: features, network
   image), the part of its per-pair work that needs no sequence state (``prepare_pair``:
   the default's flow and network), the appearance thumbnail that finds shot cuts, then the
   pair motion (``estimate``), fed to the :class:`~pipeline.stabilizer.rolling.RollingPlanner`,
   which decides each frame's correction once ``lookahead`` frames after it are known;
   frames wait here until then. One thread: a second Python-heavy stage thread cost more CPU
   in interpreter-lock hand-overs than it overlapped;
3. **warp**: the decided frames warped plane by plane as decoded
   (:func:`pipeline.stabilizer.warp.warp_planes`: no colour conversion, the input's levels
   and colour tags kept);
4. **encode** (this thread): x264 and the muxer, with the input's timestamps, pixel aspect
   ratio, audio, subtitles, title and chapters.

OpenCV, PyAV and x264 release the GIL in their C code, so the stages overlap on two cores.
Memory is bounded by the lookahead: the frames between decode and decision, plus a few
in each queue (``synthstab memory-benchmark``). With ``lookahead=None`` (the whole clip)
the plan is exactly the whole-clip plan of :func:`pipeline.stabilizer.plan.plan_stabilization`,
at the cost of holding every frame.

:func:`prepare_stabilization` checks everything that can be checked before any work (the
input opened once, the crop parsed, the output compared with the input) and returns a
:class:`StabilizationJob`; :func:`run_stabilization` runs it. :func:`stabilize_video` does
both. Live use: the input may be a stream (standard input, ``-``) and the output too;
then a short lookahead bounds the delay, x264 runs with ``zerolatency``, and every frame
goes out as soon as it is decided.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Callable

import numpy as np

from pipeline.core import geometry, motion, video_io
from pipeline.core.atomic import atomic_write_text
from pipeline.core.errors import SynthstabError, VideoError
from pipeline.core.prefetch import prefetch
from pipeline.core.threads import single_threaded_libraries
from pipeline.estimation.factory import DEFAULT_METHOD, make_estimator
from pipeline.estimation.protocol import MotionTrack, prepare_pair, take_revisions
from pipeline.stabilizer import fill, warp
from pipeline.stabilizer.cuts import pair_similarity, thumbnail
from pipeline.stabilizer.plan import (
    DEFAULT_MIN_CROP,
    DEFAULT_SMOOTHING,
    STABILIZE_ZOOM,
    StabilizationPlan,
    check_zoom_option,
    parse_crop,
    check_crop_ratio,
)
from pipeline.stabilizer.options import (
    BUFFER_MB,
    DEFAULT_LOOKAHEAD_S,
    DEFAULT_ROLLING_SHUTTER,
    LIVE_LOOKAHEAD_S,
    LIVE_TRIP_S,
)
from pipeline.stabilizer.rolling import RollingPlanner
from pipeline.stabilizer.shutter import ShutterCorrection, parse_readout
from pipeline.stabilizer.smoothing import SMOOTHERS

log = logging.getLogger(__name__)

#: Frames in flight between two stages.
QUEUE_DEPTH = 4

Progress = Callable[[str, int], Callable[[int], None]]


@dataclass
class StabilizationJob:
    """A checked request: the opened input, the output, the built estimator and the options.

    ``input_path`` / ``output_path`` are paths, or ``"-"`` for a stream (then
    ``input_stream`` / ``output_stream`` hold it). ``lookahead_s`` is the delay before a
    frame is decided (None: the whole clip). Close it (:meth:`close`) if it is not run.
    """

    input_path: Path | str
    output_path: Path | str
    info: video_io.VideoInfo
    estimator: Any
    smoothing: str = DEFAULT_SMOOTHING
    smoothing_options: dict = field(default_factory=dict)
    crop: str | float = "auto"
    min_crop: float = DEFAULT_MIN_CROP
    crf: int = 18
    stabilize_zoom: bool | str = STABILIZE_ZOOM
    lookahead_s: float | None = DEFAULT_LOOKAHEAD_S
    reader: video_io.VideoReader | None = None
    output_stream: BinaryIO | None = None
    live: bool = False
    auto_lookahead: bool = False  # "auto" on a file: the whole clip while it fits BUFFER_MB
    fill: str = "none"  # "neighbours" (-fast): full-frame output, the crop ratio is the fillable margin
    rolling_shutter: float | None = 0.0  # readout in seconds (0: off), None: estimated (stabilizer.shutter)

    @property
    def lookahead_frames(self) -> int | None:
        if self.lookahead_s is None or self.auto_lookahead:
            return None
        # live: the delay a viewer sees is the lookahead, so the frame's own trip comes out of it
        seconds = max(self.lookahead_s - LIVE_TRIP_S, 0.0) if self.live else self.lookahead_s
        return max(1, math.ceil(seconds * self.info.fps - 1e-9))

    @property
    def buffer_cap_frames(self) -> int | None:
        """With the automatic lookahead of a file: the frames the buffer may hold before the
        planner starts deciding (the longest lookahead that fits :data:`BUFFER_MB`, never less
        than :data:`DEFAULT_LOOKAHEAD_S`); None otherwise."""
        if not self.auto_lookahead:
            return None
        layout = self.reader.layout if self.reader is not None else None
        if layout is None:
            return None
        frame_bytes = int(np.prod(layout.shape)) * np.dtype(layout.dtype).itemsize
        fits = int(BUFFER_MB * 2 ** 20 // max(frame_bytes, 1))
        return max(fits, math.ceil(DEFAULT_LOOKAHEAD_S * self.info.fps - 1e-9), 2)


    def close(self) -> None:
        if self.reader is not None:
            self.reader.close()


@dataclass
class StabilizationResult:
    """What a run did: the motion track, the plan, timings in seconds, how frames were
    warped (``warp_path``: the plane layout, e.g. ``"yuv420p"``), the lookahead in frames
    (None: the whole clip), each frame's delay (``latency_s``: from its arrival at the
    decoder to its hand-over to the encoder) and the reader's and writer's notes
    (repaired timestamps, streams not kept)."""

    track: MotionTrack
    plan: StabilizationPlan
    info: video_io.VideoInfo
    estimator: str = ""  # the estimator's catalogue name
    timings: dict[str, float] = field(default_factory=dict)
    warp_path: str = "yuv420p"
    lookahead: int | None = None
    latency_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    notes: list[str] = field(default_factory=list)
    frames_written: int | None = None
    fill: str = "none"
    fill_stats: list = field(default_factory=list)  # one fill.FillStats per frame, full-frame mode
    readout_ms: float | None = None  # the rolling-shutter readout found (None: not estimated)
    wobble_px: float | None = None  # the wobble that readout would undo (tracking px; stabilizer.shutter)
    rolling_rows: bool = False  # whether frames were warped row by row (a rolling shutter corrected)
    row_corrections: tuple | None = None  # then ((N, K, 2, 3) input -> output maps, (K,) their input rows)
    deblocked: bool = False  # whether the motion was tracked on deblocked frames (a block codec's grid)

    @property
    def n_frames(self) -> int:
        return self.track.n_frames

    @property
    def output_crop(self) -> float:
        """The crop ratio the output shows: 1 in full-frame mode, else the plan's."""
        return 1.0 if self.fill != "none" else float(self.plan.crop)

    def summary(self) -> dict:
        fill_summary = {}
        if self.fill != "none":
            stats = self.fill_stats
            fill_summary = {"fill": self.fill, "fill_margin": round(self.plan.crop, 4),
                            "filled_fraction": round(float(np.mean([f.filled for f in stats])), 5) if stats else 0.0,
                            "interpolated_fraction": round(float(np.mean([f.interpolated for f in stats])), 6)
                            if stats else 0.0}
        return {"estimator": self.estimator, "smoothing": self.plan.smoothing, "frames": self.n_frames,
                "failed_pairs": self.track.n_failed, "cuts": int(self.plan.cuts.sum()),
                "crop": round(self.output_crop, 4), **fill_summary, "zoom_stabilized": self.plan.zoom_stabilized,
                "readout_ms": None if self.readout_ms is None else round(self.readout_ms, 2),
                "rolling_shutter_wobble_px": None if self.wobble_px is None else round(self.wobble_px, 3),
                "rolling_shutter_corrected": self.rolling_rows, "deblocked": self.deblocked,
                "limited_frames": int((self.plan.alpha < 0.999).sum()),
                "repaired_frames": int(self.plan.repaired_frames), "lookahead_frames": self.lookahead,
                **{f"{k}_s": round(v, 3) for k, v in self.timings.items()}}


def write_transforms_csv(path: str | os.PathLike, result: StabilizationResult) -> None:
    """Per-frame CSV: pair motion (frame i -> i+1), raw and planned paths, correction, and
    the smoother's signals (``target_*``: its path; ``upper_*``, ``lower_*``, ``average_*``
    envelopes).

    Written atomically (temp file + rename).
    """
    track, plan = result.track, result.plan
    names = motion.PARAM_NAMES
    add_names = ("tx", "ty", "theta", "log_s")
    header = (["frame"] + [f"pair_{n}" for n in names] + ["pair_ok", "pair_inliers", "pair_cut"]
              + [f"raw_{n}" for n in add_names] + [f"smooth_{n}" for n in add_names]
              + [f"correction_{n}" for n in add_names] + ["limit_alpha", "crop"]
              + [f"{layer}_{n}" for layer in plan.layers for n in add_names])
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(header)
    for i in range(track.n_frames):
        if i < len(track.params):
            pair = [f"{v:.8g}" for v in track.params[i]] + [int(track.ok[i]), int(track.n_inliers[i]),
                                                             int(plan.cuts[i])]
        else:
            pair = [""] * 7
        out.writerow([i] + pair + [f"{v:.8g}" for v in plan.raw_path[i]] + [f"{v:.8g}" for v in plan.smooth_path[i]]
                     + [f"{v:.8g}" for v in plan.delta[i]]
                     + [f"{plan.alpha[i]:.6g}", f"{plan.crop if plan.crops is None else plan.crops[i]:.6g}"]
                     + [f"{v:.8g}" for layer in plan.layers.values() for v in layer[i]])
    atomic_write_text(path, buf.getvalue())


def _lookahead_seconds(value) -> float | None:
    """``lookahead`` as seconds > 0, or None for the whole clip (``"clip"``, ``None``)."""
    if value is None or (isinstance(value, str) and value.strip().lower() in ("clip", "all", "whole")):
        return None
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        seconds = math.nan
    if not (math.isfinite(seconds) and seconds > 0):
        raise SynthstabError(f"lookahead must be a positive number of seconds or 'clip', got {value!r}")
    return seconds


def prepare_stabilization(input_path: str | os.PathLike | BinaryIO, output_path: str | os.PathLike | BinaryIO, *,
                          motion_method: str = DEFAULT_METHOD, weights: str | os.PathLike | None = None,
                          smoothing: str = DEFAULT_SMOOTHING, crop: str | float = "auto",
                          min_crop: float = DEFAULT_MIN_CROP, smoothing_options: dict | None = None,
                          estimator=None, crf: int = 18, stabilize_zoom: bool | str = STABILIZE_ZOOM,
                          lookahead: float | str | None = "auto", fill_mode: str = "none",
                          rolling_shutter: str | float = DEFAULT_ROLLING_SHUTTER) -> StabilizationJob:
    """Check a request before any work, open the input and build the estimator.

    Parameters
    ----------
    input_path : a video file, or a readable binary stream (a pipe: live use).
    output_path : a path (not the input: symlinks and hard links included), or a writable
        binary stream (Matroska is written to it).
    motion_method : an estimator of :data:`pipeline.core.catalogue.ESTIMATORS` (ignored when
        ``estimator`` is given); ``weights`` : its checkpoint folder, for learned ones.
    smoothing : a smoother of :data:`pipeline.stabilizer.smoothing.SMOOTHERS`.
    crop : ``"auto"`` or a ratio in [0.1, 1] (:data:`pipeline.stabilizer.plan.MIN_CROP_RATIO`); ``min_crop`` likewise.
    stabilize_zoom : smooth the zoom too: ``"auto"``, True or False.
    lookahead : seconds of video known after a frame before it is decided: ``"auto"`` (a
        file: the whole clip, exactly the whole-clip plan, as long as its frames fit
        :data:`~pipeline.stabilizer.options.BUFFER_MB`, beyond that the longest lookahead
        that fits, never less than :data:`DEFAULT_LOOKAHEAD_S`; a stream:
        :data:`LIVE_LOOKAHEAD_S`), a number, or ``"clip"`` / None for the whole clip
        whatever its length (every frame held in memory).
    fill_mode : ``"none"`` (crop to what every frame covers) or ``"neighbours"`` (the full
        frame, its uncovered border filled from neighbouring frames, each aligned by the
        dense residual the global motion leaves, :mod:`fill`; ``crop`` is then the
        planner's margin: at most ``(1 - crop) / 2`` of each side is filled);
        ``"neighbours-fast"``: the same placed by the global motion alone.
    rolling_shutter : ``"auto"`` (the default: estimate the readout and correct it where its
        wobble shows and the plan is the whole clip's, :mod:`pipeline.stabilizer.shutter`),
        ``"off"`` (every frame one similarity), or a known readout in ms.

    Raises
    ------
    SynthstabError (one line) for a missing or unreadable input, an output that is the
    input, an unknown estimator or smoother, a bad crop, lookahead or missing weights.
    """
    live = video_io.is_stream(input_path)
    out_stream = video_io.is_stream(output_path)
    if fill_mode not in fill.FILL_MODES:
        raise SynthstabError(f"unknown fill {fill_mode!r}; choose one of {', '.join(fill.FILL_MODES)}")
    crop = parse_crop(crop)
    min_crop = check_crop_ratio(min_crop, "min_crop")
    try:
        readout = parse_readout(rolling_shutter)
    except ValueError as err:
        raise SynthstabError(str(err)) from None
    zoom = check_zoom_option(stabilize_zoom)
    if smoothing not in SMOOTHERS:
        raise SynthstabError(f"unknown smoothing {smoothing!r}; choose one of {', '.join(SMOOTHERS)}")
    auto = isinstance(lookahead, str) and lookahead.strip().lower() == "auto"
    seconds = (LIVE_LOOKAHEAD_S if live else DEFAULT_LOOKAHEAD_S) if auto else _lookahead_seconds(lookahead)
    if not live and not out_stream and video_io.same_file(input_path, output_path):
        raise SynthstabError(f"output '{output_path}' is the input file; choose another path")
    if estimator is None:
        try:
            estimator = make_estimator(motion_method, weights=weights)
        except ValueError as err:
            raise SynthstabError(str(err)) from None
    reader = video_io.VideoReader(input_path, side_streams=True)
    return StabilizationJob("-" if live else Path(input_path), "-" if out_stream else Path(output_path),
                            reader.info, estimator, smoothing, dict(smoothing_options or {}), crop, min_crop, crf, zoom,
                            seconds, reader, output_path if out_stream else None, live, auto_lookahead=auto and not live,
                            fill=fill_mode, rolling_shutter=0.0 if fill_mode != "none" else readout)


def run_stabilization(job: StabilizationJob, *, progress: Progress | None = None) -> StabilizationResult:
    """Run a :class:`StabilizationJob`: the one pipelined pass (output written atomically to
    a file; a stream is written as it goes and ends cleanly if its reader goes away).

    ``progress`` is a factory ``progress(stage, total) -> update(i)``, for progress bars.
    """
    if job.reader is None:
        raise ValueError("this job was already run or closed; prepare it again")
    try:
        with single_threaded_libraries():  # see pipeline.core.threads: the stages are the parallelism
            return _run(job, progress)
    finally:
        job.close()
        job.reader = None


@dataclass
class _Decoded:
    """What the read stage hands on: the frame's planes, time, estimator image (``state``:
    replaced by the estimator's state in the prepare stage) and similarity to the previous frame."""

    index: int
    time_s: float
    planes: np.ndarray
    state: Any
    similarity: float
    arrived: float


def _timed(stage, name: str, cpu: dict):
    """``stage`` (a generator that :func:`prefetch` runs in a thread of its own), that thread's
    CPU seconds added to ``cpu[name]`` when it ends. The clock is read twice, not twice a
    frame: on this VM each read is a system call of ~40 µs (0.06 CPU s per 150 frames).
    Waiting on a full queue between items costs no CPU, so the total is the stage's own."""
    t = time.thread_time()
    try:
        yield from stage
    finally:
        cpu[name] = cpu.get(name, 0.0) + time.thread_time() - t
        stage.close()


def _read_stage(reader: video_io.VideoReader, estimator):
    """Decode: each frame's planes and the estimator's image (its own thread)."""
    gray = getattr(estimator, "accepts_gray", False)
    max_side = getattr(estimator, "max_side", 480)
    for frame in reader.frames():
        arrived = time.perf_counter()
        image = frame.gray(max_side) if gray else frame.bgr()
        planes = frame.planes()
        frame.release()
        yield _Decoded(frame.index, frame.time_s, planes, image, 1.0, arrived)


def _prepare_stage(decoded, estimator):
    """The estimator's per-frame and stateless per-pair work, and the appearance similarity
    (in the motion stage's thread, ahead of each pair's ``estimate``)."""
    previous = previous_state = None
    for item in decoded:
        image = item.state
        thumb = thumbnail(image)
        if previous is not None:
            item.similarity = 0.0 if thumb.shape != previous.shape else pair_similarity(previous, thumb)
        previous = thumb
        item.state = estimator.prepare(image)
        prepare_pair(estimator, previous_state, item.state)
        previous_state = item.state
        yield item


def _plan_stage(decoded, estimator, planner: RollingPlanner, held: dict, fill_mode: str = "none"):
    """Pair motions into the rolling planner; frames wait in ``held`` until decided."""
    prev = None
    past: dict[int, np.ndarray] = {}  # full-frame fill: planes of the frames already handed over
    for item in decoded:
        held[item.index] = item
        if prev is not None:
            pair = estimator.estimate(prev.state, item.state)
            if planner.shutter is not None:
                planner.shutter.add(estimator, prev.state, item.state, pair)
            prev.state = None  # each state serves the pair before and the pair after it
            for back, revised in take_revisions(estimator):  # pairs before this one, estimated again
                planner.revise(planner.n_frames - 1 - back, revised)
            for i in planner.add(pair, item.similarity):
                yield _handover(held, i, planner, fill_mode, past)
        prev = item
    if planner.n_frames < 2:
        return  # nothing to stabilize: the caller says so
    for i in planner.finish():
        yield _handover(held, i, planner, fill_mode, past)


def _handover(held: dict, i: int, planner: RollingPlanner, fill_mode: str = "none", past: dict | None = None):
    item = held.pop(i)
    if fill_mode == "none":
        return item, planner.matrix(i), None
    correction = planner.correction(i)
    full = geometry.homogeneous(correction)
    sources = []
    w, h = planner.width, planner.height
    # a frame that covers the whole output needs no neighbour
    uncovered = fill.border_strips(correction, w, h, fill.default_feather(w, h))
    for j, to_i in planner.neighbour_maps(i, fill.neighbour_order()) if uncovered else ():
        planes = past.get(j) if j < i else getattr(held.get(j), "planes", None)
        if planes is not None:
            sources.append(fill.Source(planes, (full @ to_i)[:2]))
    past[i] = item.planes
    past.pop(i - max(fill.NEIGHBOUR_OFFSETS), None)
    return item, correction, sources


def _warp_stage(decided, fill_stats: list | None = None, shutter: ShutterCorrection | None = None,
                fill_mode: str = "none"):
    align = fill_mode == "neighbours"  # "neighbours-fast": placed by the global motion alone
    for item, matrix, sources in decided:
        if sources is None:
            frame = shutter.warp(item.index, item.planes) if shutter is not None else None
            if frame is None:
                frame = warp.warp_planes(item.planes, matrix)
        else:
            frame, _, stats = fill.fill_frame(item.planes, matrix, sources, align=align)  # stats.mask: the filled boxes
            fill_stats.append(stats)
        yield item, frame
        item.planes = None


def _run(job: StabilizationJob, progress: Progress | None) -> StabilizationResult:
    reader, info, estimator = job.reader, job.info, job.estimator
    total = info.frame_count if info.frame_count > 0 else 0
    t0 = time.perf_counter()
    shutter = None if job.rolling_shutter == 0.0 else ShutterCorrection(info.width, info.height, info.fps,
                                                                         readout_s=job.rolling_shutter)
    planner = RollingPlanner(info.width, info.height, lookahead=job.lookahead_frames, smoothing=job.smoothing,
                             smoothing_options=job.smoothing_options, crop=job.crop, min_crop=job.min_crop,
                             stabilize_zoom=job.stabilize_zoom, fps=info.fps, cap=job.buffer_cap_frames,
                             shutter=shutter)
    target = job.output_stream if job.output_stream is not None else job.output_path
    writer = video_io.VideoWriter(target, fps=info.fps_fraction, width=info.width, height=info.height, crf=job.crf,
                                  layout=reader.layout, colour=reader.colour, sar=info.sar, side=reader.side,
                                  metadata=reader.container_metadata, chapters=reader.chapters,
                                  tune="zerolatency" if job.live or job.output_stream is not None else None)
    try:  # from here on, any exit (a signal included) removes the partial output
        on_frame = progress("stabilize", total) if progress else None
        held: dict[int, _Decoded] = {}
        latency: list[float] = []
        closed_early = False
        halt = threading.Event()  # stops every stage at once (an error, a signal, a closed pipe)
        cpu: dict[str, float] = {}  # CPU seconds of each stage's own thread (not the codecs' threads)
        decoded = prefetch(_timed(_read_stage(reader, estimator), "read_cpu", cpu), depth=QUEUE_DEPTH, halt=halt)
        # prepare and motion share one thread: two Python-heavy threads cost more CPU in GIL
        # hand-overs (the interpreter's shared state moving between cores) than they overlap
        # (docs/streaming.md, "The stages")
        decided = prefetch(_timed(_plan_stage(_prepare_stage(decoded, estimator), estimator, planner, held, job.fill),
                                  "motion_cpu", cpu), depth=QUEUE_DEPTH, halt=halt)
        fill_stats: list = []
        warped = prefetch(_timed(_warp_stage(decided, fill_stats, shutter, job.fill), "warp_cpu", cpu), depth=QUEUE_DEPTH,
                          halt=halt)
        cpu_start, encode_start = time.process_time(), time.thread_time()
        try:
            for i, (item, frame) in enumerate(warped):
                try:
                    writer.write_planes(frame, item.time_s, reader.clock.frame_s)
                except VideoError as err:
                    if writer.stream_output and _is_closed_pipe(err):
                        closed_early = True  # the reader of our stream went away: keep what it got
                        break
                    raise
                latency.append(time.perf_counter() - item.arrived)
                if on_frame:
                    on_frame(i)
            encode_cpu = time.thread_time() - encode_start  # the main thread: the writer (and progress)
        finally:
            halt.set()
            for stage in (warped, decided, decoded):  # each close joins its thread
                stage.close()
        if planner.n_frames < 2 and not closed_early:
            raise SynthstabError(f"'{job.input_path}' has {planner.n_frames} decodable frame(s); need at least 2")
        if closed_early:
            writer.abort()
        else:
            writer.close()
    except BaseException:
        writer.abort()
        raise
    notes = list(reader.clock.notes) + list(writer.notes)
    if closed_early:
        notes.append(f"the output stream closed after {writer.frames_written} frame(s); stopped there")
        log.warning("%s", notes[-1])
    return StabilizationResult(track=planner.track(), plan=planner.plan(), info=info,
                               estimator=getattr(estimator, "name", type(estimator).__name__),
                               timings={"total": time.perf_counter() - t0, **cpu, "encode_cpu": encode_cpu,
                                        "process_cpu": time.process_time() - cpu_start},
                               warp_path=reader.layout.pix_fmt,
                               lookahead=planner.lookahead, latency_s=np.array(latency), notes=notes,
                               frames_written=writer.frames_written, fill=job.fill, fill_stats=fill_stats,
                               readout_ms=None if shutter is None or shutter.readout_s is None
                               else 1000.0 * shutter.readout_s,
                               wobble_px=None if shutter is None else shutter.wobble_px,
                               rolling_rows=shutter is not None and shutter.corrected,
                               row_corrections=shutter.row_corrections if shutter is not None else None,
                               deblocked=bool(getattr(estimator, "blocky", False)))


def _is_closed_pipe(err: BaseException) -> bool:
    cause = err.__cause__
    return isinstance(cause, BrokenPipeError) or "Broken pipe" in str(err) or getattr(cause, "errno", None) == 32


def stabilize_video(input_path: str | os.PathLike, output_path: str | os.PathLike, *,
                    motion_method: str = DEFAULT_METHOD, weights: str | os.PathLike | None = None,
                    smoothing: str = DEFAULT_SMOOTHING, crop: str | float = "auto", min_crop: float = DEFAULT_MIN_CROP,
                    smoothing_options: dict | None = None, estimator=None, crf: int = 18,
                    stabilize_zoom: bool | str = STABILIZE_ZOOM, lookahead: float | str | None = "auto",
                    fill_mode: str = "none", rolling_shutter: str | float = DEFAULT_ROLLING_SHUTTER,
                    progress: Progress | None = None) -> StabilizationResult:
    """Stabilize a video into ``output_path`` (H.264; the input's size, timing, aspect,
    audio and subtitles).

    :func:`prepare_stabilization` (checks, estimator) then :func:`run_stabilization`; the
    input is never modified and nothing is left behind on failure.

    Returns
    -------
    StabilizationResult
    """
    job = prepare_stabilization(input_path, output_path, motion_method=motion_method, weights=weights,
                                smoothing=smoothing, crop=crop, min_crop=min_crop,
                                smoothing_options=smoothing_options, estimator=estimator, crf=crf,
                                stabilize_zoom=stabilize_zoom, lookahead=lookahead, fill_mode=fill_mode,
                                rolling_shutter=rolling_shutter)
    return run_stabilization(job, progress=progress)
