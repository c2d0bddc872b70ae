"""Reading a video once: one demux, the video decoded in order, the other streams kept.

:class:`VideoReader` is the one way in. It opens a local file (always as a file, never as
an FFmpeg protocol URL) or a binary stream (a pipe), picks the best video stream (as
ffmpeg does), decodes its first frame to learn the display size and rotation, and then
yields every frame once, in order, with its presentation time. When asked, packets of
the audio and subtitle streams are kept on the side for a :class:`VideoWriter` to mux,
so a pipe can be read once for picture and sound alike.
"""

from __future__ import annotations

import collections
import logging
import os
import threading
from collections.abc import Iterator
from fractions import Fraction

import av
import cv2
import numpy as np

from pipeline.core.errors import VideoError
from pipeline.core.video_io import common
from pipeline.core.video_io.common import (
    AVCOL_BT709,
    AVCOL_RANGE_JPEG,
    AVCOL_RANGE_MPEG,
    ColourTags,
    PathLike,
    PlaneLayout,
    VideoInfo,
    check_size,
    local_url,
    plane_layout,
    quoted,
    reason,
)

log = logging.getLogger("pipeline.core.video_io")

#: "Video" codecs of demuxers that accept any text file (ffmpeg's tty demuxer renders text).
_NOT_VIDEO_CODECS = {"ansi", "bintext", "xbin", "idf"}
#: cv2.rotate codes that apply a counter-clockwise display rotation of 90/180/270 degrees.
_APPLY_ROTATION = {90: cv2.ROTATE_90_COUNTERCLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_CLOCKWISE}
#: Decoder threads. The stabilizer decodes in a stage of its own beside the motion, warp and
#: encode stages, so one thread is enough and cheapest (measured at 640x360: 2 frame threads
#: cost 0.4 CPU s more per 300 frames and made the run slower); each frame thread would also
#: keep its own per-macroblock tables, allocated for a new SPS before max_pixels refuses the
#: frame (+210 MB with 3 threads for a 16000x16000 switch).
DECODER_THREADS = 1
#: A forward timestamp jump longer than this (seconds, and than JUMP_FRAMES frame durations)
#: is a broken timestamp, not a pause: it is closed to one frame duration. Shorter gaps
#: (frames lost to damage, a variable frame rate) are kept, so sound stays in sync.
JUMP_S, JUMP_FRAMES = 10.0, 100
#: The step a repeated or reversed timestamp is moved to after the previous frame's (s).
MIN_STEP_S = 0.001
#: A timestamp this many frame durations behind the previous one is a clock that starts
#: again (recordings joined back to back), not a frame out of order.
RESTART_FRAMES = 4
#: How much of a stream (a pipe) FFmpeg reads before it says what the stream holds: the
#: defaults (5 MB, 5 s) would hold a live picture back by seconds; Matroska, NUT and
#: MPEG-TS headers say it in far less.
STREAM_PROBE = {"probesize": "500000", "analyzeduration": "500000"}
#: 8-bit formats whose first plane is the luma image itself (gray needs no conversion).
_LUMA_FIRST = ("yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p", "nv12", "nv21", "gray")
#: Formats whose memory layout is a PlaneLayout's as they are (full range ones tagged so).
_AS_LAYOUT = {"yuv420p": "yuv420p", "yuvj420p": "yuv420p", "yuv444p": "yuv444p", "yuvj444p": "yuv444p",
              "yuv420p10le": "yuv420p10le"}
#: Damage warnings already logged (path, text): a file may be read more than once per run.
_WARNED: set[tuple[str, str]] = set()


def _normalise_rotation(degrees: float | None) -> int:
    return int(round(float(degrees or 0) / 90.0)) * 90 % 360


def _decoder_max_pixels() -> int:
    """FFmpeg's ``max_pixels`` for our decoders: the limit plus 1 % for the decoder's stride
    alignment (it checks the aligned width), so no frame within the limit is refused."""
    return common.MAX_PIXELS + common.MAX_PIXELS // 100


def is_stream(source) -> bool:
    """Whether ``source`` is a binary stream (a pipe) rather than a path."""
    return hasattr(source, "read") and not isinstance(source, (str, bytes, os.PathLike))


def source_name(source) -> str:
    """How messages name a source: its path, or ``-`` (standard input) for a stream."""
    return "-" if is_stream(source) else os.fspath(source)


