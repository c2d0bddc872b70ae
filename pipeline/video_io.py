"""Reading and writing video files (PyAV); the only module that touches containers.

Conventions
-----------
- Frames crossing this module's boundary are **BGR uint8 arrays of shape (H, W, 3),
  C-contiguous** (OpenCV channel order), in both directions.
- Sizes are *display* sizes: rotation metadata (the display matrix a phone writes, exposed
  by PyAV as ``frame.rotation``) is applied while decoding, so a portrait clip stored as
  850x478 with a 90 degree tag is yielded as upright 478x850 frames, the way ffmpeg's
  autorotate shows it. ``frame.rotation`` is the display matrix angle in degrees
  counter-clockwise (``av_display_rotation_get``, ffprobe's "rotation"; a phone's portrait
  clip says -90, i.e. 270); showing the picture means rotating the decoded image
  counter-clockwise by that angle (``np.rot90(img, k=rotation // 90)``).
- Errors the user caused (a missing, unreadable or non-video file, an unwritable output
  directory) raise :class:`pipeline.errors.VideoError` with a one-line message naming the
  file; no raw ``av`` or ``OSError`` exception escapes for bad input. Programming errors
  (a frame of the wrong shape or dtype) raise ``ValueError``.
- A truncated or damaged file is decoded as far as it goes: decoding stops quietly (with a
  logged warning) after the last good frame; only a file whose first frame does not decode
  raises ``VideoError``.
- :class:`VideoWriter` writes H.264 (libx264, yuv420p) with the frame rate kept exactly
  (a ``Fraction``; timestamps advance by one frame). yuv420p needs even dimensions, so an
  odd width or height is padded by replicating the last column/row: the written file (and
  whatever reads it back) has size :func:`frame_size_even` ``(width, height)``. Output is
  atomic: a temporary file in the target directory replaces the target only on a clean close.
  BGR is converted with the BT.709 matrix to TV range and the stream is tagged so (bt709
  matrix/primaries/transfer), so players and ffmpeg show the colours this module decodes.
  (Decoding honours each input's own colour tags: PyAV converts with the frame's colorspace.)
"""

from __future__ import annotations

import logging
import os
import secrets
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction

import av
import cv2
import numpy as np

from pipeline.errors import VideoError

log = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]

#: Output container per file extension; any other extension is written as mp4.
CONTAINER_FORMATS = {".mp4": "mp4", ".mkv": "matroska", ".mov": "mov", ".avi": "avi"}
#: "Video" codecs of demuxers that accept any text file (ffmpeg's tty demuxer renders text).
_NOT_VIDEO_CODECS = {"ansi", "bintext", "xbin", "idf"}
#: cv2.rotate codes that apply a counter-clockwise display rotation of 90/180/270 degrees.
_APPLY_ROTATION = {90: cv2.ROTATE_90_COUNTERCLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_CLOCKWISE}
#: FFmpeg's AVCOL_SPC/PRI/TRC_BT709 and AVCOL_RANGE_MPEG (TV range) enum values.
_AVCOL_BT709, _AVCOL_RANGE_MPEG = 1, 1


@dataclass(frozen=True)
class VideoInfo:
    """What :func:`probe_video` knows about a file without decoding it all.

    ``width``/``height`` are the display size (rotation applied); ``frame_count`` comes from
    the container header and may be 0 (unknown) or wrong - use :func:`count_frames` for the
    number that really decodes. ``rotation`` is 0, 90, 180 or 270 (degrees counter-clockwise
    of the display matrix; see the module docstring).
    """

    path: str
    width: int
    height: int
    fps: float
    fps_fraction: Fraction
    frame_count: int
    duration_s: float | None
    rotation: int
    has_audio: bool
    codec: str
    pix_fmt: str


