"""Writing H.264: atomically to a file, or as a stream to a pipe; with the input's other streams.

:class:`VideoWriter` takes BGR frames (:meth:`~VideoWriter.write`) or planes in a
:class:`~pipeline.core.video_io.PlaneLayout` (:meth:`~VideoWriter.write_planes`), each with
its presentation time if the caller has one (a variable frame rate, frames lost to damage:
the input's timing is kept). Audio and subtitle streams come from a
:class:`~pipeline.core.video_io.VideoReader`'s side streams (read in the same pass) or from
another file (``audio_from``): remuxed where the container takes the codec, audio
transcoded to AAC where it does not (downmixed to stereo beyond 8 channels), a subtitle
the container cannot hold left out with a warning. The title, other container tags and
chapters are copied.
"""

from __future__ import annotations

import io
import logging
import os
from dataclasses import dataclass
from fractions import Fraction

import av
import numpy as np

from pipeline.core.atomic import release_temp, temp_path
from pipeline.core.errors import VideoError
from pipeline.core.video_io.common import (
    CONTAINER_FORMATS,
    STREAM_FORMATS,
    ColourTags,
    PathLike,
    PlaneLayout,
    local_url,
    plane_layout,
    quoted,
    reason,
)

log = logging.getLogger("pipeline.core.video_io")

#: Sample rates the AAC encoder takes; a transcoded track at another rate is resampled to 48 kHz.
_AAC_RATES = (96000, 88200, 64000, 48000, 44100, 32000, 24000, 22050, 16000, 12000, 11025, 8000, 7350)
#: Most channels FFmpeg's AAC encoder writes (7.1); more are downmixed to stereo.
_AAC_MAX_CHANNELS = 8
#: Container tags that describe the old file's muxer, not its content: not copied.
_MUXER_TAGS = {"encoder", "major_brand", "minor_version", "compatible_brands", "creation_time", "duration"}
#: A copied packet this far (s) behind the last one of its stream is a clock that started again.
RESTART_S = 0.5
#: Time base of the output video (ticks per second) for containers that keep any timestamp.
_FINE_TIME_BASE = Fraction(1, 90000)


def _can_copy(stream, container_format: str) -> bool:
    """Whether ``container_format`` takes ``stream``'s packets as they are (a file with that
    stream written into memory, header and trailer: the codec list alone is not enough; mov
    lists Opus but refuses it, mp4 takes 16-channel PCM in the header and refuses it at the end)."""
    if (stream.type == "audio" and container_format in ("mp4", "mov")
            and (stream.codec_context.channels or 0) > _AAC_MAX_CHANNELS):
        return False  # mp4 / mov name no layout beyond 7.1: refused at the trailer, after the whole run
    try:
        probe = av.open(io.BytesIO(), "w", format=container_format)
    except (av.FFmpegError, ValueError):
        return False
    try:
        probe.add_stream_from_template(stream)
        probe.start_encoding()
        probe.close()  # the trailer too: mp4 refuses a 16-channel PCM layout only there
        return True
    except (av.FFmpegError, ValueError, TypeError):
        try:
            probe.close()
        except (av.FFmpegError, ValueError):
            pass
        return False


@dataclass
class _Track:
    """One source stream and its output stream (a remux, or an AAC transcode)."""

    source: object
    out: object
    transcode: bool
    resampler: object = None
    samples: int = 0
    packets: int = 0
    damaged: int = 0
    offset_s: float = 0.0  # added after the source's clock started again
    last_s: float | None = None


class _FileSide:
    """The audio streams of another file, demuxed on demand (``audio_from``)."""

    def __init__(self, path: PathLike):
        from pipeline.core.video_io.reader import _open_input

        self._container = _open_input(path)
        self.streams = [a for a in self._container.streams.audio if a.codec_context is not None]
        video = self._container.streams.video
        start = video[0].start_time if video else None  # output frame 0 is the first video frame
        self.shift_s = float(start * video[0].time_base) if start else 0.0
        self._packets = self._container.demux(*self.streams) if self.streams else iter(())
        self.finished = not self.streams

    def take(self) -> list:
        out = []
        for _ in range(64):  # a bounded batch; called again until the writer has what it needs
            try:
                packet = next(self._packets, None)
            except (av.FFmpegError, OSError):  # damaged audio tail: keep what we have
                packet = None
            if packet is None:
                self.finished = True
                break
            if packet.dts is not None:
                out.append(packet)
        return out

    def close(self) -> None:
        self._container.close()


