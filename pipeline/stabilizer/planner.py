"""Camera-path planning inside the crop window: the path is optimised subject to the window.

The smoothed path is not computed first and limited afterwards: the path is *optimised
subject to* the crop window staying inside every corrected frame (the inclusion constraints
of Grundmann, Kwatra and Essa, "Auto-directed video stabilization with robust L1 optimal
camera paths", CVPR 2011), per window of frames: a banded QP that follows the smoother's
target path, or Grundmann's own L1 path as a linear programme solved by HiGHS.

Unknowns and objective
----------------------
The path is the additive camera path ``x_i = (tx, ty, theta, log s)`` of
:func:`pipeline.core.motion.camera_path`; the correction of frame ``i`` is
``delta_i = x_i - raw_i``. Every column is measured in *pixels at the frame corner*:
``tx, ty`` times the reference length ``L``, ``theta`` and ``log s`` times the corner
radius ``rho = |((W - 1) / 2, (H - 1) / 2)|`` (how far a corner moves), so one weight fits
all four.

- With a *target* path ``T`` (the smoother's: the paper's envelope + Savitzky-Golay path,
  or the Gaussian) the planner solves a banded quadratic programme in ``e = x - T``::

      min  sum_k w_k |D_k e|^2      (k = 0..3, :data:`QP_WEIGHTS`; D_k the k-th difference)

  When the target keeps the window inside, ``e = 0`` costs nothing and the target is
  followed exactly (the paper's smoothing is what you see where there is room); where it
  does not, ``e`` is the smoothest bump (acceleration-penalised) that makes room, and it
  fades back into the target. Solved by a primal-dual interior-point method whose Newton
  systems are banded (:func:`_qp_window`): ~5 ms per 150 frames.
- Without a target (``smoothing="l1"``) it is Grundmann's L1-optimal path, a sparse linear
  programme solved by HiGHS: ``min w1 |D1 x|_1 + w2 |D2 x|_1 + w3 |D3 x|_1`` (the paper's
  10, 1, 100) with a tiny pull towards the raw path. It is ~20x slower than the QP
  (0.1-0.7 s per 150 frames here), so it is not the default, and ``--crop auto`` chooses its
  crop on the QP (:func:`choose_crop`).

Why a QP for the default: with the paper's path as target the objective must be zero
exactly where the target fits, which both forms give; the L1 form of the same objective,
with HiGHS, took 0.13-0.74 s per 150 frames (measured on the real clips) against 3-10 ms
for the banded QP, and the QP's residual shake at a given crop was within 5 % of the best
weights tried (squared acceleration of ``e`` dominates; L1 bumps have kinks that show as
high-frequency shake).

Constraints (the window inside the frame)
-----------------------------------------
The output shows the centred window of ratio ``r`` of the corrected frame; its corner
``c + r d`` (``d = (+-hx, +-hy)``) is drawn from input point
``c + s^-1 R(-theta) (r d - L t)``, which must lie in the frame. To first order in
``theta`` and ``log s`` (the corrections are small) this is, for the 4 corners and 2 axes,

    +-L tx +- theta r hy - log s r hx <= hx (1 - r)
    +-L ty +- theta r hx - log s r hy <= hy (1 - r)

8 linear inequalities per frame on ``delta``. The exact window is checked after each solve
(:func:`pipeline.stabilizer.warp.max_crop_ratio`); a frame the linearisation let slip has
its own inequalities tightened by its shortfall and the window is solved again (at most a
few frames, one or two rounds); anything left after :data:`REPAIR_ROUNDS` is limited per frame
(:func:`pipeline.stabilizer.warp.limit_corrections`, factors of 0.99 or more in practice), so
no output frame ever shows a border. ``delta = 0`` satisfies every inequality, so each
programme is feasible. The zoom correction is bounded (:data:`MAX_LOG_ZOOM`): a zoom-in
always fits, and without a bound it would be a free way to make room (and could drift).

Cost and memory
---------------
The programme is banded (differences couple a frame to its 3 neighbours; inclusion couples
a frame's own 4 columns). Long videos are solved in windows of ``window`` frames that
overlap by ``overlap``: each window starts from the previous one's solution (its first 3
frames fixed: value, velocity and acceleration continue) and keeps its first
``window - overlap`` frames, so the cost is linear in frames and the solver's memory
is that of one window whatever the length. Frames far from a seam get the full solve's path.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from pipeline.core import geometry, motion
from pipeline.core.banded import cho_solve_banded, cholesky_banded

#: Weights of |D1 x|, |D2 x|, |D3 x| for Grundmann's L1 path (the paper's 10, 1, 100), and a
#: tiny pull towards the raw path (first entry, times 1e-3) that makes the optimum unique.
L1_WEIGHTS = (1.0, 10.0, 1.0, 100.0)
#: Weights of e^2, (D1 e)^2, (D2 e)^2, (D3 e)^2 of the target-following QP.
QP_WEIGHTS = (1e-3, 0.1, 1000.0, 100.0)
#: Quadratic weight that holds a window's first frames on the previous window's solution.
_FIX_WEIGHT = 1e6
#: Largest zoom correction, in log scale either way (a zoom-in always fits the window).
MAX_LOG_ZOOM = 0.05
#: Largest rotation correction (rad).
MAX_ROTATION = 0.15
#: How far (log scale) the planned zoom may leave the target's to make room.
ZOOM_SLACK = 0.003
DEFAULT_WINDOW = 600
DEFAULT_OVERLAP = 150
#: Tighten-and-resolve rounds for frames the linearised window let slip.
REPAIR_ROUNDS = 6
#: Frames fixed at the head of a window (continuity of value, velocity and acceleration).
_HEAD = 3
#: Slack kept below the exact window, in pixels, when a frame is repaired.
_REPAIR_SLACK_PX = 0.02


@dataclass
class PathSolution:
    """What :func:`plan_path` found.

    Attributes
    ----------
    path : (N, 4) additive camera path followed by the output.
    repaired : frames whose inequalities were tightened after the exact check.
    limited : frames still outside after the repair rounds, limited per frame (``alpha < 1``).
    alpha : (N,) per-frame limiting factors of the final safety net (1 almost everywhere).
    solves : number of linear programmes solved.
    """

    path: np.ndarray
    repaired: int = 0
    limited: int = 0
    alpha: np.ndarray | None = None
    solves: int = 0


def corner_radius(width: int, height: int) -> float:
    """Distance in pixels from the image centre to a corner pixel's centre."""
    return float(np.hypot((width - 1) / 2.0, (height - 1) / 2.0))


