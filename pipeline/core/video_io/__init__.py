"""Reading and writing video (PyAV): the only package that touches containers.

Conventions
-----------
- Frames crossing this package's boundary are **BGR uint8 arrays of shape (H, W, 3),
  C-contiguous** (OpenCV channel order), with two fast paths named as such: grayscale
  uint8 ``(h, w)`` frames already downscaled for the motion estimators
  (:func:`iter_gray_frames`, :meth:`DecodedFrame.gray`), and **planes** in a
  :class:`PlaneLayout` (I420 ``(H * 3/2, W)`` for even 8-bit video, 10-bit I420 as uint16,
  4:4:4 ``(3, H, W)`` for odd sizes) that carry the decoded picture to the warp and the
  encoder with no colour conversion: the output keeps the input's colour tags (BT.709,
  BT.2020 PQ, unspecified, full range) and its exact levels.
- Local paths are always opened as files (:func:`~pipeline.core.video_io.common.local_url`):
  ``cache:b.mp4`` is the file of that name, never FFmpeg's cache protocol. A pipe is read
  only when the caller passes a stream (standard input for ``-``); a FIFO named as a path
  is refused, as is any other non-regular file.
- Sizes are *display* sizes: rotation metadata (the display matrix a phone writes) is
  applied while decoding, so a portrait clip stored as 850x478 with a 90 degree tag is
  yielded as upright 478x850 frames, the way ffmpeg's autorotate shows it. The pixel aspect
  ratio (SAR) is read, turned with the picture, and written to the output.
- Time: every frame keeps its presentation time (:class:`~pipeline.core.video_io.reader.FrameClock`):
  a variable frame rate, or frames lost to damage, stay in place against the sound.
  Broken timestamps are repaired with a warning: a reversal or a missing one gets the
  previous time plus a frame, a jump of more than ten seconds is closed.
- Errors the user caused (a missing, unreadable or non-video file, an unwritable output
  directory) raise :class:`pipeline.core.errors.VideoError` with a one-line message naming the
  file; no raw ``av`` or ``OSError`` exception escapes for bad input. Programming errors
  (a frame of the wrong shape or dtype) raise ``ValueError``.
- A truncated or damaged file is decoded as far as it goes, the way ffmpeg does: a packet
  that does not decode is skipped, a frame the decoder patched up (concealed errors) is
  kept, and a container that ends early (a demuxing error, fewer packets than an mp4 index
  lists, or frames that stop well before the duration the header states) ends the video
  after the frames still buffered in the decoder. Any of these is logged as one warning per
  file (``<path> is damaged: ...``). Only a file of which no frame decodes raises ``VideoError``.
- Limits: a frame larger than :data:`MAX_PIXELS` (8K UHD, 7680 x 4320 = 33.2 MP) is refused
  with ``VideoError``: the header's size before anything is decoded, and every later frame
  too, since a stream may switch size mid-way. FFmpeg's decoder is opened with
  ``max_pixels`` so such a frame is never even allocated. A stream whose frame size changes
  mid-way (within the limit) is scaled to its first frame's size (as ffmpeg does); the
  first frame's rotation applies to all frames. The best video stream is read (ffmpeg's
  choice, never cover art).
- :class:`VideoWriter` writes H.264 (libx264) at exactly the frames' size: 4:2:0 for even
  sizes (every player and browser decodes it), 4:4:4 for odd ones (4:2:0 cannot store an
  odd side), 10 bits where the input had more than 8. Audio and subtitle streams are
  remuxed where the container takes them, audio transcoded to AAC where it does not;
  container tags (the title) and chapters are copied. Output to a file is atomic: a
  temporary file in the target directory replaces the target only on a clean close.
"""

from pipeline.core.errors import VideoError
from pipeline.core.video_io.common import (
    CONTAINER_FORMATS,
    MAX_PIXELS,
    STREAM_FORMATS,
    ColourTags,
    PathLike,
    PlaneLayout,
    VideoInfo,
    frame_size_even,
    local_url,
    plane_layout,
    same_file,
)
from pipeline.core.video_io.reader import (
    DECODER_THREADS,
    DecodedFrame,
    FrameClock,
    SideStreams,
    VideoReader,
    count_frames,
    iter_frames,
    iter_gray_frames,
    iter_planes,
    iter_yuv420_frames,
    is_stream,
    probe_video,
    yuv420_passthrough,
)
from pipeline.core.video_io.writer import VideoWriter, codec_roundtrip, trim_video

__all__ = ["VideoError", "CONTAINER_FORMATS", "MAX_PIXELS", "STREAM_FORMATS", "ColourTags", "PathLike", "PlaneLayout", "VideoInfo",
           "frame_size_even", "local_url", "plane_layout", "same_file", "DECODER_THREADS", "DecodedFrame",
           "FrameClock", "SideStreams", "is_stream", "VideoReader", "count_frames", "iter_frames", "iter_gray_frames", "iter_planes",
           "iter_yuv420_frames", "probe_video", "yuv420_passthrough", "VideoWriter", "codec_roundtrip", "trim_video"]
