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

This module owns ``threadpoolctl`` and the thread counts of OpenCV and OpenBLAS.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Iterator

from threadpoolctl import threadpool_limits

__all__ = ["one_blas_thread_from_start", "opencv_threads", "single_threaded_blas", "single_threaded_libraries"]


def one_blas_thread_from_start() -> None:
    """Start OpenBLAS with one thread in a process that has not imported numpy yet (a
    ``stabilize`` run: its BLAS would be limited to one thread anyway); otherwise nothing."""
    if "numpy" not in sys.modules:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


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
