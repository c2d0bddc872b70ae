"""External baselines run side by side with ours: FFmpeg's vid.stab (two passes).

The only module that shells out to ``ffmpeg``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from pipeline.core.errors import SynthstabError


def ffmpeg_binary() -> str:
    """Path of an ffmpeg with the vid.stab filters, or a one-line error."""
    exe = shutil.which("ffmpeg")
    if exe is None:
        raise SynthstabError("ffmpeg not found; install it (apt-get install -y ffmpeg)")
    return exe


def has_vidstab() -> bool:
    """Whether the installed ffmpeg has vidstabdetect/vidstabtransform."""
    exe = shutil.which("ffmpeg")
    if exe is None:
        return False
    out = subprocess.run([exe, "-hide_banner", "-filters"], capture_output=True, text=True).stdout
    return "vidstabdetect" in out and "vidstabtransform" in out


#: The encoder settings of every output compared (ours: VideoWriter's defaults and
#: ``stabilize --crf``'s default), so speed and quality compare like with like.
OUTPUT_PRESET, OUTPUT_CRF = "veryfast", 18


def _encode_args(crf: int, preset: str) -> list[str]:
    # passthrough: one output frame per input frame (a variable-rate phone clip must not
    # gain duplicated frames in a constant-rate mp4)
    return ["-fps_mode", "passthrough", "-c:v", "libx264", "-preset", preset, "-crf", str(crf), "-pix_fmt", "yuv420p",
            "-c:a", "copy"]


def vidstab_commands(input_path: str | os.PathLike, output_path: str | os.PathLike, trf_path: str | os.PathLike, *,
                     smoothing: int = 30, optzoom: int = 1, shakiness: int = 5, accuracy: int = 15,
                     crf: int = OUTPUT_CRF, preset: str = OUTPUT_PRESET, threads: int | None = None
                     ) -> tuple[list[str], list[str]]:
    """vid.stab's two ffmpeg command lines: ``vidstabdetect`` (writes ``trf_path``), then
    ``vidstabtransform`` encoding ``output_path`` with libx264 (``crf``, ``preset``; audio copied).

    The benchmark runs them as processes of their own, to time them as a user would.
    """
    exe = ffmpeg_binary()
    thread_args = ["-threads", str(threads)] if threads else []
    head = [exe, "-hide_banner", "-loglevel", "error", "-nostdin", "-y", *thread_args, "-i", os.fspath(input_path)]
    detect = [*head, "-vf", f"vidstabdetect=shakiness={shakiness}:accuracy={accuracy}:result={os.fspath(trf_path)}",
              "-f", "null", "-"]
    transform = [*head, "-vf", f"vidstabtransform=input={os.fspath(trf_path)}:smoothing={smoothing}:optzoom={optzoom}",
                 *_encode_args(crf, preset), os.fspath(output_path)]
    return detect, transform


def floor_command(input_path: str | os.PathLike, output_path: str | os.PathLike, *, crf: int = OUTPUT_CRF,
                  preset: str = OUTPUT_PRESET) -> list[str]:
    """ffmpeg decoding ``input_path`` and encoding it again, nothing else, with the same x264
    settings as the stabilizers: the least time any stabilizer that writes H.264 can take."""
    return [ffmpeg_binary(), "-hide_banner", "-loglevel", "error", "-nostdin", "-y", "-i", os.fspath(input_path),
            *_encode_args(crf, preset), os.fspath(output_path)]


def run_vidstab(input_path: str | os.PathLike, output_path: str | os.PathLike, *, smoothing: int = 30,
                optzoom: int = 1, shakiness: int = 5, accuracy: int = 15, crf: int = OUTPUT_CRF,
                preset: str = OUTPUT_PRESET, threads: int | None = None) -> None:
    """Stabilize with vid.stab: ``vidstabdetect`` then ``vidstabtransform``.

    Encoded like our output (libx264, same CRF and preset) so speed and quality compare
    fairly; audio is copied. The output is written atomically.
    """
    input_path, output_path = Path(input_path), Path(output_path)
    work = Path(tempfile.mkdtemp(prefix="vidstab-", dir=output_path.parent))
    try:
        tmp_out = work / f"out{output_path.suffix or '.mp4'}"
        commands = vidstab_commands(input_path, tmp_out, work / "transforms.trf", smoothing=smoothing,
                                    optzoom=optzoom, shakiness=shakiness, accuracy=accuracy, crf=crf, preset=preset,
                                    threads=threads)
        for cmd in commands:
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                last = (proc.stderr.strip().splitlines() or ["unknown error"])[-1]
                raise SynthstabError(f"vid.stab failed on '{input_path}': {last}")
        os.replace(tmp_out, output_path)
    finally:
        shutil.rmtree(work, ignore_errors=True)


# --------------------------------------------------------------------------- vid.stab's transforms, replayed
#
# vid.stab reports no per-frame transform, so the exact yardstick
# (:mod:`pipeline.evaluation.yardstick`) learns it by replay: ``vidstabdetect`` runs once on
# the degraded video; the same ``.trf`` is then applied by ``vidstabtransform`` to a clean
# copy of the frames (to register against the known clean views) and to all-white frames
# (whose black pixels are exactly the border vid.stab shows). Frames cross the pipe as raw
# grayscale, so nothing is lost to an encoder.


def _run_ffmpeg(cmd: list[str], what: str, *, data: bytes | None = None) -> bytes:
    proc = subprocess.run(cmd, input=data, capture_output=True)
    if proc.returncode != 0:
        text = proc.stderr.decode(errors="replace").strip().splitlines() or ["unknown error"]
        raise SynthstabError(f"vid.stab failed on {what}: {text[-1]}")
    return proc.stdout


def vidstab_detect(input_path: str | os.PathLike, trf_path: str | os.PathLike, *, shakiness: int = 5,
                   accuracy: int = 15, threads: int | None = None) -> Path:
    """vid.stab's first pass: write the local motions of ``input_path`` to ``trf_path``.

    The same options as :func:`run_vidstab`'s first pass; returns ``trf_path``.
    """
    exe = ffmpeg_binary()
    trf_path = Path(trf_path)
    thread_args = ["-threads", str(threads)] if threads else []
    _run_ffmpeg([exe, "-hide_banner", "-loglevel", "error", "-nostdin", "-y", *thread_args, "-i", str(input_path),
                 "-vf", f"vidstabdetect=shakiness={shakiness}:accuracy={accuracy}:result={trf_path}",
                 "-f", "null", "-"], f"'{input_path}'")
    return trf_path


def vidstab_transform_frames(trf_path: str | os.PathLike, frames, *, fps: float = 30.0, smoothing: int = 30,
                             optzoom: int = 1, crop: str = "black", threads: int | None = None):
    """vid.stab's second pass with the transforms of ``trf_path`` on in-memory frames.

    Parameters
    ----------
    trf_path : a ``.trf`` written by :func:`vidstab_detect` for a video of the same size and
        frame count.
    frames : (N, H, W) uint8 array of grayscale frames (or a sequence of such frames); they
        are piped to ffmpeg as raw video and come back the same way (lossless).
    smoothing, optzoom : as :func:`run_vidstab` (its defaults), so the transforms applied are
        the ones its output shows.
    crop : ``"black"`` (default; border pixels are 0, so white frames give the border mask)
        or ``"keep"`` (vid.stab's default: the previous frame shows through).

    Returns
    -------
    (N, H, W) uint8 array of transformed frames.
    """
    stack = np.ascontiguousarray(np.asarray(frames, dtype=np.uint8))
    if stack.ndim != 3:
        raise ValueError(f"expected (N, H, W) grayscale frames, got shape {stack.shape}")
    n, h, w = stack.shape
    exe = ffmpeg_binary()
    thread_args = ["-threads", str(threads)] if threads else []
    out = _run_ffmpeg([exe, "-hide_banner", "-loglevel", "error", "-nostdin", *thread_args,
                       "-f", "rawvideo", "-pix_fmt", "gray", "-s", f"{w}x{h}", "-r", f"{float(fps):.6g}", "-i", "-",
                       "-vf", f"vidstabtransform=input={trf_path}:smoothing={smoothing}:optzoom={optzoom}:crop={crop}",
                       "-f", "rawvideo", "-pix_fmt", "gray", "-"], f"'{trf_path}'", data=stack.tobytes())
    got = len(out) // (w * h)
    if got != n:
        raise SynthstabError(f"vid.stab returned {got} frames for {n} ('{trf_path}')")
    return np.frombuffer(out, dtype=np.uint8).reshape(n, h, w).copy()


def vidstab_border_mask(trf_path: str | os.PathLike, n_frames: int, width: int, height: int, *,
                        fps: float = 30.0, smoothing: int = 30, optzoom: int = 1, threads: int | None = None):
    """(N, H, W) bool: the pixels of vid.stab's output that show no input content.

    White frames with a one-pixel black rim through :func:`vidstab_transform_frames` with
    ``crop="black"``. The rim matters: up to ~10 px outside the frame vid.stab does not
    paint black but extends (smears) the edge pixels outward, so a plain white frame would
    come back all white while the real output shows smeared borders. With the rim those
    pixels come back black; a pixel is border where its value is < 128, i.e. where it
    samples the frame less than half a pixel inside its outermost pixel centres, or outside
    (conservative by under one pixel).
    """
    white = np.full((n_frames, height, width), 255, np.uint8)
    white[:, 0, :] = white[:, -1, :] = white[:, :, 0] = white[:, :, -1] = 0
    out = vidstab_transform_frames(trf_path, white, fps=fps, smoothing=smoothing, optzoom=optzoom, crop="black",
                                   threads=threads)
    return out < 128


#: Probe frames of :func:`vidstab_maps`: grey levels LO..HI code a coordinate (0 stays the border).
PROBE_LO, PROBE_HI = 16, 239
#: Half-period (px) of the fine triangle-wave probe, at least: 0.14 px a grey level.
PROBE_HALF_PERIOD = 32


def _half_period(length: int) -> int:
    """The fine probe's half-period for ``length`` px: four coarse grey levels at least, so
    the coarse code always tells which slope of the triangle a position is on."""
    return max(PROBE_HALF_PERIOD, int(np.ceil(4 * (length - 1) / (PROBE_HI - PROBE_LO))))


def _probe(length: int, fine: bool) -> np.ndarray:
    """(length,) uint8 grey levels coding positions 0..length-1: a ramp, or a triangle wave."""
    x = np.arange(length, dtype=np.float64)
    if fine:
        half = _half_period(length)
        t = np.mod(x, 2 * half)
        x = np.where(t <= half, t, 2 * half - t) / half
    else:
        x = x / max(length - 1, 1)
    return np.rint(PROBE_LO + (PROBE_HI - PROBE_LO) * x).astype(np.uint8)


def _decode_probe(coarse: np.ndarray, fine: np.ndarray, length: int) -> np.ndarray:
    """Input coordinates (float, NaN where unknown) from the replayed coarse and fine probes."""
    span, half = PROBE_HI - PROBE_LO, _half_period(length)
    step = (length - 1) / span  # px per coarse grey level
    approx = (coarse.astype(np.float64) - PROBE_LO) * step
    d = (fine.astype(np.float64) - PROBE_LO) / span * half
    k = np.floor(approx / (2 * half))
    candidates = np.stack([(k + j) * 2 * half + (d if rising else 2 * half - d)
                           for j in (-1, 0, 1) for rising in (True, False)])
    best = np.take_along_axis(candidates, np.abs(candidates - approx).argmin(axis=0)[None], axis=0)[0]
    # near the triangle's kinks the two slopes are within the coarse code's error (and
    # interpolation blurs the fine code); below LO is the border vid.stab paints black
    margin = step + 1.0
    unsure = (d < margin) | (d > half - margin) | (coarse < PROBE_LO) | (fine < PROBE_LO)
    return np.where(unsure, np.nan, best)


def vidstab_maps(trf_path: str | os.PathLike, n_frames: int, width: int, height: int, *, fps: float = 30.0,
                 smoothing: int = 30, optzoom: int = 1, step: int = 4):
    """vid.stab's per-frame output -> input pixel maps, recovered by replaying its transforms
    on frames whose grey levels code the input coordinates.

    vid.stab reports no transform. Four probe videos (a ramp and a triangle wave in x, the
    same in y) go through :func:`vidstab_transform_frames` (raw, lossless); every ``step``-th
    output pixel then reads the input pixel it sampled (to ~0.1 px: bilinear interpolation
    of a piecewise-linear code is exact between its kinks, which are left out), and an affine
    map is fitted per frame by least squares (vid.stab moves each frame by one similarity).

    Returns
    -------
    (N, 2, 3) float64 maps ``p = A q + b`` from output pixel ``q`` to input pixel ``p``
    (NaN for a frame that showed too little input to fit).
    """
    replay = {"fps": fps, "smoothing": smoothing, "optzoom": optzoom, "crop": "black"}
    codes = {}
    for axis, length in (("x", width), ("y", height)):
        for fine in (False, True):
            line = _probe(length, fine)
            frame = np.broadcast_to(line[None, :] if axis == "x" else line[:, None], (height, width))
            codes[axis, fine] = vidstab_transform_frames(trf_path, np.broadcast_to(frame, (n_frames, height, width)),
                                                         **replay)[:, ::step, ::step]
    qy, qx = np.mgrid[0:height:step, 0:width:step].astype(np.float64)
    design = np.column_stack([qx.ravel(), qy.ravel(), np.ones(qx.size)])
    maps = np.full((n_frames, 2, 3), np.nan)
    for i in range(n_frames):
        px = _decode_probe(codes["x", False][i], codes["x", True][i], width).ravel()
        py = _decode_probe(codes["y", False][i], codes["y", True][i], height).ravel()
        ok = np.isfinite(px) & np.isfinite(py)
        if ok.sum() < 0.1 * ok.size:
            continue
        solution, *_ = np.linalg.lstsq(design[ok], np.column_stack([px[ok], py[ok]]), rcond=None)
        maps[i] = solution.T
    return maps


def encode_frames(frames, output_path: str | os.PathLike, *, fps: float = 30.0, crf: int = 18,
                  preset: str = "veryfast") -> Path:
    """Encode (N, H, W, 3) BGR uint8 frames to H.264 (yuv420p, BT.709, TV range) reproducibly.

    Like :class:`pipeline.core.video_io.VideoWriter`'s files, but one x264 thread, so the same
    frames always give the same bytes (a multi-threaded x264 does not: an exact yardstick's
    input must not change from run to run). Written atomically; even sizes only.
    """
    from pipeline.core.atomic import atomic_path

    stack = np.ascontiguousarray(np.asarray(frames, dtype=np.uint8))
    if stack.ndim != 4 or stack.shape[3] != 3:
        raise ValueError(f"expected (N, H, W, 3) BGR frames, got shape {stack.shape}")
    n, h, w, _ = stack.shape
    if w % 2 or h % 2:
        raise ValueError(f"yuv420p needs even sizes, got {w}x{h}")
    exe = ffmpeg_binary()
    output_path = Path(output_path)
    with atomic_path(output_path) as tmp:
        _run_ffmpeg([exe, "-hide_banner", "-loglevel", "error", "-nostdin", "-y",
                     "-f", "rawvideo", "-pix_fmt", "bgr24", "-s", f"{w}x{h}", "-r", f"{float(fps):.6g}", "-i", "-",
                     "-vf", "scale=out_color_matrix=bt709:out_range=tv", "-c:v", "libx264", "-threads", "1",
                     "-preset", preset, "-crf", str(crf), "-pix_fmt", "yuv420p", "-colorspace", "bt709",
                     "-color_primaries", "bt709", "-color_trc", "bt709", "-color_range", "tv",
                     "-fflags", "+bitexact", "-flags:v", "+bitexact", str(tmp)], f"'{output_path}'",
                    data=stack.tobytes())
    return output_path
