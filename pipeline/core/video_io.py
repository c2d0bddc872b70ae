"""Reading and writing video files (PyAV); the only module that touches containers.

Conventions
-----------
- Frames crossing this module's boundary are **BGR uint8 arrays of shape (H, W, 3),
  C-contiguous** (OpenCV channel order), in both directions, with two fast paths named
  as such: :func:`iter_gray_frames` yields grayscale uint8 ``(h, w)`` frames already
  downscaled for the classical estimators, and :func:`iter_yuv420_frames` /
  ``VideoWriter.write_yuv420`` carry the decoded Y, U, V planes of a BT.709 yuv420p
  stream untouched (the warp pass's no-conversion path).
- Sizes are *display* sizes: rotation metadata (the display matrix a phone writes, exposed
  by PyAV as ``frame.rotation``) is applied while decoding, so a portrait clip stored as
  850x478 with a 90 degree tag is yielded as upright 478x850 frames, the way ffmpeg's
  autorotate shows it. ``frame.rotation`` is the display matrix angle in degrees
  counter-clockwise (``av_display_rotation_get``, ffprobe's "rotation"; a phone's portrait
  clip says -90, i.e. 270); showing the picture means rotating the decoded image
  counter-clockwise by that angle (``np.rot90(img, k=rotation // 90)``).
- Errors the user caused (a missing, unreadable or non-video file, an unwritable output
  directory) raise :class:`pipeline.core.errors.VideoError` with a one-line message naming the
  file; no raw ``av`` or ``OSError`` exception escapes for bad input. Programming errors
  (a frame of the wrong shape or dtype) raise ``ValueError``.
- A truncated or damaged file is decoded as far as it goes, the way ffmpeg does: a packet
  that does not decode is skipped, a frame the decoder patched up (concealed errors) is
  kept, and a container that ends early (a demuxing error, or fewer packets than an
  intact mp4 index lists, as in a truncated faststart file) ends the video after the
  frames still buffered in the decoder. Any of these is logged as one warning per file
  (``<path> is damaged: ...``). Only a file of which no frame decodes raises ``VideoError``.
- Limits: a frame larger than :data:`MAX_PIXELS` (8K UHD, 7680 x 4320 = 33.2 MP) is refused
  with ``VideoError`` (one BGR frame of that size is 100 MB and the stabilizer keeps a few
  in flight): the header's size before anything is decoded, and every later frame too,
  since a stream may switch size mid-way (a second SPS, concatenated streams). FFmpeg's
  decoder is opened with ``max_pixels`` so such a frame is never even allocated; the
  stream is refused when the decoder reports the new size. Only regular files are read (a
  FIFO or device would block or never end). Any pixel format FFmpeg decodes (10-bit,
  4:4:4, gray, RGB, palette, ...) is converted to BGR uint8. A stream whose frame size
  changes mid-way (within the limit) is scaled to its first frame's size (as ffmpeg
  does), so every frame a reader yields has one size; likewise the first frame's rotation
  applies to all frames.
- :class:`VideoWriter` writes H.264 (libx264) at exactly the frames' size, with the frame
  rate kept exactly (a ``Fraction``; timestamps advance by one frame). An even size is
  written as yuv420p (4:2:0, the profile every player and browser decodes); 4:2:0 H.264
  cannot store an odd width or height (its crop unit is 2 pixels), so an odd size is
  written as yuv444p (High 4:4:4 Predictive), which FFmpeg-based players (VLC, mpv,
  ffplay, ffprobe) read at the true size but some hardware decoders and browsers do not
  play. Every audio stream of ``audio_from`` is kept, remuxed or, where the container
  cannot hold its codec (Opus in .mov, A-law in .mp4), transcoded to AAC. Output is
  atomic: a temporary file in the target directory replaces the target only on a clean close.
  BGR is converted with the BT.709 matrix to TV range and the stream is tagged so (bt709
  matrix/primaries/transfer), so players and ffmpeg show the colours this module decodes.
  (Decoding honours each input's own colour tags: PyAV converts with the frame's colorspace.)
"""

from __future__ import annotations

import io
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction

import av
import cv2
import numpy as np