def _open_input(source) -> av.container.InputContainer:
    if is_stream(source):
        try:  # a live stream: decide on its format from its first half second, not five
            return av.open(source, "r", metadata_errors="replace", options=dict(STREAM_PROBE))
        except (av.FFmpegError, OSError) as err:
            raise VideoError(f"cannot read the input stream: not a readable video ({reason(err)})") from err
    p = os.fspath(source)
    if not os.path.exists(p):
        raise VideoError(f"{quoted(p)} not found")
    if os.path.isdir(p):
        raise VideoError(f"{quoted(p)} is a directory, not a video file")
    if not os.path.isfile(p):  # a FIFO blocks in open(), a device never ends
        raise VideoError(f"{quoted(p)} is not a regular file (read a pipe as '-')")
    try:
        return av.open(local_url(p), metadata_errors="replace")  # a damaged tag must not stop decoding
    except (av.FFmpegError, OSError) as err:
        raise VideoError(f"cannot open {quoted(p)}: not a readable video file ({reason(err)})") from err


def _pick_video_stream(container, name: str) -> av.VideoStream:
    """The stream ffmpeg would pick (the highest resolution), never cover art; decodable."""
    streams = [s for s in container.streams.video if not (s.disposition & av.stream.Disposition.attached_pic)]
    if not streams:
        container.close()
        raise VideoError(f"{quoted(name)} has no video stream")
    # ffmpeg's own rule for video: the highest resolution (the first of equals)
    stream = max(streams, key=lambda s: ((s.codec_context.width or 0) * (s.codec_context.height or 0)
                                         if s.codec_context is not None else -1, -s.index))
    if stream.codec_context is None:  # a codec FFmpeg has no decoder for, or a torn header
        container.close()
        raise VideoError(f"cannot open {quoted(name)}: its video stream has no decoder (unknown codec or damaged header)")
    if stream.codec_context.name in _NOT_VIDEO_CODECS:
        container.close()
        raise VideoError(f"cannot open {quoted(name)}: not a video file (it reads as text)")
    check_size(stream.codec_context.width or 0, stream.codec_context.height or 0, name, container)
    # The header's size is checked above, but a stream may grow mid-way (a second SPS, a
    # concatenated stream): FFmpeg's own limit stops the decoder from allocating such a frame.
    stream.codec_context.options = {"max_pixels": str(_decoder_max_pixels())}
    stream.thread_type = "FRAME"
    stream.codec_context.thread_count = DECODER_THREADS
    return stream


def _median(values) -> float:
    """The median of a few floats, as ``np.median`` gives it (the mean of the middle two of an
    even count), in plain Python: ~15x cheaper for the clock's 31 steps, twice a frame."""
    ordered = sorted(values)
    mid = len(ordered) // 2
    return float(ordered[mid] if len(ordered) % 2 else (ordered[mid - 1] + ordered[mid]) / 2)


