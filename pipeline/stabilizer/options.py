"""The stabilizer's option defaults and bounds, as plain numbers (no imports: the CLI's
``--help`` and its checks read them without loading the stabilizer)."""

#: Smallest crop ratio ``--crop auto`` may choose (:func:`pipeline.stabilizer.planner.choose_crop`
#: picks the knee of the clip's residual-shake curve; this bound only caps strong shake).
DEFAULT_MIN_CROP = 0.8
#: Smallest crop ratio, fixed or ``auto``'s ``min_crop``: below it the window is under a
#: tenth of each side (a 10x upscale of a few pixels), not a stabilized video.
MIN_CROP_RATIO = 0.1
#: Seconds of video a file's frame waits for before it is decided (``--lookahead auto``).
DEFAULT_LOOKAHEAD_S = 2.0
#: The same for a live stream (standard input): the delay a viewer sees.
LIVE_LOOKAHEAD_S = 1.0