from pipeline.core.atomic import release_temp, temp_path
from pipeline.core.errors import VideoError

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
#: Largest frame (width x height, display size) this module decodes: 8K UHD. Larger inputs
#: raise :class:`~pipeline.core.errors.VideoError` before any frame is decoded.
MAX_PIXELS = 7680 * 4320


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
    """The size yuv420p can store: ``width`` and ``height`` rounded up to even numbers.

    (:class:`VideoWriter` no longer pads to it: an odd size is written as yuv444p.)
    """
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
    if not os.path.isfile(p):  # a FIFO blocks in open(), a device never ends
        raise VideoError(f"{_q(p)} is not a regular file")
    try:
        return av.open(p, metadata_errors="replace")  # a damaged tag must not stop decoding
    except (av.FFmpegError, OSError) as err:
        raise VideoError(f"cannot open {_q(p)}: not a readable video file ({_reason(err)})") from err


def _video_stream(container: av.container.InputContainer, path: PathLike) -> av.VideoStream:
    streams = container.streams.video
    if streams and streams[0].codec_context is None:  # a codec FFmpeg has no decoder for, or a torn header
        container.close()
        raise VideoError(f"cannot open {_q(path)}: its video stream has no decoder (unknown codec or damaged header)")
    if not streams or streams[0].codec_context.name in _NOT_VIDEO_CODECS:
        container.close()
        if streams:
            raise VideoError(f"cannot open {_q(path)}: not a video file (it reads as text)")
        raise VideoError(f"{_q(path)} has no video stream")
    stream = streams[0]
    _check_size(stream.codec_context.width or 0, stream.codec_context.height or 0, path, container)
    # The header's size is checked above, but a stream may grow mid-way (a second SPS, a
    # concatenated stream): FFmpeg's own limit stops the decoder from allocating such a
    # frame at all (checked in ff_get_buffer / ff_set_dimensions). It leaves room for the
    # decoder's stride alignment; _packet_frames turns a refusal into a VideoError.
    stream.codec_context.options = {"max_pixels": str(_decoder_max_pixels())}
    # Two frame threads: decoding is ~40 % of pass 1, and frame threading halves it at
    # 640x360 and 1080p (single H.264 slices leave slice threads idle). Each frame thread
    # keeps its own per-macroblock tables, allocated for a new SPS before max_pixels
    # refuses the frame (a 16000x16000 switch measured +210 MB with 3 frame threads, +1.25
    # GB with 16), so the count is fixed at 2, not one per core.
    stream.thread_type = "FRAME"
    stream.codec_context.thread_count = DECODER_THREADS
    return stream


#: Decoder frame threads (bounded: see _video_stream).
DECODER_THREADS = 2


def _decoder_max_pixels() -> int:
    """FFmpeg's ``max_pixels`` for our decoders: :data:`MAX_PIXELS` plus 1 % for the decoder's
    stride alignment (it checks the aligned width), so no frame within the limit is refused."""
    return MAX_PIXELS + MAX_PIXELS // 100


def _check_size(width: int, height: int, path: PathLike, container=None) -> None:
    """Refuse frames above :data:`MAX_PIXELS` (from the header, before decoding)."""
    if width * height > MAX_PIXELS:
        if container is not None:
            container.close()
        raise VideoError(f"{_q(path)} has {width}x{height} frames, more than the limit of "
                         f"{MAX_PIXELS:,} pixels (8K UHD, 7680x4320)")


def _check_decoder_size(stream, path: PathLike) -> None:
    """Refuse a stream whose decoder switched to frames above :data:`MAX_PIXELS` mid-way.

    The decoder itself refused to allocate them (``max_pixels``); its context still says
    which size the stream asked for.
    """
    context = stream.codec_context
    width, height = context.width or 0, context.height or 0
    if width * height > MAX_PIXELS:
        raise VideoError(f"{_q(path)} changes to {width}x{height} frames mid-stream, more than the limit of "
                         f"{MAX_PIXELS:,} pixels (8K UHD, 7680x4320)")