def frame_size_even(width: int, height: int) -> tuple[int, int]:
    """The size yuv420p can store: ``width`` and ``height`` rounded up to even numbers."""
    return width + width % 2, height + height % 2


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether two paths name the same file (``os.path.samefile`` when both exist)."""
    if os.path.exists(a) and os.path.exists(b):
        return os.path.samefile(a, b)
    return os.path.realpath(a) == os.path.realpath(b)


def _q(path: PathLike) -> str:
    return f"'{os.fspath(path)}'"


def _reason(err: BaseException) -> str:
    return getattr(err, "strerror", None) or str(err) or type(err).__name__


def _normalise_rotation(degrees: float | None) -> int:
    return int(round(float(degrees or 0) / 90.0)) * 90 % 360


def _open_input(path: PathLike) -> av.container.InputContainer:
    p = os.fspath(path)
    if not os.path.exists(p):
        raise VideoError(f"{_q(p)} not found")
    if os.path.isdir(p):
        raise VideoError(f"{_q(p)} is a directory, not a video file")
    try:
        return av.open(p)
    except (av.FFmpegError, OSError) as err:
        raise VideoError(f"cannot open {_q(p)}: not a readable video file ({_reason(err)})") from err


def _video_stream(container: av.container.InputContainer, path: PathLike) -> av.VideoStream:
    streams = container.streams.video
    if not streams or streams[0].codec_context.name in _NOT_VIDEO_CODECS:
        container.close()
        if streams:
            raise VideoError(f"cannot open {_q(path)}: not a video file (it reads as text)")
        raise VideoError(f"{_q(path)} has no video stream")
    stream = streams[0]
    stream.thread_type = "AUTO"
    return stream


def _decode(container, stream, path: PathLike, max_frames: int | None = None) -> Iterator[av.VideoFrame]:
    """Decoded frames; stops cleanly at a damaged tail, raises if nothing decodes."""
    n = 0
    frames = container.decode(stream)
    try:
        while max_frames is None or n < max_frames:
            try:
                frame = next(frames)
            except StopIteration:
                break
            except (av.FFmpegError, OSError) as err:
                if n == 0:
                    raise VideoError(f"cannot decode {_q(path)}: {_reason(err)}") from err
                log.warning("%s: decoding stopped after %d frames (%s)", os.fspath(path), n, _reason(err))
                break
            n += 1
            yield frame
        if n == 0 and max_frames != 0:
            raise VideoError(f"{_q(path)} has no decodable video frames")
    finally:
        container.close()


def _to_bgr(frame: av.VideoFrame) -> np.ndarray:
    image = frame.to_ndarray(format="bgr24")
    rotation = _normalise_rotation(getattr(frame, "rotation", 0))
    if rotation:
        image = cv2.rotate(image, _APPLY_ROTATION[rotation])
    return np.ascontiguousarray(image)


def probe_video(path: PathLike) -> VideoInfo:
    """Read a video's header (and decode its first frame, for the rotation).

    Parameters
    ----------
    path : str or os.PathLike
        The video file.

    Returns
    -------
    VideoInfo

    Raises
    ------
    VideoError
        Missing path, a directory, a file that is not a video, a file without a video
        stream (e.g. audio only), or a video whose first frame does not decode.
    """
    container = _open_input(path)
    stream = _video_stream(container, path)
    fps = stream.average_rate or stream.guessed_rate or Fraction(30)
    if stream.duration is not None and stream.time_base is not None:
        duration_s = float(stream.duration * stream.time_base)
    elif container.duration:
        duration_s = container.duration / av.time_base
    else:
        duration_s = None
    info = dict(
        path=os.fspath(path),
        fps=float(fps),
        fps_fraction=Fraction(fps),
        frame_count=int(stream.frames or 0),
        duration_s=duration_s,
        has_audio=bool(container.streams.audio),
        codec=stream.codec_context.name,
        pix_fmt=stream.codec_context.pix_fmt or "unknown",
    )
    frames = _decode(container, stream, path, max_frames=1)
    first = next(frames)
    frames.close()  # closes the container
    rotation = _normalise_rotation(getattr(first, "rotation", 0))
    width, height = first.width, first.height
    if rotation in (90, 270):
        width, height = height, width
    return VideoInfo(width=width, height=height, rotation=rotation, **info)


def _to_small_gray(frame: av.VideoFrame, max_side: int) -> np.ndarray:
    scale = min(1.0, max_side / max(frame.width, frame.height))
    w, h = max(2, round(frame.width * scale)), max(2, round(frame.height * scale))
    image = frame.reformat(width=w, height=h, format="gray", interpolation="AREA").to_ndarray()
    rotation = _normalise_rotation(getattr(frame, "rotation", 0))
    if rotation:
        image = cv2.rotate(image, _APPLY_ROTATION[rotation])
    return np.ascontiguousarray(image)


def iter_gray_frames(path: PathLike, *, max_side: int, max_frames: int | None = None) -> Iterator[np.ndarray]:
    """Like :func:`iter_frames` but yields grayscale uint8 (H', W') frames whose longer side
    is at most ``max_side``, converted and scaled in one swscale step (motion estimation
    needs no colour and no full resolution: this is the fast path of pass 1)."""
    if max_frames is not None and max_frames < 0:
        raise ValueError(f"max_frames must be >= 0, got {max_frames}")
    container = _open_input(path)
    stream = _video_stream(container, path)
    return (_to_small_gray(frame, max_side) for frame in _decode(container, stream, path, max_frames))


def iter_frames(path: PathLike, *, max_frames: int | None = None) -> Iterator[np.ndarray]:
    """Decode a video frame by frame (streaming; never holds more than one frame).

    Parameters
    ----------
    path : str or os.PathLike
        The video file. It is opened (and errors raised) when this function is called.
    max_frames : int, optional
        Stop after this many frames.

    Yields
    ------
    numpy.ndarray
        BGR uint8 frames, shape (H, W, 3), C-contiguous, upright (rotation metadata applied).

    Raises
    ------
    VideoError
        As :func:`probe_video`; also when the first frame does not decode. A damaged tail
        only ends the iteration early.
    """
    if max_frames is not None and max_frames < 0:
        raise ValueError(f"max_frames must be >= 0, got {max_frames}")
    container = _open_input(path)
    stream = _video_stream(container, path)
    return (_to_bgr(frame) for frame in _decode(container, stream, path, max_frames))


def count_frames(path: PathLike) -> int:
    """Number of frames that really decode (demux + decode the whole file; may be slow)."""
    container = _open_input(path)
    stream = _video_stream(container, path)
    return sum(1 for _ in _decode(container, stream, path))


def _as_fraction(fps: float | Fraction) -> Fraction:
    rate = fps if isinstance(fps, Fraction) else Fraction(fps).limit_denominator(1001)
    if rate <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return rate


class VideoWriter:
    """Write BGR frames to an H.264 file, atomically, optionally with another file's audio.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; the container follows the extension (.mp4, .mkv, .mov, .avi; anything
        else is written as mp4). Written to ``.<name>.partial-XXXX<ext>`` in the same
        directory and moved onto ``path`` only by a clean :meth:`close` / ``with`` exit.
    fps : float or Fraction
        Frame rate, kept exactly (pass ``VideoInfo.fps_fraction`` to preserve the input's).
    width, height : int
        Size of the frames passed to :meth:`write`. Odd sizes are padded by one replicated
        column/row; the file is ``frame_size_even(width, height)``.
    crf : int
        libx264 constant rate factor (lower = better; 18 is visually near-lossless).
    preset : str
        libx264 speed preset.
    audio_from : str or os.PathLike, optional
        Copy this file's first audio stream (up to the video's duration): remuxed as is when
        the output container accepts its codec, otherwise transcoded to AAC. A file without
        audio is fine (no audio is written).

    Raises
    ------
    VideoError
        The output directory does not exist or is not writable, or ``audio_from`` cannot
        be read.
    """

    def __init__(self, path: PathLike, *, fps: float | Fraction, width: int, height: int,
                 crf: int = 18, preset: str = "veryfast", audio_from: PathLike | None = None):
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"width and height must be positive, got {width}x{height}")
        self.path = os.fspath(path)
        self.fps = _as_fraction(fps)
        self.width, self.height = int(width), int(height)
        self.frames_written = 0
        self._closed = False
        self._out = self._audio_src = None
        directory, name = os.path.split(os.path.abspath(self.path))
        stem, ext = os.path.splitext(name)
        if os.path.isdir(self.path):
            raise VideoError(f"cannot write {_q(path)}: it is a directory")
        self._tmp = os.path.join(directory, f".{stem}.partial-{secrets.token_hex(4)}{ext or '.mp4'}")
        try:
            os.close(os.open(self._tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except OSError as err:
            raise VideoError(f"cannot write {_q(path)}: {_reason(err)} (in '{directory}')") from err
        try:
            self._out = av.open(self._tmp, "w", format=CONTAINER_FORMATS.get(ext.lower(), "mp4"))
            self._video = self._out.add_stream("libx264", rate=self.fps)
            self._video.width, self._video.height = frame_size_even(self.width, self.height)
            self._video.pix_fmt = "yuv420p"
            context = self._video.codec_context  # tag what write() converts to: BT.709, TV range
            context.colorspace = context.color_primaries = context.color_trc = _AVCOL_BT709
            context.color_range = _AVCOL_RANGE_MPEG
            context.time_base = 1 / self.fps
            self._video.options = {"crf": str(crf), "preset": str(preset)}
            # x264's own threads (0 = one per core): measured 1.7x faster than PyAV's default.
            context.thread_type, context.thread_count = "AUTO", 0
            self._setup_audio(audio_from)
        except BaseException as err:
            self.abort()
            if isinstance(err, (av.FFmpegError, OSError)):
                raise VideoError(f"cannot write {_q(path)}: {_reason(err)}") from err
            raise

    # -- audio ---------------------------------------------------------------------------
    def _setup_audio(self, audio_from: PathLike | None) -> None:
        self._audio_out = self._pending = None
        if audio_from is None:
            return
        self._audio_src = _open_input(audio_from)
        if not self._audio_src.streams.audio:
            self._audio_src.close()
            self._audio_src = None
            return
        a_in = self._audio_src.streams.audio[0]
        self._transcode = a_in.codec_context.name not in self._out.supported_codecs
        if self._transcode:
            layout = "mono" if a_in.codec_context.channels == 1 else "stereo"
            self._audio_out = self._out.add_stream("aac", rate=a_in.codec_context.sample_rate or 48000)
            self._audio_out.layout = layout
            self._samples = 0
        else:
            self._audio_out = self._out.add_stream_from_template(a_in)
        # Output frame 0 is the source's first video frame: shift the audio by its start.
        video = self._audio_src.streams.video
        start = video[0].start_time if video else None
        self._audio_shift = float(start * video[0].time_base) if start else 0.0
        self._audio_packets = self._audio_src.demux(a_in)

    def _pump_audio(self, until_s: float, final: bool = False) -> None:
        """Mux source audio packets that start before ``until_s`` seconds of output."""
        while self._audio_out is not None:
            packet, self._pending = self._pending, None
            if packet is None:
                try:
                    packet = next(self._audio_packets, None)
                except av.FFmpegError:  # damaged audio tail: keep what we have
                    packet = None
            if packet is None:
                break
            ts = packet.pts if packet.pts is not None else packet.dts
            if ts is None:  # the demuxer's empty flush packet
                continue
            if float(ts * packet.time_base) - self._audio_shift >= until_s:
                if final:
                    break
                self._pending = packet
                return
            self._emit_audio(packet)
        if final and self._audio_out is not None:
            if self._transcode:
                self._out.mux(self._audio_out.encode(None))
            self._audio_out = None

    def _emit_audio(self, packet: av.Packet) -> None:
        if not self._transcode:
            if self._audio_shift:
                shift = round(self._audio_shift / packet.time_base)
                packet.pts = None if packet.pts is None else packet.pts - shift
                packet.dts = None if packet.dts is None else packet.dts - shift
            packet.stream = self._audio_out
            self._out.mux(packet)
            return
        try:
            frames = packet.decode()
        except av.FFmpegError:  # a damaged audio packet: skip it
            return
        for frame in frames:
            frame.pts, frame.time_base = self._samples, Fraction(1, frame.sample_rate)
            self._samples += frame.samples
            self._out.mux(self._audio_out.encode(frame))

    # -- video ---------------------------------------------------------------------------
    def write(self, frame: np.ndarray) -> None:
        """Append one BGR uint8 frame of shape (height, width, 3)."""
        if self._closed:
            raise ValueError("write() on a closed VideoWriter")
        image = np.asarray(frame)
        if image.dtype != np.uint8 or image.shape != (self.height, self.width, 3):
            raise ValueError(f"expected a uint8 frame of shape {(self.height, self.width, 3)}, "
                             f"got {image.dtype} {image.shape}")
        even_w, even_h = frame_size_even(self.width, self.height)
        if (even_w, even_h) != (self.width, self.height):
            image = np.pad(image, ((0, even_h - self.height), (0, even_w - self.width), (0, 0)), mode="edge")
        video_frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24").reformat(
            format="yuv420p", dst_colorspace="ITU709", dst_color_range="MPEG")
        video_frame.pts, video_frame.time_base = self.frames_written, 1 / self.fps
        try:
            self._out.mux(self._video.encode(video_frame))
            self.frames_written += 1
            self._pump_audio(self.frames_written / self.fps)
        except (av.FFmpegError, OSError) as err:
            raise VideoError(f"cannot write {_q(self.path)}: {_reason(err)}") from err

    def close(self) -> None:
        """Flush, finish the file and move it onto ``path``. Idempotent."""
        if self._closed:
            return
        try:
            if self.frames_written == 0:
                raise ValueError(f"no frames were written to {_q(self.path)}")
            self._out.mux(self._video.encode(None))
            self._pump_audio(self.frames_written / self.fps, final=True)
            self._out.close()
            os.replace(self._tmp, self.path)
        except (av.FFmpegError, OSError) as err:
            self.abort()
            raise VideoError(f"cannot write {_q(self.path)}: {_reason(err)}") from err
        except BaseException:
            self.abort()
            raise
        self._closed = True
        if self._audio_src is not None:
            self._audio_src.close()
            self._audio_src = None

    def abort(self) -> None:
        """Discard the partial output; an existing file at ``path`` is left untouched."""
        if self._closed:
            return
        self._closed = True
        for container in (self._out, self._audio_src):
            try:
                if container is not None:
                    container.close()
            except Exception:  # already broken; the file is deleted anyway
                pass
        self._audio_src = None
        try:
            os.unlink(self._tmp)
        except FileNotFoundError:
            pass

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def trim_video(src: PathLike, dst: PathLike, *, max_frames: int, crf: int = 12) -> None:
    """The first ``max_frames`` frames of ``src`` re-encoded (near-lossless) into ``dst``,
    so every method of a comparison sees exactly the same frames."""
    info = probe_video(src)
    with VideoWriter(dst, fps=info.fps_fraction, width=info.width, height=info.height, crf=crf) as writer:
        for frame in iter_frames(src, max_frames=max_frames):
            writer.write(frame)