class VideoWriter:
    """Write an H.264 video, atomically, optionally with another source's audio and subtitles.

    Parameters
    ----------
    path : str, os.PathLike or a writable binary stream
        A file: the container follows the extension (.mp4, .mkv, .mov, .avi, .nut; anything
        else is mp4), written to ``.<name>.partial-XXXX<ext>`` beside it and moved onto
        ``path`` only by a clean :meth:`close` / ``with`` exit. A stream (standard output
        for ``-``): Matroska unless ``container_format`` says ``"nut"``, written as it goes
        and flushed after every frame (live use).
    fps : float or Fraction
        Nominal frame rate (the stream's rate tag, and the frame duration when a frame comes
        without a time).
    width, height : int
        Display size of the frames.
    layout : PlaneLayout, optional
        What :meth:`write_planes` takes (default: :func:`plane_layout` of the size, 8 bits).
    colour : ColourTags, optional
        The tags the planes carry (default BT.709 TV range, what :meth:`write` converts to).
    sar : Fraction
        Sample aspect ratio to record (1: square pixels).
    crf, preset, tune : libx264's quality, speed preset and tune (``"zerolatency"`` for live).
    side : SideStreams, optional
        A :class:`~pipeline.core.video_io.reader.SideStreams` (the reader's audio and
        subtitles, demuxed in the same pass).
    audio_from : str or os.PathLike, optional
        Copy every audio stream of this file instead.
    metadata, chapters : container tags and chapters to copy.
    x264_params : extra libx264 options (``"mbtree=0"``: the same bytes on every run).

    Raises
    ------
    VideoError
        The output directory does not exist or is not writable, ``audio_from`` cannot be
        read, or the container cannot be set up with these streams.
    """

    def __init__(self, path, *, fps: float | Fraction, width: int, height: int, crf: int = 18,
                 preset: str = "veryfast", tune: str | None = None, layout: PlaneLayout | None = None,
                 colour: ColourTags | None = None, sar: Fraction | float = 1, side=None,
                 audio_from: PathLike | None = None, metadata: dict | None = None, chapters: list | None = None,
                 container_format: str | None = None, x264_params: str | None = None):
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"width and height must be positive, got {width}x{height}")
        self.stream_output = hasattr(path, "write") and not isinstance(path, (str, bytes, os.PathLike))
        self._stream = path if self.stream_output else None
        self.path = "-" if self.stream_output else os.fspath(path)
        self.fps = _as_fraction(fps)
        self.width, self.height = int(width), int(height)
        self.layout = layout or plane_layout(self.width, self.height)
        if (self.layout.width, self.layout.height) != (self.width, self.height):
            raise ValueError(f"layout {self.layout} does not match {width}x{height}")
        self.pix_fmt = self.layout.pix_fmt
        self.colour = colour or ColourTags()
        self.frames_written = 0
        self.notes: list[str] = []
        self._closed = False
        self._out = self._side = None
        self._owned_side = None
        self._tracks: dict[int, _Track] = {}
        self._held: list = []  # side packets not yet due
        self._last_pts = -1
        self._end_s = 0.0
        self._tmp = None
        try:  # a signal from the temp file's creation on still removes it
            if self.stream_output:
                self._format = container_format if container_format in STREAM_FORMATS else "matroska"
            else:
                self._format = container_format or CONTAINER_FORMATS.get(os.path.splitext(self.path)[1].lower(),
                                                                         "mp4")
                self._tmp = self._temp_target()
            self._open(path, crf, preset, tune, sar, x264_params)
            if audio_from is not None:
                self._owned_side = _FileSide(audio_from)
                side = self._owned_side
            self._setup_side(side)
            self._copy_tags(metadata, chapters)
            self._out.start_encoding()  # every stream's setup fails here, before any frame
        except BaseException as err:
            self.abort()
            if isinstance(err, (av.FFmpegError, OSError)):
                raise VideoError(f"cannot write {quoted(self.path)}: {reason(err)}") from err
            raise

    def _temp_target(self) -> str:
        directory, name = os.path.split(os.path.abspath(self.path))
        if os.path.isdir(self.path):
            raise VideoError(f"cannot write {quoted(self.path)}: it is a directory")
        if os.path.exists(self.path) and not os.path.isfile(self.path):
            raise VideoError(f"cannot write {quoted(self.path)}: it exists and is not a regular file (a FIFO or "
                             "device is never replaced; write a stream with '-o -')")
        ext = os.path.splitext(name)[1]
        try:  # FFmpeg picks the muxer from the name: an extension-less target gets a .mp4 temp
            return os.fspath(temp_path(self.path if ext else self.path + ".mp4"))
        except OSError as err:
            raise VideoError(f"cannot write {quoted(self.path)}: {reason(err)} (in '{directory}')") from err

    def _open(self, path, crf: int, preset: str, tune: str | None, sar, x264_params: str | None) -> None:
        if self.stream_output:
            options = {"flush_packets": "1"}
            if self._format == "matroska":
                options["cluster_time_limit"] = "0"  # one cluster per frame: nothing waits in the muxer
            self._out = av.open(path, "w", format=self._format, container_options=options)
        else:
            self._out = av.open(local_url(self._tmp), "w", format=self._format)
        self._cfr = self._format == "avi"  # AVI stores a constant frame rate only
        self._time_base = 1 / self.fps if self._cfr else _FINE_TIME_BASE
        self._video = self._out.add_stream("libx264", rate=self.fps)
        self._video.width, self._video.height = self.width, self.height
        self._video.pix_fmt = self.pix_fmt
        context = self._video.codec_context
        c = self.colour
        context.colorspace, context.color_primaries, context.color_trc = c.colorspace, c.primaries, c.transfer
        context.color_range = c.range
        context.time_base = self._time_base
        # per-frame arithmetic in floats and ticks (Fractions cost ~0.3 ms a frame)
        self._tick_s = float(self._time_base)
        self._frame_ticks = max(1, round(float((1 / self.fps) / self._time_base)))
        sar = Fraction(sar) if sar else Fraction(1)
        if sar != 1:
            context.sample_aspect_ratio = sar
            self._video.sample_aspect_ratio = sar
        options = {"crf": str(crf), "preset": str(preset)}
        if tune:
            options["tune"] = str(tune)
        if x264_params:
            options["x264-params"] = str(x264_params)
        self._video.options = options
        # x264's own threads: all cores but the two the stabilizer's other stages keep busy
        # (at least 2). Measured at 640x360 on 2 cores: 3 threads (x264's auto) cost 0.5 CPU s
        # more per 300 frames than 2, for no gain in wall time.
        context.thread_type, context.thread_count = "AUTO", encoder_threads()

    def _copy_tags(self, metadata: dict | None, chapters: list | None) -> None:
        for key, value in (metadata or {}).items():
            if key.lower() not in _MUXER_TAGS and value:
                self._out.metadata[key] = value
        if chapters:
            try:
                self._out.set_chapters(chapters)
            except (av.FFmpegError, AttributeError, TypeError, ValueError):
                self.notes.append(f"{len(chapters)} chapter(s) not kept by the {self._format} container")

    # -- side streams (audio, subtitles) -----------------------------------------------------
    def _setup_side(self, side) -> None:
        if side is None:
            return
        self._side = side
        for source in side.streams:
            if source.type == "subtitle":
                if _can_copy(source, self._format):
                    self._tracks[source.index] = _Track(source, self._out.add_stream_from_template(source), False)
                else:
                    self.notes.append(f"subtitle stream {source.index} ({source.codec_context.name if source.codec_context else '?'}) "
                                      f"not kept: the {self._format} container cannot hold it")
                continue
            if _can_copy(source, self._format):
                out, transcode, resampler = self._out.add_stream_from_template(source), False, None
            else:  # e.g. Opus into .mov, PCM A-law into .mp4: AAC plays everywhere
                rate = source.codec_context.sample_rate or 48000
                rate = rate if rate in _AAC_RATES else 48000
                channels = source.codec_context.channels or 2
                layout = "mono" if channels == 1 else ("stereo" if channels > _AAC_MAX_CHANNELS or channels == 2
                                                       else source.codec_context.layout.name)
                if channels > _AAC_MAX_CHANNELS:
                    self.notes.append(f"audio stream {source.index}: {channels} channels downmixed to stereo "
                                      f"(AAC holds at most {_AAC_MAX_CHANNELS})")
                out = self._out.add_stream("aac", rate=rate)
                out.layout = layout
                resampler = av.AudioResampler(format="fltp", layout=layout, rate=rate)
                transcode = True
            if source.metadata.get("language"):  # keep each track's language tag
                out.metadata["language"] = source.metadata["language"]
            self._tracks[source.index] = _Track(source, out, transcode, resampler)

    def _pump_side(self, until_s: float, final: bool = False) -> None:
        """Mux side packets that start before ``until_s`` seconds of output (all, at the end,
        that start before the video's end)."""
        if self._side is None or not self._tracks:
            return
        # A reader's side holds what it demuxed so far; a file's is pulled until a packet at or
        # beyond until_s shows up (or, at the end, until it runs out).
        while True:
            fresh = self._side.take()
            self._held.extend(fresh)
            if not isinstance(self._side, _FileSide) or self._side.finished or not fresh:
                break
            if not final and any((self._packet_s(p) or 0.0) >= until_s for p in fresh):
                break
        keep = []
        for packet in self._held:
            t = self._packet_s(packet)
            if t is None:
                continue
            if t < until_s:
                self._emit(packet, t)
            elif not final:
                keep.append(packet)
        self._held = keep
        if final:
            for track in self._tracks.values():
                if track.transcode:
                    self._flush_transcode(track)
            self._audio_notes()
            self._tracks = {}

    def _packet_s(self, packet) -> float | None:
        ts = packet.pts if packet.pts is not None else packet.dts
        if ts is None or packet.time_base is None:
            return None
        return float(ts * packet.time_base) - self._side.shift_s

    def _emit(self, packet, t: float) -> None:
        track = self._tracks.get(packet.stream.index)
        if track is None:
            return
        if t < 0 and not track.transcode and packet.stream.type == "subtitle":
            return
        track.packets += 1
        if not track.transcode:
            if packet.stream.type == "audio":
                self._check_audio(packet, track)
            t_out = t + track.offset_s
            if track.last_s is not None and t_out < track.last_s - RESTART_S:
                # the source's clock started again (recordings joined): follow on, as the video does
                step = float(packet.duration * packet.time_base) if packet.duration else 0.02
                track.offset_s += track.last_s + step - t_out
                t_out = track.last_s + step
            track.last_s = t_out
            shift = round((self._side.shift_s - track.offset_s) / packet.time_base)
            if shift:
                packet.pts = None if packet.pts is None else packet.pts - shift
                packet.dts = None if packet.dts is None else packet.dts - shift
            packet.stream = track.out
            self._out.mux(packet)
            return
        try:
            frames = packet.decode()
        except (av.FFmpegError, ValueError):  # a damaged audio packet: skip it
            track.damaged += 1
            return
        for frame in frames:
            frame.pts = None
            for out_frame in track.resampler.resample(frame):
                out_frame.pts, out_frame.time_base = track.samples, Fraction(1, out_frame.sample_rate)
                track.samples += out_frame.samples
                self._out.mux(track.out.encode(out_frame))

    def _check_audio(self, packet, track: _Track) -> None:
        """Decode a copied audio packet only to see whether it is sound (damaged or random
        audio is copied as it is, like ``ffmpeg -c copy``, but said so)."""
        try:
            packet.decode()
        except (av.FFmpegError, ValueError):
            track.damaged += 1

    def _audio_notes(self) -> None:
        for track in self._tracks.values():
            if track.damaged:
                done = "skipped" if track.transcode else "copied as they are"
                self.notes.append(f"audio stream {track.source.index}: {track.damaged} of {track.packets} packet(s) "
                                  f"do not decode ({done}): the sound is damaged there")

    def _flush_transcode(self, track: _Track) -> None:
        for out_frame in track.resampler.resample(None):
            out_frame.pts, out_frame.time_base = track.samples, Fraction(1, out_frame.sample_rate)
            track.samples += out_frame.samples
            self._out.mux(track.out.encode(out_frame))
        self._out.mux(track.out.encode(None))

    def _note_once(self, text: str) -> None:
        if text not in self.notes:
            self.notes.append(text)

    # -- video -------------------------------------------------------------------------------
    def write(self, frame: np.ndarray, time_s: float | None = None) -> None:
        """Append one BGR uint8 frame of shape (height, width, 3), shown at ``time_s``."""
        self._check_open()
        image = np.asarray(frame)
        if image.dtype != np.uint8 or image.shape != (self.height, self.width, 3):
            raise ValueError(f"expected a uint8 frame of shape {(self.height, self.width, 3)}, "
                             f"got {image.dtype} {image.shape}")
        # from_numpy_buffer wraps the array without a copy; reformat reads it before returning.
        video_frame = av.VideoFrame.from_numpy_buffer(np.ascontiguousarray(image), format="bgr24").reformat(
            format=self.pix_fmt, dst_colorspace="ITU709", dst_color_range="MPEG")
        self._encode(video_frame, time_s)

    def write_planes(self, planes: np.ndarray, time_s: float | None = None, duration_s: float | None = None) -> None:
        """Append one frame in :attr:`layout` (shape ``layout.shape``, its dtype), shown at
        ``time_s`` for ``duration_s`` (default one frame of the nominal rate)."""
        self._check_open()
        image = np.asarray(planes)
        if image.dtype != self.layout.dtype or image.shape != self.layout.shape:
            what = "I420" if self.pix_fmt == "yuv420p" else self.pix_fmt
            raise ValueError(f"expected a {np.dtype(self.layout.dtype).name} {what} frame of shape "
                             f"{self.layout.shape}, got {image.dtype} {image.shape}")
        image = np.ascontiguousarray(image)
        # 8-bit I420 is wrapped without a copy (x264 copies the picture in while encoding it)
        make = av.VideoFrame.from_numpy_buffer if self.pix_fmt == "yuv420p" else av.VideoFrame.from_ndarray
        self._encode(make(image, format=self.pix_fmt), time_s, duration_s)

    def write_yuv420(self, frame: np.ndarray, time_s: float | None = None) -> None:
        """Append one 8-bit I420 frame of shape (height * 3 / 2, width) (even sizes)."""
        self._check_open()
        if self.pix_fmt != "yuv420p":
            raise ValueError(f"expected an even-sized uint8 I420 frame of shape "
                             f"{(self.height * 3 // 2, self.width)}; this writer takes {self.pix_fmt}")
        self.write_planes(frame, time_s)

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError("write on a closed VideoWriter")

    def _encode(self, video_frame: av.VideoFrame, time_s: float | None, duration_s: float | None = None) -> None:
        frame_ticks, tick = self._frame_ticks, self._tick_s
        if duration_s is not None and duration_s > 0 and not self._cfr:
            frame_ticks = max(1, round(duration_s / tick))
        if time_s is None or self._cfr:
            pts = self.frames_written * frame_ticks
        else:
            pts = max(round(float(time_s) / tick), self._last_pts + 1)
        video_frame.pts, video_frame.time_base = pts, self._time_base
        video_frame.duration = frame_ticks
        c = self.colour
        video_frame.colorspace, video_frame.color_range = c.colorspace, c.range
        try:
            self._out.mux(self._video.encode(video_frame))
            if self.stream_output:
                self._flush_stream()
            self.frames_written += 1
            self._last_pts = pts
            self._end_s = (pts + frame_ticks) * tick
            self._pump_side(self._end_s)
        except (av.FFmpegError, OSError) as err:
            raise VideoError(f"cannot write {quoted(self.path)}: {reason(err)}") from err

    def _flush_stream(self) -> None:
        """Hand what the muxer wrote to the pipe now (a live viewer waits for it)."""
        flush = getattr(self._stream, "flush", None)
        if flush is not None:
            flush()

    def close(self) -> None:
        """Flush, finish the file and move it onto ``path``. Idempotent."""
        if self._closed:
            return
        try:
            if self.frames_written == 0:
                raise ValueError(f"no frames were written to {quoted(self.path)}")
            self._out.mux(self._video.encode(None))
            self._pump_side(self._end_s, final=True)
            self._out.close()
            if self._tmp is not None:
                os.replace(self._tmp, self.path)
                release_temp(self._tmp)
        except (av.FFmpegError, OSError) as err:
            self.abort()
            raise VideoError(f"cannot write {quoted(self.path)}: {reason(err)}") from err
        except BaseException:
            self.abort()
            raise
        self._closed = True
        self._close_side()
        for note in self.notes:
            log.warning("%s: %s", self.path, note)

    def _close_side(self) -> None:
        if self._owned_side is not None:
            self._owned_side.close()
            self._owned_side = None

    def abort(self) -> None:
        """Discard the partial output; an existing file at ``path`` is left untouched.

        A stream output is closed as it stands (what was written stays written).
        """
        if self._closed:
            return
        self._closed = True
        try:
            try:
                if self._out is not None:
                    self._out.close()
            except Exception:  # already broken; the file is deleted anyway
                pass
            self._close_side()
        finally:  # even if a second signal lands in the close above
            if self._tmp is not None:
                try:
                    os.unlink(self._tmp)
                except FileNotFoundError:
                    pass
                release_temp(self._tmp)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def encoder_threads() -> int:
    """libx264 threads: ``max(2, cores - 2)``."""
    return max(2, (os.cpu_count() or 2) - 2)