def _packet_frames(container, stream, path: PathLike, errors: list[BaseException], counts: dict[str, int]
                   ) -> Iterator[av.VideoFrame]:
    """Demux and decode like ffmpeg: skip packets that do not decode, flush at the end.

    The first error met is appended to ``errors``; ``counts["bad_packets"]`` counts the
    skipped packets, ``counts["demux_stopped"]`` is 1 when the container ended early (an
    error, or fewer packets than its index lists: a truncated mp4 whose moov survived) and
    ``counts["corrupt_frames"]`` counts frames the decoder flagged as concealed errors.
    Raises ``VideoError`` if the stream grows above :data:`MAX_PIXELS` mid-way.
    """
    packets = container.demux(stream)
    n_packets = 0
    while True:
        try:
            packet = next(packets)
        except StopIteration:  # the demuxer's own flush packet came last
            if stream.frames and n_packets < stream.frames:  # the index lists more than the file holds
                counts["demux_stopped"] = 1
                errors.append(OSError(f"{n_packets} of the {stream.frames} packets its index lists"))
            break
        except (av.FFmpegError, OSError) as err:  # truncated or damaged container: flush what is buffered
            counts["demux_stopped"] = 1
            errors.append(err)
            packet = None
        if packet is not None and packet.size:
            n_packets += 1
        try:
            frames = stream.decode(packet)
        except (av.FFmpegError, OSError) as err:  # a damaged packet: skip it, as ffmpeg does
            _check_decoder_size(stream, path)  # or a frame too large to allocate
            counts["bad_packets"] += 1
            if not errors:  # keep the first cause; later ones are usually its echoes
                errors.append(err)
            frames = []
        _check_decoder_size(stream, path)
        for frame in frames:
            if frame.is_corrupt:
                counts["corrupt_frames"] += 1
            yield frame
        if packet is None:
            break


#: Damage warnings already logged (path, text): a file is decoded two or three times per run.
_WARNED: set[tuple[str, str]] = set()


def _warn_damage(path: PathLike, n: int, errors: list[BaseException], counts: dict[str, int]) -> None:
    parts = []
    if counts["bad_packets"]:
        parts.append(f"skipped {counts['bad_packets']} damaged packet(s)")
    if counts["corrupt_frames"]:
        parts.append(f"concealed errors in {counts['corrupt_frames']} frame(s)")
    if counts["demux_stopped"]:
        parts.append("the file ends early")
    if not parts:
        return
    reason = f" ({_reason(errors[0])})" if errors else ""
    text = f"{os.fspath(path)} is damaged: {', '.join(parts)}{reason}; decoded {n} frame(s)"
    if (os.fspath(path), text) not in _WARNED:
        _WARNED.add((os.fspath(path), text))
        log.warning("%s", text)


def _decode(container, stream, path: PathLike, max_frames: int | None = None
            ) -> Iterator[tuple[av.VideoFrame, int]]:
    """``(frame, rotation)`` pairs, every frame at the first frame's size and rotation.

    Raises ``VideoError`` if nothing decodes (or the first frame is above :data:`MAX_PIXELS`);
    damage in a file that does decode is logged once as a warning.
    """
    n, size, rotation = 0, None, 0
    errors: list[BaseException] = []
    counts = {"bad_packets": 0, "demux_stopped": 0, "corrupt_frames": 0}
    frames = _packet_frames(container, stream, path, errors, counts)
    try:
        while max_frames is None or n < max_frames:
            try:
                frame = next(frames)
            except StopIteration:
                if n == 0:
                    reason = f": {_reason(errors[0])}" if errors else ""
                    raise VideoError(f"{_q(path)} has no decodable video frames{reason}") from None
                _warn_damage(path, n, errors, counts)
                break
            _check_size(frame.width, frame.height, path)  # every frame, before any conversion
            if size is None:
                size = (frame.width, frame.height)
                rotation = _normalise_rotation(getattr(frame, "rotation", 0))
            elif (frame.width, frame.height) != size:  # a mid-stream size change: scale like ffmpeg
                frame = frame.reformat(width=size[0], height=size[1])
            n += 1
            yield frame, rotation
    finally:
        frames.close()
        container.close()


def _to_bgr(frame: av.VideoFrame, rotation: int) -> np.ndarray:
    image = frame.to_ndarray(format="bgr24")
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
        stream (e.g. audio only), a video of which no frame decodes, a non-regular file
        (FIFO, device), or frames larger than :data:`MAX_PIXELS`.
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
    first, rotation = next(frames)
    frames.close()  # closes the container
    width, height = first.width, first.height
    if rotation in (90, 270):
        width, height = height, width
    return VideoInfo(width=width, height=height, rotation=rotation, **info)


