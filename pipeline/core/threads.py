"""Thread budgets: who may spin how many threads while a video streams through.

A stabilization runs the decoder, the estimator and the encoder side by side on a few
cores. OpenBLAS starts one worker per core for every numpy matrix product and its workers
busy-wait between products; the estimator's products are small (FlowFitNet's convolutions
are ~0.5 ms each), so the spinning workers took the decoder's core and made the learned
motion estimation 1.6x slower on 2 cores (measured with ``synthstab benchmark``). Inside a
streaming pass BLAS therefore gets one thread: the pipeline's parallelism comes from its
stages, not from splitting tiny products.

OpenCV's own thread pool is the same story: each resize, warp, corner search and DIS
flow split over every core from four stage threads at once cost 0.5 CPU s per 150 frames
at 640x360 (4.0 against 3.4 CPU s, whole processes, medians of 5), for bit-identical
output. And OpenBLAS starts its workers when numpy is imported (0.2 CPU s of a run's
start), unless told not to first.

The allocator is the same kind of story (:func:`keep_freed_memory`): glibc hands each
freed block above an adaptive threshold back to the kernel, and each new frame's
temporaries (0.3-4 MB at 640x360: planes, flow fields, the network's unfolded inputs) are
then mapped and zero-filled again page by page. A whole 150-frame run at 640x360 took
54 000-75 000 page faults and 0.2-0.3 CPU s of system time; with freed memory kept in the
heap, 31 000 and 0.1-0.2 s.

This module owns ``threadpoolctl``, the thread counts of OpenCV and OpenBLAS and glibc's
allocator thresholds.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Iterator

from threadpoolctl import threadpool_limits

__all__ = ["keep_freed_memory", "one_blas_thread_from_start", "opencv_threads", "single_threaded_blas",
           "single_threaded_libraries"]

#: glibc ``mallopt`` parameters (malloc.h) and the values :func:`keep_freed_memory` sets:
#: blocks under 32 MB (glibc's largest mmap threshold) from the heap, whose top is returned
#: to the kernel only once 64 MB of it are free.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES, TRIM_THRESHOLD_BYTES = 32 * 2 ** 20, 64 * 2 ** 20
#: Frames larger than this (pixels) keep glibc's adaptive default (:func:`keep_freed_memory`).
KEEP_FREED_MAX_PIXELS = 1280 * 720


def one_blas_thread_from_start() -> None:
    """Start OpenBLAS with one thread in a process that has not imported numpy yet (a
    ``stabilize`` run: its BLAS would be limited to one thread anyway); otherwise nothing."""
    if "numpy" not in sys.modules:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def keep_freed_memory(frame_pixels: int = 0) -> bool:
    """Let glibc's malloc keep freed blocks for reuse (a streaming run allocates the same
    sizes every frame) for frames of at most :data:`KEEP_FREED_MAX_PIXELS`; True when set.

    Measured on whole processes (real clips, alternating runs, medians of 5): 1.01-1.14x the
    speed from 320x180 to 1280x720 (median 1.04x), the same output and peak memory. At
    1080p it faulted as often (the held frames are the pages it touches) at 0.94x the speed
    and 12 % more peak memory (those frames then come from the heap): left alone there.
    Not glibc (musl, macOS, Windows): nothing, False.
    """
    if frame_pixels > KEEP_FREED_MAX_PIXELS or not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))


@contextlib.contextmanager
def opencv_threads(n: int | None) -> Iterator[None]:
    """OpenCV's own thread count set to ``n`` within the block (None: unchanged), then restored.

    The count is process-wide: set it where one caller owns the process's parallelism.
    """
    if n is None:
        yield
        return
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(int(n))
    try:
        yield
    finally:
        cv2.setNumThreads(before)


@contextlib.contextmanager
def single_threaded_libraries() -> Iterator[None]:
    """Within the block numpy's BLAS and OpenCV each use one thread (the caller's own threads
    are the parallelism)."""
    with opencv_threads(1), single_threaded_blas():
        yield


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Within the block numpy's BLAS uses one thread (restored after; ~1 ms to enter)."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
