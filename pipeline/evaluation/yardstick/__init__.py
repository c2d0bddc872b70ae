"""The exact end-to-end yardstick: real frames moved along a known path, in bad weather.

A still of a real clip is filmed by a virtual camera whose every position is known: an
intended smooth path (a slow pan and a gentle zoom) plus hand shake (translation, roll and
a little zoom, band-limited, seeded). The frames are degraded in screen space (fog, rain,
snow, night), each method stabilizes the degraded video, and its output is compared with
the *intended* view of every frame. A perfect stabilizer shows the intended view up to a
fixed crop zoom, so what is left is exactly its residual shake.

Geometry (all 3x3 pixel maps in :mod:`pipeline.core.motion`'s convention)
--------------------------------------------------------------------------
- ``G_i``: still -> intended view of frame i (smooth);
- ``S_i``: intended view -> shaky frame i (the injected shake, a similarity about the centre);
- ``M_i``: shaky frame i -> output frame i (the method's warp);
- ``T_i = M_i @ S_i``: intended view -> output frame i, the only thing scored.

For our stabilizer ``M_i`` is ``plan.matrices[i]`` (exact). vid.stab does not report its
transforms, so its ``T_i`` is measured: the ``.trf`` detected on the degraded video is
replayed on a clean copy of the shaky frames (losslessly, :mod:`pipeline.evaluation.baselines`)
and each clean output is registered to the known clean intended view (DIS flow for a start,
then Gauss-Newton on the 4 similarity parameters at exact sub-pixel positions,
:func:`register_similarity`). The same registration run on our outputs agrees with the
analytic ``M_i @ S_i`` (``registration_check_px`` in the results: ~0.004 px RMS, < 0.01 px
worst at 480x270).

Frames are rendered at exact sub-pixel positions (cubic B-spline, :func:`render_exact`):
OpenCV's warps quantise positions to 1/32 px, which would put a ~0.02 px floor under an
"exact" measure. Only the night's motion-blurred sub-frames use OpenCV (their 1/64 px
error is far below the blur).

Measures per (scene, condition, method)
---------------------------------------
- ``shake_px``: RMS over frames and the 4 frame corners of the high-frequency part of the
  corner displacement ``T_i(q) - q``. High-pass = minus a centred moving average of
  :data:`HP_WINDOW` frames (0.5 s at 30 fps) whose window shrinks symmetrically at the ends
  (as :func:`pipeline.evaluation.metrics.residual_shake`), so a constant velocity has zero
  residual everywhere. A moving average, not a low-order fit, because a stabilizer may
  legitimately follow a smooth path other than the intended one (its smoother lags or
  cuts the pan's corner, the crop limiter eases in over 15 frames): a polynomial over 4 s
  would count those slow, invisible deviations as shake, the 0.5 s window does not, while
  hand shake (2-8 Hz, periods of 4-15 frames) passes. A perfect stabilizer scores 0 (our
  analytic path) or ~0.01 px (registration noise); the raw input ~ the injected amplitude.
- ``roll_deg``: RMS of the same high-pass of the rotation of ``T_i``.
- ``zoom``: mean scale of ``T_i`` (the crop zoom; 1 for the input).
- ``border``: fraction of output frames showing any border pixel, i.e. a pixel whose centre
  maps more than half a pixel outside the input frame: for ours from ``plan.matrices``, for
  vid.stab from its registered maps. ``border_mask`` (rows of the JSON) is vid.stab's own
  pixels: a white video with a black rim through the same transforms (vid.stab smears the
  edge ~10 px outward instead of painting black, so a plain white video would hide the
  border). It is conservative by under a pixel (a frame left unwarped samples the rim
  itself and counts), so it serves as the registration's valid mask and a cross-check
  (it flags every frame the registered maps flag), not as the score.

Conditions are designed to defeat a feature tracker (a yardstick everything passes
measures nothing); overlays live in screen space (:mod:`pipeline.core.degrade`, shared with
the affine benchmark) and are seeded; their names are the vocabulary's
(:mod:`pipeline.core.conditions`):

- ``normal`` (good weather by day: the clean render; ``clean`` is read as its alias);
- ``fog``: dense airlight veil (transmission ~0.1, denser at the top, slowly drifting wisps)
  plus a little sensor noise: contrast is crushed to a few grey levels, so corner and
  block-contrast detectors starve;
- ``rain``: many bright, semi-transparent motion-blurred streaks falling together;
- ``snow``: many bright flakes of several sizes drifting down together with gusts, under a
  bright veil: a tracker that locks onto them follows the snow, not the scene;
- ``night``: the scene (with lamps in it) given ~170x less light, motion-blurred by a 1/30 s
  exposure, shot and read noise (Poisson-Gaussian), gained 4x and gamma-encoded.

Run it with ``run_yardstick()`` (``synthstab yardstick``). Timing is not measured here.

Modules: :mod:`~pipeline.evaluation.yardstick.trajectory` (the known camera),
:mod:`~pipeline.evaluation.yardstick.rendering` (scenes, exact renders),
:mod:`~pipeline.evaluation.yardstick.conditions` (the weather),
:mod:`~pipeline.evaluation.yardstick.registration` (outputs registered to their intended view),
:mod:`~pipeline.evaluation.yardstick.measures` (what is measured, per method) and
:mod:`~pipeline.evaluation.yardstick.run` (the run and its tables); the names below are
re-exported here.
"""

from pipeline.evaluation.yardstick.conditions import CONDITIONS, render_condition, render_night, seen_shake
from pipeline.evaluation.yardstick.measures import (BORDER_TOLERANCE_PX, HP_WINDOW, VIDSTAB_OPTIONS,
                                                    border_from_matrices, measure_ours, measure_vidstab,
                                                    residual_measures)
from pipeline.evaluation.yardstick.registration import MIN_CORRELATION, register_outputs, register_similarity
from pipeline.evaluation.yardstick.rendering import (DEFAULT_SCENES, Scene, fit_scene, fit_still, pick_scenes,
                                                     render_clean, render_exact, render_intended, render_views,
                                                     required_still_size)
from pipeline.evaluation.yardstick.run import (DEFAULT_METHODS, INPUT, INPUT_CRF, VIDSTAB, format_tables,
                                               run_yardstick, summarise, write_input)
from pipeline.evaluation.yardstick.trajectory import (DEFAULT_FPS, DEFAULT_FRAMES, DEFAULT_SIZE, MotionSpec,
                                                      Trajectory, make_trajectory)

__all__ = [
    "CONDITIONS", "render_condition", "render_night", "seen_shake",
    "BORDER_TOLERANCE_PX", "HP_WINDOW", "VIDSTAB_OPTIONS", "border_from_matrices", "measure_ours",
    "measure_vidstab", "residual_measures",
    "MIN_CORRELATION", "register_outputs", "register_similarity",
    "DEFAULT_SCENES", "Scene", "fit_scene", "fit_still", "pick_scenes", "render_clean", "render_exact",
    "render_intended", "render_views", "required_still_size",
    "DEFAULT_METHODS", "INPUT", "INPUT_CRF", "VIDSTAB", "format_tables", "run_yardstick", "summarise", "write_input",
    "DEFAULT_FPS", "DEFAULT_FRAMES", "DEFAULT_SIZE", "MotionSpec", "Trajectory", "make_trajectory",
]