def _as_fraction(fps: float | Fraction) -> Fraction:
    rate = fps if isinstance(fps, Fraction) else Fraction(fps).limit_denominator(1001)
    if rate <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return rate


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
    import cv2

    from pipeline.core.video_io.reader import iter_frames, probe_video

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
    with VideoWriter(dst, fps=info.fps_fraction, width=width, height=height, crf=crf,
                     x264_params="mbtree=0") as writer:
        for frame in iter_frames(src, max_frames=max_frames):
            if (width, height) != (info.width, info.height):
                frame = cv2.resize(frame, cover, interpolation=interpolation)[y0:y0 + height, x0:x0 + width]
            writer.write(frame)


def codec_roundtrip(frames, *, codec: str = "mpeg4", quantiser: int = 14, fps: int = 30) -> "np.ndarray":
    """``frames`` encoded with a lossy ``codec`` at a fixed ``quantiser`` and decoded back, in memory.

    The codec damage of cheap cameras and old phones, for test beds: MPEG-4 Part 2 at a
    coarse quantiser (10: ~250 kbit/s for a dark 480x270 clip) leaves 8x8 blocks and ringing
    that stay fixed to the screen while the scene moves. A fixed quantiser (``qmin = qmax``)
    and one thread, so the same frames give the same output.

    Parameters
    ----------
    frames : (N, H, W, 3) uint8 BGR clip, even H and W.
    codec : an FFmpeg encoder name with MPEG-style quantisers (``"mpeg4"``, ``"mpeg2video"``...).
    quantiser : 2 (fine) to 31 (coarse).

    Returns
    -------
    (N, H, W, 3) uint8 BGR.
    """
    import io

    clip = np.asarray(frames)
    if clip.ndim != 4 or clip.shape[-1] != 3 or clip.dtype != np.uint8 or clip.shape[1] % 2 or clip.shape[2] % 2:
        raise ValueError(f"expected an (N, H, W, 3) uint8 clip of even size, got {clip.dtype} {clip.shape}")
    buf = io.BytesIO()
    with av.open(buf, "w", format="avi") as out:
        stream = out.add_stream(codec, rate=fps)
        stream.width, stream.height, stream.pix_fmt = clip.shape[2], clip.shape[1], "yuv420p"
        stream.options = {"qmin": str(int(quantiser)), "qmax": str(int(quantiser))}
        stream.codec_context.thread_count = 1
        for image in clip:
            out.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")))
        out.mux(stream.encode(None))
    buf.seek(0)
    with av.open(buf, "r") as src:
        decoded = [f.to_ndarray(format="bgr24") for f in src.decode(video=0)]
    if len(decoded) != len(clip):
        raise VideoError(f"{codec} round trip returned {len(decoded)} of {len(clip)} frames")
    return np.stack(decoded)
