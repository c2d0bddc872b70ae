"""The stabilizer's option defaults and bounds, as plain numbers (no imports: the CLI's
``--help`` and its checks read them without loading the stabilizer)."""

#: Smallest crop ratio ``--crop auto`` may choose (:func:`pipeline.stabilizer.planner.choose_crop`
#: picks the knee of the clip's residual-shake curve; this bound only caps strong shake).
DEFAULT_MIN_CROP = 0.8
#: Smallest crop ratio, fixed or ``auto``'s ``min_crop``: below it the window is under a
#: tenth of each side (a 10x upscale of a few pixels), not a stabilized video.
MIN_CROP_RATIO = 0.1
#: ``--lookahead auto`` on a file plans the whole clip (the best plan; measured on the real
#: clips, a 2 s lookahead leaves up to 1.6x its shake on short clips) while its frames fit
#: this many MiB of decoded planes (a 640x360 clip up to ~50 s, 1080p up to ~5.5 s); a
#: longer clip is planned with the longest lookahead that fits, never less than:
BUFFER_MB = 512
#: ``--rolling-shutter``: ``"auto"`` estimates the camera's readout on the first 2 s and
#: rectifies each row only where a readout explains the row bands' motions and the wobble it
#: would undo is large enough to see (:mod:`pipeline.stabilizer.shutter`); a global-shutter
#: clip comes out exactly as with ``"off"``.
DEFAULT_ROLLING_SHUTTER = "auto"
#: Seconds of video a frame waits for, at least, before it is decided on a long file.
DEFAULT_LOOKAHEAD_S = 2.0
#: The same for a live stream (standard input): the delay a viewer sees.
LIVE_LOOKAHEAD_S = 1.0
#: Seconds of a live lookahead kept for the frame's own trip (demux, motion, warp, encode,
#: mux): the planner waits for the rest, so a frame leaves within its lookahead plus one
#: frame of arriving (that trip measured 0.07-0.14 s at 640x360 on 2 cores).
LIVE_TRIP_S = 0.15