class FrameClock:
    """Presentation times of the decoded frames, in seconds from the first one, repaired.

    Times are the frames' own timestamps, so a variable frame rate and frames lost to
    damage keep their place against the sound. Three things are repaired, each reported once
    in :attr:`notes` (but the first): a missing timestamp gets the previous one plus a frame duration, one
    that does not advance (repeated or reversed) is put :data:`MIN_STEP_S` after the
    previous one, and a forward jump of more than :data:`JUMP_S`
    seconds (and :data:`JUMP_FRAMES` frames) is closed to one frame duration. The frame
    duration is the median of the recent intervals (the nominal rate before any).
    """

    def __init__(self, nominal_s: float):
        self.nominal_s = float(nominal_s) if nominal_s > 0 else 1 / 30
        self.origin_s: float | None = None
        self._last: float | None = None
        self._offset = 0.0  # seconds taken out by closed jumps
        self._steps: collections.deque[float] = collections.deque(maxlen=31)
        self.notes: list[str] = []
        self.index = -1
        self._median: float | None = None

    @property
    def frame_s(self) -> float:
        if self._median is None:  # the median of the recent steps, recomputed only when they change
            self._median = _median(self._steps) if self._steps else self.nominal_s
        return self._median

    def time(self, stamp_s: float | None) -> float:
        self.index += 1
        if self.origin_s is None:
            self.origin_s = 0.0 if stamp_s is None else stamp_s
            self._last = 0.0
            return 0.0
        step = self.frame_s
        t = None if stamp_s is None else stamp_s - self.origin_s - self._offset
        if t is None:  # an elementary stream (raw H.264) has none: the nominal rate, as ffmpeg does
            t = self._last + step
        elif t < self._last - RESTART_FRAMES * step:
            # the clock starts again (two recordings back to back): the next one follows on
            self.notes.append(f"the timestamps start again at frame {self.index} ({t - self._last:+.1f} s): "
                              "joined on after the frames before")
            self._offset += t - (self._last + step)
            t = self._last + step
        elif t <= self._last:
            # a repeated or reversed stamp: just after the previous frame, as ffprobe's best
            # effort timestamp does (a frame's worth would push the rest of the clip late)
            if "do not advance" not in " ".join(self.notes):
                self.notes.append(f"timestamps do not advance at frame {self.index} (re-timed)")
            t = self._last + MIN_STEP_S
        elif t - self._last > max(JUMP_S, JUMP_FRAMES * step):
            gap = t - self._last
            self.notes.append(f"a timestamp jump of {gap:.1f} s after frame {self.index - 1} was closed")
            self._offset += gap - step
            t = self._last + step
        else:
            self._steps.append(t - self._last)
            self._median = None
        self._last = t
        return t


class SideStreams:
    """The audio and subtitle streams of a reader, and their packets demuxed so far.

    The reader appends packets as it meets them; a :class:`VideoWriter` takes them
    (:meth:`take`) and muxes them beside the video. ``shift_s`` is the time of the first
    video frame, which becomes the output's zero.
    """

    def __init__(self, streams: list):
        self.streams = streams
        self.shift_s = 0.0
        self.finished = False
        self._packets: collections.deque = collections.deque()
        self._lock = threading.Lock()

    def put(self, packet) -> None:
        with self._lock:
            self._packets.append(packet)

    def take(self) -> list:
        with self._lock:
            out = list(self._packets)
            self._packets.clear()
        return out


class DecodedFrame:
    """One decoded frame: its index, presentation time and conversions (all upright).

    The conversions run where they are called (the reader's thread in the stabilizer):
    :meth:`planes` in the reader's :class:`PlaneLayout`, :meth:`bgr` (BT.709-aware BGR,
    uint8) and :meth:`gray` (small grayscale for the motion estimators).
    """

    __slots__ = ("index", "time_s", "_frame", "_rotation", "_layout", "_tags_kept")

    def __init__(self, index: int, time_s: float, frame: av.VideoFrame, rotation: int, layout: PlaneLayout):
        self.index, self.time_s = index, time_s
        self._frame, self._rotation, self._layout = frame, rotation, layout

    def planes(self) -> np.ndarray:
        f, layout = self._frame, self._layout
        target = layout.pix_fmt
        if _AS_LAYOUT.get(f.format.name) != target:
            f = f.reformat(format=target, **_rgb_to_yuv_args(f))
        arr = f.to_ndarray()
        return rotate_planes(arr, self._rotation, layout) if self._rotation else np.ascontiguousarray(arr)

    def bgr(self) -> np.ndarray:
        image = self._frame.to_ndarray(format="bgr24")
        if self._rotation:
            image = cv2.rotate(image, _APPLY_ROTATION[self._rotation])
        return np.ascontiguousarray(image)

    def gray(self, max_side: int) -> np.ndarray:
        return _to_small_gray(self._frame, self._rotation, max_side)

    def release(self) -> None:
        self._frame = None


def _rgb_to_yuv_args(frame: av.VideoFrame) -> dict:
    """swscale's target matrix when the source is not YUV (RGB, palette, gray): BT.709 TV range."""
    name = frame.format.name
    if name.startswith(("yuv", "nv", "yuyv", "uyvy")):
        return {}
    return {"dst_colorspace": "ITU709", "dst_color_range": "MPEG"}


