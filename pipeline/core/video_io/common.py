"""What the reader and the writer share: the probed header, limits, paths, plane layouts."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from pipeline.core.errors import VideoError

PathLike = str | os.PathLike[str]

#: Output container per file extension; any other extension is written as mp4.
CONTAINER_FORMATS = {".mp4": "mp4", ".mkv": "matroska", ".mov": "mov", ".avi": "avi", ".nut": "nut"}
#: Containers a stream (``-o -``) may be written in: they need no seek back to finish a file.
STREAM_FORMATS = ("matroska", "nut")
#: Largest frame (width x height, display size) this package decodes: 8K UHD. Larger inputs
#: raise :class:`~pipeline.core.errors.VideoError` before any frame is decoded.
MAX_PIXELS = 7680 * 4320
#: FFmpeg's AVCOL_SPC/PRI/TRC_BT709, AVCOL_RANGE_MPEG (TV range) and AVCOL_RANGE_JPEG (full).
AVCOL_BT709, AVCOL_RANGE_UNSPECIFIED, AVCOL_RANGE_MPEG, AVCOL_RANGE_JPEG = 1, 0, 1, 2


@dataclass(frozen=True)
class ColourTags:
    """The four colour tags of a stream (FFmpeg's enum values; 2 = unspecified, range 0).

    Planes passed through untouched keep the input's tags, so a player shows the output
    the way it showed the input; planes converted from RGB are tagged BT.709 TV range.
    """

    colorspace: int = AVCOL_BT709
    primaries: int = AVCOL_BT709
    transfer: int = AVCOL_BT709
    range: int = AVCOL_RANGE_MPEG

    @property
    def is_hdr(self) -> bool:
        return self.transfer in (16, 18)  # SMPTE ST 2084 (PQ), ARIB STD-B67 (HLG)


@dataclass(frozen=True)
class PlaneLayout:
    """How a frame's planes lie in one array (the warp pass's representation).

    ``"yuv420p"``: Y (H, W), then U and V (H/2, W/2 each) back to back, shape (H * 3/2, W),
    FFmpeg's and PyAV's I420 layout; ``"yuv444p"``: shape (3, H, W). ``bits`` 8 (uint8) or
    10 (uint16, little endian: ``yuv420p10le``). Width and height are the display size.
    """

    pix_fmt: str
    width: int
    height: int

    @property
    def chroma(self) -> str:
        return "444" if self.pix_fmt.startswith("yuv444") else "420"

    @property
    def bits(self) -> int:
        return 10 if self.pix_fmt.endswith("10le") else 8

    @property
    def dtype(self) -> type:
        return np.uint16 if self.bits > 8 else np.uint8

    @property
    def shape(self) -> tuple[int, ...]:
        if self.chroma == "444":
            return (3, self.height, self.width)
        return (self.height * 3 // 2, self.width)


def plane_layout(width: int, height: int, *, bits: int = 8) -> PlaneLayout:
    """The layout frames of this size are warped in: 4:2:0 when both sides are even (what
    every player decodes), else 4:4:4 (4:2:0 H.264 cannot store an odd side); 10 bits for
    deeper inputs when 4:2:0 (PyAV has no 10-bit 4:4:4 arrays; those get 8 bits)."""
    if width % 2 == 0 and height % 2 == 0:
        return PlaneLayout("yuv420p10le" if bits > 8 else "yuv420p", width, height)
    return PlaneLayout("yuv444p", width, height)


@dataclass(frozen=True)
class VideoInfo:
    """What :func:`probe_video` knows about a video before decoding it all.

    ``width``/``height`` are the display size (rotation applied); ``frame_count`` comes from
    the container header and may be 0 (unknown) or wrong - use :func:`count_frames` for the
    number that really decodes. ``rotation`` is 0, 90, 180 or 270 (degrees counter-clockwise
    of the display matrix). ``sar`` is the sample (pixel) aspect ratio of the displayed
    frames (rotation applied; 1 for square pixels). ``colour`` the stream's colour tags,
    ``bits`` its bit depth, ``interlaced`` whether its first frame is interlaced.
    ``audio_streams`` / ``subtitle_streams`` count the streams beside the video.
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
    sar: Fraction = Fraction(1)
    colour: ColourTags = field(default_factory=ColourTags)
    bits: int = 8
    interlaced: bool = False
    video_streams: int = 1
    audio_streams: int = 0
    subtitle_streams: int = 0
    title: str = ""


def frame_size_even(width: int, height: int) -> tuple[int, int]:
    """The size yuv420p can store: ``width`` and ``height`` rounded up to even numbers."""
    return width + width % 2, height + height % 2


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether two paths name the same file (``os.path.samefile`` when both exist)."""
    if os.path.exists(a) and os.path.exists(b):
        return os.path.samefile(a, b)
    return os.path.realpath(a) == os.path.realpath(b)


def local_url(path: PathLike) -> str:
    """The URL FFmpeg opens for a local path: always its ``file`` protocol on the absolute
    path, so a name like ``cache:b.mp4``, ``concat:a.mp4|b.mp4`` or ``pipe:0.mp4`` is the
    file of that name and never a protocol."""
    return "file:" + os.path.abspath(os.fspath(path))


def quoted(path: PathLike) -> str:
    return f"'{os.fspath(path)}'"


def reason(err: BaseException) -> str:
    return getattr(err, "strerror", None) or str(err) or type(err).__name__


def check_size(width: int, height: int, path: PathLike, container=None) -> None:
    """Refuse frames above :data:`MAX_PIXELS` (from the header, before decoding)."""
    if width * height > MAX_PIXELS:
        if container is not None:
            container.close()
        raise VideoError(f"{quoted(path)} has {width}x{height} frames, more than the limit of "
                         f"{MAX_PIXELS:,} pixels (8K UHD, 7680x4320)")