#: 8-bit formats whose first plane is the luma image itself (gray needs no conversion).
_LUMA_FIRST = ("yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p", "nv12", "nv21", "gray")


def _to_small_gray(frame: av.VideoFrame, rotation: int, max_side: int) -> np.ndarray:
    scale = min(1.0, max_side / max(frame.width, frame.height))
    w, h = max(2, round(frame.width * scale)), max(2, round(frame.height * scale))
    if frame.format.name in _LUMA_FIRST:  # the Y plane as it is, resized by OpenCV: ~25 % faster than swscale
        plane = frame.planes[0]
        luma = np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)[:frame.height, :frame.width]
        image = luma if (w, h) == (frame.width, frame.height) else cv2.resize(luma, (w, h),
                                                                             interpolation=cv2.INTER_AREA)
    else:
        image = frame.reformat(width=w, height=h, format="gray", interpolation="AREA").to_ndarray()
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
    return (_to_small_gray(frame, rotation, max_side)
            for frame, rotation in _decode(container, stream, path, max_frames))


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
        As :func:`probe_video`; also when no frame decodes. Damaged packets are skipped and
        a truncated file only ends the iteration early (see the module docstring).
    """
    if max_frames is not None and max_frames < 0:
        raise ValueError(f"max_frames must be >= 0, got {max_frames}")
    container = _open_input(path)
    stream = _video_stream(container, path)
    return (_to_bgr(frame, rotation) for frame, rotation in _decode(container, stream, path, max_frames))


#: FFmpeg's AVCOL_RANGE_UNSPECIFIED: decoded (and converted by swscale) as TV range.
_AVCOL_RANGE_UNSPECIFIED = 0


def yuv420_passthrough(path: PathLike) -> bool:
    """Whether :func:`iter_yuv420_frames` may feed :meth:`VideoWriter.write_yuv420` directly.

    True when the first frame decodes as 8-bit yuv420p tagged BT.709, TV (or unspecified)
    range, with an even size and no rotation: exactly what :class:`VideoWriter` writes, so
    warping the planes as they are skips a YUV -> BGR -> YUV round trip (which also darkens
    luma by ~1.6 levels through swscale's rounding). Anything else takes the BGR path.
    """
    container = _open_input(path)
    stream = _video_stream(container, path)
    frames = _decode(container, stream, path, max_frames=1)
    first, rotation = next(frames)
    frames.close()  # closes the container
    return (first.format.name == "yuv420p" and first.colorspace == _AVCOL_BT709 and rotation == 0
            and first.color_range in (_AVCOL_RANGE_UNSPECIFIED, _AVCOL_RANGE_MPEG)
            and first.width % 2 == 0 and first.height % 2 == 0)


def iter_yuv420_frames(path: PathLike, *, max_frames: int | None = None) -> Iterator[np.ndarray]:
    """Decoded frames as I420 arrays of shape (H * 3 / 2, W), no colour conversion.

    The buffer holds the Y plane (H, W), then the U and V planes (H/2, W/2 each), back to
    back (PyAV's layout). Use only where :func:`yuv420_passthrough` says so (no rotation is
    applied here).
    """
    if max_frames is not None and max_frames < 0:
        raise ValueError(f"max_frames must be >= 0, got {max_frames}")
    container = _open_input(path)
    stream = _video_stream(container, path)
    return (frame.to_ndarray() if frame.format.name == "yuv420p" else frame.reformat(format="yuv420p").to_ndarray()
            for frame, _ in _decode(container, stream, path, max_frames))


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


#: Sample rates the AAC encoder takes; a transcoded track at another rate is resampled to 48 kHz.
_AAC_RATES = (96000, 88200, 64000, 48000, 44100, 32000, 24000, 22050, 16000, 12000, 11025, 8000, 7350)


def _can_copy(stream: av.AudioStream, container_format: str) -> bool:
    """Whether ``container_format`` takes ``stream``'s packets as they are.

    Decided by writing a header with that stream into memory: the container's codec list
    alone is not enough (mov lists Opus but refuses it when the header is written).
    """
    try:
        probe = av.open(io.BytesIO(), "w", format=container_format)
    except (av.FFmpegError, ValueError):
        return False
    try:
        probe.add_stream_from_template(stream)
        probe.start_encoding()
        return True
    except (av.FFmpegError, ValueError, TypeError):
        return False
    finally:
        try:
            probe.close()
        except (av.FFmpegError, ValueError):
            pass


@dataclass
class _AudioTrack:
    """One source audio stream and its output stream (a remux, or an AAC transcode)."""

    source: av.AudioStream
    out: av.AudioStream
    transcode: bool
    samples: int = 0  # samples encoded so far (transcode)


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
        Size of the frames passed to :meth:`write`, and of the file: an odd width or height
        is encoded as H.264 4:4:4 (see the module docstring), an even one as 4:2:0.
    crf : int
        libx264 constant rate factor (lower = better; 18 is visually near-lossless).
    preset : str
        libx264 speed preset.
    audio_from : str or os.PathLike, optional
        Copy every audio stream of this file (up to the video's duration): each remuxed as
        is when the output container takes its codec, otherwise transcoded to AAC. A file
        without audio is fine (no audio is written).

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
        #: yuv420p (the widely playable 4:2:0) needs an even size; 4:4:4 stores any size.
        self.pix_fmt = "yuv420p" if self.width % 2 == 0 and self.height % 2 == 0 else "yuv444p"
        self.frames_written = 0
        self._closed = False
        self._out = self._audio_src = None
        self._tracks: dict[int, _AudioTrack] = {}
        self._pending = None
        directory, name = os.path.split(os.path.abspath(self.path))
        ext = os.path.splitext(name)[1]
        if os.path.isdir(self.path):
            raise VideoError(f"cannot write {_q(path)}: it is a directory")
        try:  # FFmpeg picks the muxer from the name: an extension-less target gets a .mp4 temp
            self._tmp = os.fspath(temp_path(self.path if ext else self.path + ".mp4"))
        except OSError as err:
            raise VideoError(f"cannot write {_q(path)}: {_reason(err)} (in '{directory}')") from err
        try:
            self._format = CONTAINER_FORMATS.get(ext.lower(), "mp4")
            self._out = av.open(self._tmp, "w", format=self._format)
            self._video = self._out.add_stream("libx264", rate=self.fps)
            self._video.width, self._video.height = self.width, self.height
            self._video.pix_fmt = self.pix_fmt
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
        if audio_from is None:
            return
        self._audio_src = _open_input(audio_from)
        # A stream without a decoder (unknown codec, torn header) can be neither copied safely
        # nor transcoded: it is left out.
        sources = [a for a in self._audio_src.streams.audio if a.codec_context is not None]
        if not sources:
            self._audio_src.close()
            self._audio_src = None
            return
        for a_in in sources:
            if _can_copy(a_in, self._format):
                out = self._out.add_stream_from_template(a_in)
                transcode = False
            else:  # e.g. Opus into .mov, PCM A-law into .mp4: AAC plays everywhere
                rate = a_in.codec_context.sample_rate or 48000
                out = self._out.add_stream("aac", rate=rate if rate in _AAC_RATES else 48000)
                out.layout = "mono" if a_in.codec_context.channels == 1 else "stereo"
                transcode = True
            if a_in.metadata.get("language"):  # keep each track's language tag
                out.metadata["language"] = a_in.metadata["language"]
            self._tracks[a_in.index] = _AudioTrack(a_in, out, transcode)
        # Output frame 0 is the source's first video frame: shift the audio by its start.
        video = self._audio_src.streams.video
        start = video[0].start_time if video else None
        self._audio_shift = float(start * video[0].time_base) if start else 0.0
        self._audio_packets = self._audio_src.demux(*sources)

    def _pump_audio(self, until_s: float, final: bool = False) -> None:
        """Mux source audio packets that start before ``until_s`` seconds of output."""
        while self._tracks:
            packet, self._pending = self._pending, None
            if packet is None:
                try:
                    packet = next(self._audio_packets, None)
                except av.FFmpegError:  # damaged audio tail: keep what we have
                    packet = None
            if packet is None:
                break
            ts = packet.pts if packet.pts is not None else packet.dts
            if ts is None:  # the demuxer's empty flush packets
                continue
            if float(ts * packet.time_base) - self._audio_shift >= until_s:
                if final:
                    break
                self._pending = packet
                return
            self._emit_audio(packet)
        if final and self._tracks:
            for track in self._tracks.values():
                if track.transcode:
                    self._out.mux(track.out.encode(None))
            self._tracks = {}

    def _emit_audio(self, packet: av.Packet) -> None:
        track = self._tracks.get(packet.stream.index)
        if track is None:
            return
        if not track.transcode:
            if self._audio_shift:
                shift = round(self._audio_shift / packet.time_base)
                packet.pts = None if packet.pts is None else packet.pts - shift
                packet.dts = None if packet.dts is None else packet.dts - shift
            packet.stream = track.out
            self._out.mux(packet)
            return
        try:
            frames = packet.decode()
        except av.FFmpegError:  # a damaged audio packet: skip it
            return
        for frame in frames:
            frame.pts, frame.time_base = track.samples, Fraction(1, frame.sample_rate)
            track.samples += frame.samples
            self._out.mux(track.out.encode(frame))

    # -- video ---------------------------------------------------------------------------
    def write(self, frame: np.ndarray) -> None:
        """Append one BGR uint8 frame of shape (height, width, 3)."""
        if self._closed:
            raise ValueError("write() on a closed VideoWriter")
        image = np.asarray(frame)
        if image.dtype != np.uint8 or image.shape != (self.height, self.width, 3):
            raise ValueError(f"expected a uint8 frame of shape {(self.height, self.width, 3)}, "
                             f"got {image.dtype} {image.shape}")
        # from_numpy_buffer wraps the array without a copy (from_ndarray copied 6 MB per
        # 1080p frame); reformat reads it before returning.
        video_frame = av.VideoFrame.from_numpy_buffer(np.ascontiguousarray(image), format="bgr24").reformat(
            format=self.pix_fmt, dst_colorspace="ITU709", dst_color_range="MPEG")
        self._encode(video_frame)

    def write_yuv420(self, frame: np.ndarray) -> None:
        """Append one I420 frame, shape (height * 3 / 2, width), already BT.709 TV range.

        The layout of :func:`iter_yuv420_frames`; width and height must be even.
        """
        if self._closed:
            raise ValueError("write_yuv420() on a closed VideoWriter")
        image = np.asarray(frame)
        if (self.width % 2 or self.height % 2 or image.dtype != np.uint8
                or image.shape != (self.height * 3 // 2, self.width)):
            raise ValueError(f"expected an even-sized uint8 I420 frame of shape {(self.height * 3 // 2, self.width)}, "
                             f"got {image.dtype} {image.shape}")
        self._encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="yuv420p"))

    def _encode(self, video_frame: av.VideoFrame) -> None:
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
            release_temp(self._tmp)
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
        release_temp(self._tmp)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def trim_video(src: PathLike, dst: PathLike, *, max_frames: int | None, crf: int = 12,
               size: tuple[int, int] | None = None) -> None:
    """The first ``max_frames`` frames of ``src`` (None: all) re-encoded (near-lossless) into
    ``dst``, so every method of a comparison sees exactly the same frames.

    The same call always writes the same bytes: x264's macroblock tree (``mbtree``) is off,
    because in this x264 it reads memory it never wrote, so its output followed the heap's
    leftovers (two trims of one clip in one busy process differed in 135 of 150 frames; a
    run with ``MALLOC_PERTURB_`` set differs too). ``size`` ``(width, height)`` scales the frames
    first: oriented like the clip (a portrait clip gets ``(height, width)``), scaled to cover
    it with the aspect ratio kept, and centre-cropped to exactly that size.
    """
    info = probe_video(src)
    width, height = info.width, info.height
    if size is not None:
        width, height = (int(v) for v in size)
        if width <= 0 or height <= 0:
            raise ValueError(f"size must be positive, got {size}")
        if (info.height > info.width) != (height > width):  # keep the clip's orientation
            width, height = height, width
    scale = max(width / info.width, height / info.height)
    cover = (max(width, round(info.width * scale)), max(height, round(info.height * scale)))
    x0, y0 = (cover[0] - width) // 2, (cover[1] - height) // 2
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    with VideoWriter(dst, fps=info.fps_fraction, width=width, height=height, crf=crf) as writer:
        writer._video.options = {**writer._video.options, "x264-params": "mbtree=0"}  # before the first frame
        for frame in iter_frames(src, max_frames=max_frames):
            if (width, height) != (info.width, info.height):
                frame = cv2.resize(frame, cover, interpolation=interpolation)[y0:y0 + height, x0:x0 + width]
            writer.write(frame)