def rotate_planes(arr: np.ndarray, rotation: int, layout: PlaneLayout) -> np.ndarray:
    """Rotate each plane of a stored (not yet upright) frame counter-clockwise by ``rotation``.

    ``layout`` is the *display* layout (its width and height are the upright frame's).
    """
    code = _APPLY_ROTATION[rotation]
    if layout.chroma == "444":
        return np.ascontiguousarray(np.stack([cv2.rotate(p, code) for p in arr]))
    sw, sh = (layout.height, layout.width) if rotation in (90, 270) else (layout.width, layout.height)
    out = np.empty(layout.shape, dtype=arr.dtype)
    y = cv2.rotate(arr[:sh], code)
    out[:layout.height] = y
    chroma = arr[sh:].reshape(2, sh // 2, sw // 2)
    flat = out[layout.height:].reshape(-1)
    n = (layout.width // 2) * (layout.height // 2)
    for k in range(2):
        flat[k * n:(k + 1) * n] = cv2.rotate(np.ascontiguousarray(chroma[k]), code).reshape(-1)
    return out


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


def _nominal_rate(stream) -> Fraction:
    """The stream's frame rate: its average, unless that is far from the base rate FFmpeg
    guessed (a broken timestamp spreads an hour over a few frames: 25/3001 fps)."""
    average, base = stream.average_rate, stream.base_rate or stream.guessed_rate
    if base and 1 <= base <= 240 and (not average or not base / 2 <= average <= base * 2):
        return Fraction(base)
    return Fraction(average or base or 30)


def _bits(frame: av.VideoFrame) -> int:
    try:
        return max(c.bits for c in frame.format.components)
    except (AttributeError, ValueError):
        return 8


class VideoReader:
    """One video, read once.

    Parameters
    ----------
    source : a local path (always opened as a file, whatever its name looks like) or a
        readable binary stream (a pipe: standard input for ``-``).
    side_streams : keep the packets of the audio and subtitle streams (:attr:`side`) for a
        :class:`~pipeline.core.video_io.VideoWriter`, demuxed in the same pass as the video.

    Attributes
    ----------
    info : :class:`VideoInfo` (from the header and the first frame).
    layout : :class:`PlaneLayout` of :meth:`DecodedFrame.planes`.
    colour : the colour tags planes of this layout carry (the input's own, or BT.709 TV
        range where swscale converted from RGB).
    side : :class:`SideStreams` or None.

    Raises
    ------
    VideoError
        Missing path, a directory, a non-regular file (FIFO, device), a file that is not a
        video, no video stream, no decodable frame, frames above the size limit.
    """

    def __init__(self, source, *, side_streams: bool = False):
        self.name = source_name(source)
        self._stat = None if is_stream(source) else _identity(os.stat(os.fspath(source))) if os.path.exists(
            os.fspath(source)) else None
        self._container = container = _open_input(source)
        try:
            self._setup(container, side_streams)
        except BaseException:
            container.close()
            raise

    def _setup(self, container, side_streams: bool) -> None:
        self.stream = stream = _pick_video_stream(container, self.name)
        others = []
        if side_streams:
            others = [s for s in (*container.streams.audio, *container.streams.subtitles)
                      if s.codec_context is not None or s.type == "subtitle"]
        self.side = SideStreams(others) if side_streams else None
        self._errors: list[BaseException] = []
        self._counts = {"bad_packets": 0, "demux_stopped": 0, "corrupt_frames": 0}
        self._av_frames = self._packet_frames(container.demux(stream, *others))
        rate = _nominal_rate(stream)
        self.clock = FrameClock(1.0 / float(rate))
        self._index = 0
        self._closed = False
        try:
            first = next(self._av_frames)
        except StopIteration:
            why = f": {reason(self._errors[0])}" if self._errors else ""
            raise VideoError(f"{quoted(self.name)} has no decodable video frames{why}") from None
        check_size(first.width, first.height, self.name)
        self._first = first
        self._size = (first.width, first.height)
        self.rotation = _normalise_rotation(getattr(first, "rotation", 0))
        width, height = self._size if self.rotation in (0, 180) else self._size[::-1]
        bits = _bits(first)
        self.colour = self._colour_tags(first)
        # High-bit-depth planes only where 8 bits would lose the picture (HDR, BT.2020): a
        # 10-bit H.264 file plays in far fewer places (no browser, few phones).
        wide = self.colour.is_hdr or self.colour.primaries == 9
        self.layout = plane_layout(width, height, bits=bits if wide else 8)
        if stream.duration is not None and stream.time_base is not None:
            duration_s = float(stream.duration * stream.time_base)
        elif container.duration:
            duration_s = container.duration / av.time_base
        else:
            duration_s = None
        self._header_duration_s = duration_s
        sar = stream.sample_aspect_ratio or stream.codec_context.sample_aspect_ratio or Fraction(1)
        sar = Fraction(sar) if sar and sar > 0 else Fraction(1)
        if self.rotation in (90, 270):
            sar = 1 / sar
        first_s = None if first.pts is None or first.time_base is None else float(first.pts * first.time_base)
        if self.side is not None:
            self.side.shift_s = first_s or 0.0
        self.info = VideoInfo(
            path=self.name, width=width, height=height, fps=float(rate), fps_fraction=Fraction(rate),
            frame_count=int(stream.frames or 0), duration_s=duration_s, rotation=self.rotation,
            has_audio=bool(container.streams.audio), codec=stream.codec_context.name,
            pix_fmt=stream.codec_context.pix_fmt or "unknown", sar=sar, colour=self.colour, bits=bits,
            interlaced=bool(getattr(first, "interlaced_frame", False)),
            video_streams=len(container.streams.video), audio_streams=len(container.streams.audio),
            subtitle_streams=len(container.streams.subtitles),
            title=str(container.metadata.get("title", "") or ""))
        if self.info.interlaced:
            self.clock.notes.append("interlaced: deinterlaced (bwdif), written progressive")

    def _colour_tags(self, frame: av.VideoFrame) -> ColourTags:
        if _rgb_to_yuv_args(frame):  # converted by swscale to BT.709 TV range
            return ColourTags()
        full = frame.format.name.startswith("yuvj") or frame.color_range == AVCOL_RANGE_JPEG
        return ColourTags(colorspace=int(frame.colorspace), primaries=int(frame.color_primaries),
                          transfer=int(frame.color_trc), range=AVCOL_RANGE_JPEG if full else AVCOL_RANGE_MPEG)

    @property
    def container_metadata(self) -> dict:
        return dict(self._container.metadata)

    @property
    def chapters(self) -> list:
        try:
            return list(self._container.chapters())
        except (AttributeError, av.FFmpegError):
            return []

    # -- demux and decode -----------------------------------------------------------------
    def _packet_frames(self, packets) -> Iterator[av.VideoFrame]:
        """Demux and decode like ffmpeg: skip packets that do not decode, flush at the end."""
        stream, errors, counts = self.stream, self._errors, self._counts
        n_packets = 0
        while True:
            try:
                packet = next(packets)
            except StopIteration:  # the demuxer's own flush packet came last (decoded below)
                if stream.frames and n_packets < stream.frames and self._index_is_packets():
                    counts["demux_stopped"] = 1
                    errors.append(OSError(f"{n_packets} of the {stream.frames} packets its index lists"))
                if self.side is not None:
                    self.side.finished = True
                return
            except (av.FFmpegError, OSError) as err:  # truncated or damaged container: flush what is buffered
                counts["demux_stopped"] = 1
                errors.append(err)
                packet = None
            if packet is not None and packet.stream is not stream:
                if self.side is not None and packet.dts is not None:
                    self.side.put(packet)
                continue
            if packet is not None and packet.size:
                n_packets += 1
            try:
                frames = stream.decode(packet)
            except (av.FFmpegError, OSError) as err:  # a damaged packet: skip it, as ffmpeg does
                self._check_decoder_size()
                counts["bad_packets"] += 1
                if not errors:  # keep the first cause; later ones are usually its echoes
                    errors.append(err)
                frames = []
            self._check_decoder_size()
            for frame in frames:
                if frame.is_corrupt:
                    counts["corrupt_frames"] += 1
                yield frame
            if packet is None:
                if self.side is not None:
                    self.side.finished = True
                return

    def _index_is_packets(self) -> bool:
        """Whether the header's frame count is a packet count we can hold the file to: an mp4
        / mov index is; an AVI header counts chunks of its own (dropped and empty ones too)."""
        return self._container.format.name.split(",")[0] in ("mov", "mp4", "m4a", "3gp", "3g2", "mj2")

    def _check_decoder_size(self) -> None:
        context = self.stream.codec_context
        width, height = context.width or 0, context.height or 0
        if width * height > common.MAX_PIXELS:
            raise VideoError(f"{quoted(self.name)} changes to {width}x{height} frames mid-stream, more than the limit "
                             f"of {common.MAX_PIXELS:,} pixels (8K UHD, 7680x4320)")

    def frames(self, max_frames: int | None = None) -> Iterator[DecodedFrame]:
        """Every frame once, in order (:class:`DecodedFrame`); the container closes at the end
        (with side streams, when :meth:`close` is called: the writer may still mux their packets)."""
        if max_frames is not None and max_frames < 0:
            raise ValueError(f"max_frames must be >= 0, got {max_frames}")
        try:
            source = self._sized_frames()
            if self.info.interlaced:
                source = _deinterlaced(source, self.stream, self._size)
            for frame in source:
                if max_frames is not None and self._index >= max_frames:
                    break
                stamp = None if frame.pts is None or frame.time_base is None else float(frame.pts * frame.time_base)
                decoded = DecodedFrame(self._index, self.clock.time(stamp), frame, self.rotation, self.layout)
                self._index += 1
                yield decoded
            else:
                self._finish()  # only a stream read to its end can tell damage
        finally:
            if self.side is None:  # side packets may still be muxed: the owner closes us then
                self.close()

    def _sized_frames(self) -> Iterator[av.VideoFrame]:
        """The decoded frames (the first one kept from the probe), all at the first one's size."""
        if self._first is not None:
            frame, self._first = self._first, None
            yield frame
        for frame in self._av_frames:
            check_size(frame.width, frame.height, self.name)  # every frame, before any conversion
            if (frame.width, frame.height) != self._size:  # a mid-stream size change: scale like ffmpeg
                frame = frame.reformat(width=self._size[0], height=self._size[1])
            yield frame

    def _finish(self) -> None:
        """After the last frame: the file must be the one opened; one warning for damage,
        one for repaired timestamps."""
        self._check_unchanged()
        self._check_ends_early()
        _warn_damage(self.name, self._index, self._errors, self._counts)
        if self.clock.notes:
            text = f"{self.name}: {'; '.join(self.clock.notes)}"
            if (self.name, text) not in _WARNED:
                _WARNED.add((self.name, text))
                log.warning("%s", text)

    def _check_unchanged(self) -> None:
        """A file written over while it was read is a mix of two videos: refuse it. (One
        replaced by a new file under the same name is not: the open file is still the old
        one, read to its end as one snapshot.)"""
        if self._stat is None:
            return
        try:
            now = _identity(os.stat(self.name))
        except OSError:
            return  # removed or renamed: the open file is still whole
        if now[0] == self._stat[0] and now != self._stat:
            raise VideoError(f"{quoted(self.name)} changed while it was being read (size or time); "
                             "nothing was written")

    def _check_ends_early(self) -> None:
        """A container that stops well before the duration its header promises was cut off
        (a truncated Matroska file has no index to tell)."""
        if self._counts["demux_stopped"] or self._header_duration_s is None or self._index < 2:
            return
        if self.stream.duration is None and self.info.has_audio:
            return  # the container's duration may be the sound's
        covered = self.clock._last + self.clock.frame_s
        if covered + max(1.0, 3 * self.clock.frame_s) < self._header_duration_s - sum_closed(self.clock):
            self._counts["demux_stopped"] = 1
            self._errors.append(OSError(f"its frames end at {covered:.2f} s of the {self._header_duration_s:.2f} s "
                                        "its header states"))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._av_frames.close()
            self._container.close()

    def __enter__(self) -> "VideoReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _deinterlaced(frames: Iterator[av.VideoFrame], stream, size: tuple[int, int]) -> Iterator[av.VideoFrame]:
    """Interlaced frames made progressive (FFmpeg's bwdif, one frame per frame, times kept):
    a warp moves both fields of a frame together, so combing would show in the output."""
    graph = av.filter.Graph()
    source = graph.add_buffer(width=size[0], height=size[1], format=stream.codec_context.pix_fmt or "yuv420p",
                              time_base=stream.time_base)
    bwdif = graph.add("bwdif", "mode=send_frame:parity=auto:deint=interlaced")
    sink = graph.add("buffersink")
    source.link_to(bwdif)
    bwdif.link_to(sink)
    graph.configure()

    def drain():
        while True:
            try:
                yield graph.pull()
            except (av.BlockingIOError, av.EOFError):
                return

    for frame in frames:
        graph.push(frame)
        yield from drain()
    graph.push(None)
    yield from drain()


def _identity(st: os.stat_result) -> tuple[int, int, int, int]:
    """What says a file is still the one that was opened: device and inode, size, mtime."""
    return (st.st_dev * (1 << 40) + st.st_ino, st.st_size, st.st_mtime_ns, 0)


def sum_closed(clock: FrameClock) -> float:
    """Seconds a clock took out of the timeline by closing jumps."""
    return clock._offset


def _warn_damage(name: str, n: int, errors: list[BaseException], counts: dict[str, int]) -> None:
    parts = []
    if counts["bad_packets"]:
        parts.append(f"skipped {counts['bad_packets']} damaged packet(s)")
    if counts["corrupt_frames"]:
        parts.append(f"concealed errors in {counts['corrupt_frames']} frame(s)")
    if counts["demux_stopped"]:
        parts.append("the file ends early")
    if not parts:
        return
    why = f" ({reason(errors[0])})" if errors else ""
    text = f"{name} is damaged: {', '.join(parts)}{why}; decoded {n} frame(s)"
    if (name, text) not in _WARNED:
        _WARNED.add((name, text))
        log.warning("%s", text)


# -- the simple readers ----------------------------------------------------------------------

def probe_video(path: PathLike) -> VideoInfo:
    """Read a video's header and decode its first frame (size, rotation, colour).

    Raises
    ------
    VideoError
        As :class:`VideoReader`.
    """
    with VideoReader(path) as reader:
        return reader.info


def iter_frames(path: PathLike, *, max_frames: int | None = None) -> Iterator[np.ndarray]:
    """Decode a video frame by frame as BGR uint8 (H, W, 3), upright; streaming.

    The file is opened (and errors raised) when this function is called. Damaged packets
    are skipped and a truncated file only ends the iteration early.
    """
    if max_frames is not None and max_frames < 0:
        raise ValueError(f"max_frames must be >= 0, got {max_frames}")
    reader = VideoReader(path)
    return (f.bgr() for f in reader.frames(max_frames))


def iter_gray_frames(path: PathLike, *, max_side: int, max_frames: int | None = None) -> Iterator[np.ndarray]:
    """Like :func:`iter_frames` but grayscale uint8 (H', W') frames whose longer side is at
    most ``max_side`` (the motion estimators' fast path: the luma plane, resized)."""
    if max_frames is not None and max_frames < 0:
        raise ValueError(f"max_frames must be >= 0, got {max_frames}")
    reader = VideoReader(path)
    return (f.gray(max_side) for f in reader.frames(max_frames))


def iter_planes(path: PathLike, *, max_frames: int | None = None) -> Iterator[np.ndarray]:
    """Frames in the reader's :class:`PlaneLayout` (I420 for even 8-bit video), upright."""
    reader = VideoReader(path)
    return (f.planes() for f in reader.frames(max_frames))


def iter_yuv420_frames(path: PathLike, *, max_frames: int | None = None) -> Iterator[np.ndarray]:
    """Decoded frames as 8-bit I420 arrays of shape (H * 3 / 2, W) (Y, then U, then V)."""
    if max_frames is not None and max_frames < 0:
        raise ValueError(f"max_frames must be >= 0, got {max_frames}")
    reader = VideoReader(path)
    if reader.layout.pix_fmt != "yuv420p":
        reader.close()
        raise ValueError(f"{quoted(path)} is not warped as 8-bit 4:2:0 ({reader.layout.pix_fmt})")
    return (f.planes() for f in reader.frames(max_frames))


def yuv420_passthrough(path: PathLike) -> bool:
    """Whether the frames of ``path`` are carried as 8-bit I420 with BT.709 tags, exactly what
    the writer's default tags say (kept for callers of the two-array API)."""
    with VideoReader(path) as reader:
        c = reader.colour
        return (reader.layout.pix_fmt == "yuv420p" and c.colorspace == AVCOL_BT709
                and c.range in (0, AVCOL_RANGE_MPEG) and reader.rotation == 0)


def count_frames(path: PathLike) -> int:
    """Number of frames that really decode (demux + decode the whole file; may be slow)."""
    reader = VideoReader(path)
    return sum(1 for _ in reader.frames())