def column_scale(width: int, height: int) -> np.ndarray:
    """(4,) multipliers from additive ``(tx, ty, theta, log s)`` to pixels at the corner."""
    ref, rho = motion.reference_length(width, height), corner_radius(width, height)
    return np.array([ref, ref, rho, rho])


def inclusion_inequalities(crop: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """The linearised window: ``G @ delta_px <= b`` for one frame (module doc).

    Returns
    -------
    G : (8, 4) coefficients on the correction in corner pixels (:func:`column_scale`).
    b : (8,) right-hand sides in pixels.
    """
    hx, hy = (width - 1) / 2.0, (height - 1) / 2.0
    rho = corner_radius(width, height) or 1.0  # a 1x1 frame: every coefficient is 0 anyway
    r = float(crop)
    rows, rhs = [], []
    for s_t in (1.0, -1.0):
        for s_th in (1.0, -1.0):
            rows.append([s_t, 0.0, s_th * r * hy / rho, -r * hx / rho])
            rhs.append(hx * (1.0 - r))
            rows.append([0.0, s_t, s_th * r * hx / rho, -r * hy / rho])
            rhs.append(hy * (1.0 - r))
    return np.array(rows), np.array(rhs)


def frame_inequalities(crops: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`inclusion_inequalities` for a crop per frame: ``G`` (n, 8, 4), ``b`` (n, 8).

    The window's half-extents scale with its ratio ``r``, so each row is linear in it:
    ``G(r) = G(0) + r (G(1) - G(0))`` and ``b(r) = b(0) (1 - r)``.
    """
    r = np.asarray(crops, dtype=np.float64).reshape(-1)
    g0, b0 = inclusion_inequalities(0.0, width, height)
    g1, _ = inclusion_inequalities(1.0, width, height)
    return g0[None] + r[:, None, None] * (g1 - g0)[None], b0[None] * (1.0 - r[:, None])


def _solve_window(g: np.ndarray, offsets: np.ndarray | None, weights, G: np.ndarray, b: np.ndarray,
                  tighten: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                  fixed: np.ndarray | None) -> np.ndarray | None:
    """One linear programme over ``n`` frames (all in corner pixels).

    Unknown ``e`` (n, 4): deviation from the target; the correction is ``e + g``.
    ``offsets`` (n, 4) or None: the objective is ``|Dk (e + offsets)|`` (None: ``|Dk e|``).
    ``tighten`` (n,): pixels taken off every inequality of a frame. ``lower``/``upper``
    (n, 4): bounds on ``e``. ``fixed`` (h, 4) or None: values of the first h frames' ``e``.
    Returns ``e`` or None when HiGHS fails.
    """
    from scipy import sparse  # lazy: only the L1 path builds sparse programmes (~0.1 s import)

    n = len(g)
    d = g.shape[1]
    orders = [(k, float(w)) for k, w in enumerate(weights) if w > 0 and k < n]
    eq_blocks, b_eq, costs = [], [], []
    for k, w in orders:
        dk = geometry.difference_matrix(n, k)
        for j in range(d):
            sel = np.zeros((1, d))
            sel[0, j] = 1.0
            eq_blocks.append(sparse.kron(sel, dk, format="csr"))
            b_eq.append(-(dk @ offsets[:, j]) if offsets is not None else np.zeros(n - k))
            costs.append(np.full(2 * (n - k), w))
    n_rows = [blk.shape[0] for blk in eq_blocks]
    slack = sparse.block_diag([sparse.hstack([-sparse.eye_array(m), sparse.eye_array(m)]) for m in n_rows],
                              format="csr")
    a_eq = sparse.hstack([sparse.vstack(eq_blocks), slack], format="csc")
    # Inclusion: G (e_i + g_i) <= b - tighten_i, rows ordered (inequality, frame).
    if G.ndim == 2:
        a_in = sparse.kron(G, sparse.eye_array(n), format="csr")
        b_ub = (b[:, None] - G @ g.T - tighten[None, :]).ravel()
    else:  # a crop per frame: G (n, m, d), b (n, m)
        m_rows = G.shape[1]
        frames, rows_k, cols_j = np.meshgrid(np.arange(n), np.arange(m_rows), np.arange(d), indexing="ij")
        a_in = sparse.csr_array((G.ravel(), ((rows_k * n + frames).ravel(), (cols_j * n + frames).ravel())),
                                shape=(m_rows * n, n * d))
        b_ub = (b - np.einsum("nkj,nj->nk", G, g) - tighten[:, None]).T.ravel()
    a_ub = sparse.hstack([a_in, sparse.csr_array((a_in.shape[0], slack.shape[1]))], format="csc")
    lo, hi = lower.T.ravel().copy(), upper.T.ravel().copy()  # column-major: index j * n + i
    if fixed is not None and len(fixed):
        h = len(fixed)
        for j in range(d):
            lo[j * n:j * n + h] = hi[j * n:j * n + h] = fixed[:, j]
    n_slack = slack.shape[1]
    c = np.concatenate([np.zeros(n * d), *costs])
    bounds = np.column_stack([np.r_[lo, np.zeros(n_slack)], np.r_[hi, np.full(n_slack, np.inf)]])
    from scipy.optimize import linprog  # lazy: only planning needs the LP solver

    res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=np.concatenate(b_eq), bounds=bounds, method="highs-ds")
    if res.status != 0 or res.x is None:
        return None
    return res.x[:n * d].reshape(d, n).T


def _gram_bands(n: int, weights) -> np.ndarray:
    """Lower bands (offsets 0..3) of ``sum_k w_k Dk^T Dk`` over ``n`` frames: ``out[o, i] = Q[i + o, i]``."""
    bands = np.zeros((4, n))
    for k, w in enumerate(weights):
        if w <= 0 or k >= n:
            continue
        coeffs = geometry.difference_coefficients(k)
        m = n - k
        for a in range(k + 1):
            for b in range(a, k + 1):  # D[r, r+a] D[r, r+b] adds to Q[r+b, r+a]
                bands[b - a, a:a + m] += w * coeffs[a] * coeffs[b]
    return bands


def _band_matvec(bands: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``Q_j @ v[:, j]`` for every column ``j``: ``bands`` (4, n, d) are the lower bands of the
    symmetric banded ``Q_j`` (``bands[o, i, j] = Q_j[i + o, i]``), ``v`` has shape (n, d)."""
    out = bands[0] * v
    for o in range(1, len(bands)):
        if o < len(v):
            out[o:] += bands[o][:-o] * v[:-o]
            out[:-o] += bands[o][:-o] * v[o:]
    return out


def _qp_window(bands: np.ndarray, linear: np.ndarray, A: np.ndarray, c: np.ndarray, *,
               tol: float = 1e-9, max_iter: int = 100) -> np.ndarray | None:
    """Minimise ``1/2 e^T Q e + linear . e`` subject to ``A e_i <= c_i`` for every frame ``i``.

    A primal-dual interior-point method (Mehrotra predictor-corrector). ``Q`` is the same
    banded matrix (``bands``, :func:`_gram_bands`, plus ``bands[0]`` per column given as
    shape (4, n, 4)) on each of the 4 columns; ``A`` (m, 4) couples a frame's own columns
    only, so every Newton system ``Q + A^T W A`` is banded (bandwidth 12 in frame-major
    order) and is solved by a banded Cholesky factorisation: O(n) per iteration, about 15-25
    iterations. Returns ``e`` (n, 4), or None if it did not converge.
    """
    n, m = c.shape
    d = A.shape[-1]
    if A.ndim == 2:  # one set of rows for every frame
        a_e, a_t = (lambda v: v @ A.T), (lambda w: w @ A)
        def a_block(w):
            return np.einsum("nj,jr,jc->nrc", w, A, A)
    else:  # rows of their own per frame (a crop per frame): A (n, m, d)
        a_e = lambda v: np.einsum("nmd,nd->nm", A, v)  # noqa: E731
        a_t = lambda w: np.einsum("nm,nmd->nd", w, A)  # noqa: E731
        def a_block(w):
            return np.einsum("nj,njr,njc->nrc", w, A, A)
    width = 4 * d  # lower bandwidth + 1 in frame-major order (3 frames of 4 columns, +1)
    base = np.zeros((width - d + 1, n * d))
    for o in range(4):  # Q of column j: frames i, i+o -> indices d i + j, d (i+o) + j
        base[d * o, :] = bands[o].reshape(-1)
    rows, cols = np.tril_indices(d)  # block (i, i): entry (r, c) with r >= c goes to band r - c, index d i + c
    band_rows = (rows - cols)[:, None]
    band_cols = np.arange(n)[None, :] * d + cols[:, None]
    e = np.zeros((n, d))
    s = np.maximum(c, 1.0)
    lam = np.ones((n, m))
    scale_c = 1.0 + np.abs(c).max()
    scale_g = 1.0 + np.abs(linear).max()
    settled = 0
    for _ in range(max_iter):
        ae = a_e(e)
        rp = ae + s - c
        rd = _band_matvec(bands, e) + linear + a_t(lam)
        mu = float(np.mean(s * lam))
        settled = settled + 1 if mu < tol and np.abs(rp).max() < tol * scale_c else 0
        if settled and np.abs(rd).max() < 1e-4 * scale_g or settled >= 3:
            return e  # converged (or at the rounding floor, where the dual residual stalls)
        block = a_block(lam / s)
        ab = base.copy()
        ab[band_rows, band_cols] += block[:, rows, cols].T
        try:
            factor = cholesky_banded(ab)
        except np.linalg.LinAlgError:
            # Near the optimum lambda / s of an active row grows without bound and the
            # factorisation can lose positive definiteness to rounding: regularise slightly.
            ab[0] += 1e-10 * ab[0].max()
            try:
                factor = cholesky_banded(ab)
            except np.linalg.LinAlgError:
                return e if mu < 1e-6 and np.abs(rp).max() < 1e-6 * scale_c else None

        def newton(rc):
            rhs = -rd + a_t((rc - lam * rp) / s)
            de = cho_solve_banded(factor, rhs.reshape(-1)).reshape(n, d)
            ds = -rp - a_e(de)
            return de, ds, (-rc - lam * ds) / s

        de, ds, dl = newton(s * lam)
        ap, ad = _step(s, ds), _step(lam, dl)
        mu_aff = float(np.mean((s + ap * ds) * (lam + ad * dl)))
        sigma = (mu_aff / mu) ** 3 if mu > 0 else 0.0
        de, ds, dl = newton(s * lam + ds * dl - sigma * mu)
        ap, ad = min(1.0, 0.99 * _step(s, ds, 1e30)), min(1.0, 0.99 * _step(lam, dl, 1e30))
        e, s, lam = e + ap * de, s + ap * ds, lam + ad * dl
    return None


def _step(v: np.ndarray, dv: np.ndarray, cap: float = 1.0) -> float:
    """Largest alpha <= cap with ``v + alpha dv >= 0``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dv < 0, -v / dv, np.inf)
    return float(min(cap, ratio.min()))


def window_starts(n: int, window: int, overlap: int) -> list[tuple[int, int, int]]:
    """``(start, stop, keep_stop)`` of each window: it solves frames ``[start, stop)`` and keeps
    ``[start, keep_stop)`` (the rest is overlap, re-solved by the next window, whose first
    :data:`_HEAD` frames are fixed to this one's solution)."""
    if n <= window:
        return [(0, n, n)]
    step = max(window - overlap, _HEAD + 1)
    out, start = [], 0
    while True:
        stop = min(start + window, n)
        if stop == n:
            out.append((start, n, n))
            return out
        keep = start + step
        out.append((start, stop, keep))
        start = keep - _HEAD


def plan_path(raw: np.ndarray, target: np.ndarray | None, crop: float | np.ndarray, width: int, height: int, *,
              weights=None, window: int = DEFAULT_WINDOW, overlap: int = DEFAULT_OVERLAP,
              repair: bool = True, head: np.ndarray | None = None) -> PathSolution:
    """The camera path closest to ``target`` (module doc) whose crop window stays inside.

    Parameters
    ----------
    raw : (N, 4) additive camera path of the video (one shot).
    target : (N, 4) path to follow where the window allows (the smoother's): a banded QP;
        or None for Grundmann's L1 path (a linear programme; ``weights[0]`` then pulls gently
        towards ``raw``).
    crop : window ratio in (0, 1], or (N,) ratios, one per frame (a crop that changes, as the
        rolling planner's does when the shake grows).
    width, height : frame size in pixels.
    weights : 4 floats >= 0, on ``e, D1 e, D2 e, D3 e`` (None: :data:`QP_WEIGHTS` or
        :data:`L1_WEIGHTS`).
    window, overlap : frames per programme and frames shared by consecutive ones.
    repair : check the exact window and tighten-and-resolve frames that slipped, then limit
        what is left; False returns the linearised solution as it is (for the crop scan).
    head : (k, 4) path already shown for the first k frames (k <= 3), held fixed so value,
        velocity and acceleration continue (the rolling planner's frames already written).

    Returns
    -------
    PathSolution
    """
    raw = np.asarray(raw, dtype=np.float64).reshape(-1, 4)
    n = len(raw)
    scale = column_scale(width, height)
    if target is None:
        weights = L1_WEIGHTS if weights is None else weights
        target_px, offsets = raw * scale, raw * scale
        weights = (max(float(weights[0]), 0.0) * 1e-3, *weights[1:])
    else:
        weights = QP_WEIGHTS if weights is None else weights
        target_px, offsets = np.asarray(target, dtype=np.float64).reshape(-1, 4) * scale, None
    g = target_px - raw * scale  # correction when following the target
    crops = np.broadcast_to(np.asarray(crop, dtype=np.float64), (n,)).copy()
    uniform = n == 0 or bool(np.all(crops == crops[0]))
    crop = float(crops[0]) if uniform and n else crops
    if n < 2 or np.all(crops >= 1.0 - 1e-12) or min(width, height) < 2:
        # Nothing to plan: a single frame, no room at all (the window is the frame), or a
        # frame a pixel wide (no corner to keep inside).
        path = target_px / scale if np.all(crops < 1.0 - 1e-12) else raw.copy()
        sol = PathSolution(path=path.copy(), alpha=np.ones(n))
        return _finish(sol, raw, crop, width, height) if repair else sol
    G, b = inclusion_inequalities(crop, width, height) if uniform else frame_inequalities(crops, width, height)
    lower, upper = _deviation_bounds(g, scale)
    tighten = np.zeros(n)
    e = np.zeros((n, 4))
    base = raw if target is None else np.asarray(target, dtype=np.float64).reshape(-1, 4)
    n_head = 0 if head is None else min(len(head), _HEAD, n)
    if n_head:
        e[:n_head] = (np.asarray(head, dtype=np.float64).reshape(-1, 4)[:n_head] - base[:n_head]) * scale
    solves, repaired_frames = 0, np.zeros(n, dtype=bool)
    todo = window_starts(n, window, overlap)
    for round_ in range(REPAIR_ROUNDS + 1 if repair else 1):
        for start, stop, keep in todo:
            fixed = e[start:start + _HEAD] if start > 0 else (e[:n_head] if n_head else None)
            sl = slice(start, stop)
            if target is None:
                sol = _solve_window(g[sl], offsets[sl], weights, G, b, tighten[sl], lower[sl], upper[sl], fixed)
            else:
                sol = _qp_frames(g[sl], weights, G, b, lower[sl], upper[sl], tighten[sl], fixed,
                                 tol=1e-9 if repair else 1e-4)
            solves += 1
            if sol is None:
                warnings.warn("the planner failed on a window; following the raw path there", RuntimeWarning)
                sol = -g[sl]
            e[start:keep] = sol[:keep - start]
        if not repair:
            break
        base = raw if target is None else np.asarray(target, dtype=np.float64).reshape(-1, 4)
        ratio = _exact_ratio(base + e / scale - raw, width, height)  # the correction as applied
        short = ratio < crops - 1e-12
        if not short.any() or round_ == REPAIR_ROUNDS:
            break
        # Shortfall in pixels at the window's edge, plus a little, taken off that frame's inequalities.
        tighten[short] += (crops[short] - ratio[short]) * max(width, height) + _REPAIR_SLACK_PX
        tighten = np.minimum(tighten, 0.9 * (b.min() if uniform else b.min(axis=1)))
        repaired_frames |= short
        todo = [w for w in window_starts(n, window, overlap) if short[w[0]:w[2]].any()]
    base = raw if target is None else np.asarray(target, dtype=np.float64).reshape(-1, 4)
    out = PathSolution(path=base + e / scale, repaired=int(repaired_frames.sum()), solves=solves,
                       alpha=np.ones(n))
    return _finish(out, raw, crop, width, height) if repair else out


def _deviation_bounds(g: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on ``e`` (n, 4), corner pixels: rotation and zoom corrections within
    :data:`MAX_ROTATION` and :data:`MAX_LOG_ZOOM`, and the zoom no further than
    :data:`ZOOM_SLACK` from the target's (a zoom-in always makes room, but it is cropping:
    the optimiser may not buy room with it). ``e = -g`` (no correction) is always inside."""
    rho = scale[2]
    lower, upper = np.full(g.shape, -np.inf), np.full(g.shape, np.inf)
    lower[:, 2], upper[:, 2] = -MAX_ROTATION * rho - g[:, 2], MAX_ROTATION * rho - g[:, 2]
    slack = ZOOM_SLACK * rho
    lower[:, 3] = np.maximum(np.minimum(-slack, -g[:, 3]), -MAX_LOG_ZOOM * rho - g[:, 3])
    upper[:, 3] = np.minimum(np.maximum(slack, -g[:, 3]), MAX_LOG_ZOOM * rho - g[:, 3])
    return lower, upper


def _qp_frames(g: np.ndarray, weights, G: np.ndarray, b: np.ndarray, lower: np.ndarray, upper: np.ndarray,
               tighten: np.ndarray, fixed: np.ndarray | None, tol: float = 1e-9) -> np.ndarray | None:
    """The target-following QP of one window (corner pixels): ``e`` (n, 4) or None."""
    n = len(g)
    per_frame = G.ndim == 3  # a crop per frame: G (n, 8, 4), b (n, 8)
    gG = np.einsum("nkj,nj->nk", G, g) if per_frame else g @ G.T  # (n, 8)
    room = (b if per_frame else b[None, :]) - tighten[:, None]
    if (fixed is None or not np.any(fixed)) and np.all(gG <= room + 1e-12) \
            and np.all((lower <= 0) & (upper >= 0)):
        return np.zeros_like(g)  # the target fits everywhere: follow it exactly
    bands = np.repeat(_gram_bands(n, weights)[:, :, None], 4, axis=2)
    linear = np.zeros((n, 4))
    if fixed is not None and len(fixed):
        h = len(fixed)
        bands[0, :h] += _FIX_WEIGHT
        linear[:h] = -_FIX_WEIGHT * fixed
    cols = [j for j in range(4) if np.isfinite(lower[:, j]).all() and np.isfinite(upper[:, j]).all()]
    eye = np.eye(4)[cols]
    if per_frame:
        A = np.concatenate([G, np.broadcast_to(eye, (n, *eye.shape)), np.broadcast_to(-eye, (n, *eye.shape))], axis=1)
    else:
        A = np.vstack([G, eye, -eye])
    c = np.hstack([room - gG, upper[:, cols], -lower[:, cols]])
    if fixed is not None and len(fixed):
        # A held head (the rolling planner): the unconstrained optimum, one banded solve per
        # column, is the answer whenever it keeps every inequality (the usual case: the bump
        # that joins the head to the target fits).
        free = _unconstrained(bands, linear)
        if free is not None:
            free_a = np.einsum("nmd,nd->nm", A, free) if per_frame else free @ A.T
            if np.all(free_a <= c + 1e-9):
                return free
    return _qp_window(bands, linear, A, c, tol=tol)


def _unconstrained(bands: np.ndarray, linear: np.ndarray) -> np.ndarray | None:
    """``argmin 1/2 e^T Q e + linear . e`` column by column (``bands`` (4, n, d): each column's
    banded ``Q``), or None when a ``Q`` is not positive definite."""
    out = np.empty_like(linear)
    try:
        for j in range(linear.shape[1]):
            factor = cholesky_banded(bands[:, :, j])
            out[:, j] = cho_solve_banded(factor, -linear[:, j])
    except np.linalg.LinAlgError:
        return None
    return out


def _exact_ratio(delta: np.ndarray, width: int, height: int) -> np.ndarray:
    from pipeline.stabilizer import warp

    return warp.max_crop_ratio(motion.additive_to_matrix(delta, width, height), width, height)


def _finish(sol: PathSolution, raw: np.ndarray, crop: float, width: int, height: int) -> PathSolution:
    """The safety net: any frame still outside is limited on its own (no easing needed: at most
    a fraction of a pixel)."""
    from pipeline.stabilizer import warp

    delta = sol.path - raw
    limited, alpha = warp.limit_corrections(delta, crop, width, height, smooth_frames=0)
    short = alpha < 1.0
    sol.path = sol.path.copy()
    sol.path[short] = raw[short] + limited[short]
    sol.alpha = alpha
    sol.limited = int((alpha < 1.0).sum())
    return sol


# --- residual shake of a plan, and the crop it needs -----------------------------------------

#: Centred moving average of the residual-shake measure (frames), as the field's metric.
SHAKE_WINDOW = 15
#: Crop ratios ``--crop auto`` tries: 1.0, 0.99, ... down to the minimum.
CROP_STEP = 0.01
#: Shake no output shows less of, whatever the path (the metric's own noise: feature jitter,
#: parallax, rolling shutter), pixels at 360 lines: measured on the real clips, the metric's
#: residual shake is ``hypot(predicted, floor)`` with floor 0.6-0.7 px at 640x360.
SHAKE_FLOOR_PX = 0.5
#: The knee: the least crop whose felt shake ``hypot(predicted, floor)`` is within this
#: fraction of the best candidate's.
KNEE_TOLERANCE = 0.1


def high_frequency_residual(path_px: np.ndarray, window: int = SHAKE_WINDOW) -> np.ndarray:
    """``path - centred moving average`` per column: :func:`pipeline.core.geometry.high_pass`
    with the planner's :data:`SHAKE_WINDOW`."""
    return geometry.high_pass(path_px, window)


def path_shake_px(path: np.ndarray, crop: float, width: int, height: int) -> float:
    """Predicted residual shake of an output path, RMS pixels at the output frame's corners.

    The high-frequency residual (about a :data:`SHAKE_WINDOW`-frame moving average) of the
    path in corner pixels (:func:`column_scale`: translation, and rotation and zoom as the
    corner moves), magnified by the crop's zoom ``1 / crop`` as the output shows it.
    """
    p = np.asarray(path, dtype=np.float64).reshape(-1, 4)
    if len(p) < 3:
        return 0.0
    res = high_frequency_residual(p * column_scale(width, height))
    return float(np.sqrt(np.mean(np.sum(res ** 2, axis=1)))) / float(crop)


def needed_crop(raw: np.ndarray, target: np.ndarray, width: int, height: int) -> float:
    """The largest crop ratio at which ``target`` keeps the window inside on every frame."""
    delta = np.asarray(target, dtype=np.float64) - np.asarray(raw, dtype=np.float64)
    return float(_exact_ratio(delta, width, height).min(initial=1.0))


def _combined_shake(raw, target, segments, crop, width, height, weights) -> float:
    total, frames = 0.0, 0
    for start, stop in segments:
        tgt = None if target is None else target[start:stop]
        if tgt is None:
            # Grundmann's LP is too slow to scan; the QP towards the raw path's Gaussian proxy
            # ranks the crops alike (the crop is chosen on it, the LP solved once at that crop).
            from pipeline.stabilizer.smoothing import gaussian

            tgt = gaussian(raw[start:stop])
        sol = plan_path(raw[start:stop], tgt, crop, width, height, repair=False,
                        weights=None if target is None else weights)
        total += path_shake_px(sol.path, crop, width, height) ** 2 * (stop - start)
        frames += stop - start
    return float(np.sqrt(total / max(frames, 1)))


def crop_candidates(min_crop: float, step: float = CROP_STEP) -> np.ndarray:
    """1.0, 1.0 - step, ... down to ``min_crop`` (included)."""
    lo = float(np.clip(min_crop, 0.05, 1.0))
    k = int(np.floor((1.0 - lo) / step + 1e-9))
    out = 1.0 - step * np.arange(k + 1)
    ratios = np.sort(np.round(np.r_[out, lo], 6))
    # np.unique's own steps: it checks for a masked array, which imports numpy.ma (35 ms) mid-run
    return ratios[np.r_[True, ratios[1:] != ratios[:-1]]][::-1]


def choose_crop(raw: np.ndarray, target: np.ndarray | None, segments: list[tuple[int, int]], width: int,
                height: int, *, min_crop: float, weights=None) -> tuple[float, list[tuple[float, float]]]:
    """``--crop auto``: the least crop beyond which predicted residual shake stops improving.

    Every other candidate of :func:`crop_candidates` down to ``min_crop`` is planned
    (linearised, no repair) and scored with :func:`path_shake_px`, then the step next to the
    answer; the answer is the largest ratio whose
    felt shake ``hypot(shake, floor)`` (:data:`SHAKE_FLOOR_PX`, scaled to the frame's lines: no
    crop buys steadiness below what the footage itself jitters) is within
    :data:`KNEE_TOLERANCE` of the best candidate's. Below the crop at which every shot's target fits (:func:`needed_crop`) the
    path is the target itself and its shake only grows as ``1 / crop``, so candidates there are
    scored without solving.

    Returns
    -------
    crop : float
    curve : ``(crop, shake_px)`` of every candidate scored, largest crop first.
    """
    fits = min([needed_crop(raw[a:b], target[a:b], width, height) for a, b in segments]
               if target is not None else [0.0])
    target_shake: list[float] = []
    scores: dict[float, float] = {}

    def shake_at(r: float) -> float:
        if r not in scores:
            if r >= 1.0 - 1e-9:
                scores[r] = _segments_shake(raw, segments, 1.0, width, height)
            elif target is not None and r <= fits:  # the target fits: it is the path
                if not target_shake:
                    target_shake.append(_segments_shake(target, segments, 1.0, width, height))
                scores[r] = target_shake[0] / r
            else:
                scores[r] = _combined_shake(raw, target, segments, r, width, height, weights)
        return scores[r]

    floor = SHAKE_FLOOR_PX * motion.reference_length(width, height) / 360.0
    fine = crop_candidates(min_crop)
    coarse = [r for i, r in enumerate(fine) if i % 2 == 0 or r == fine[-1]]
    felt = {r: float(np.hypot(shake_at(r), floor)) for r in coarse}
    limit = min(felt.values()) * (1.0 + KNEE_TOLERANCE)
    chosen = max(r for r, f in felt.items() if f <= limit)
    # Refine between the chosen coarse ratio and the next larger one (the fine grid's step).
    finer = [r for r in fine if chosen < r < chosen + 2 * CROP_STEP - 1e-9]
    for r in sorted(finer, reverse=True):
        if np.hypot(shake_at(r), floor) <= limit:
            chosen = max(chosen, r)
            break
    curve = sorted(((float(r), float(v)) for r, v in scores.items()), reverse=True)
    return float(chosen), curve


def _segments_shake(path, segments, crop, width, height) -> float:
    total = sum(path_shake_px(path[a:b], crop, width, height) ** 2 * (b - a) for a, b in segments)
    return float(np.sqrt(total / max(sum(b - a for a, b in segments), 1)))
