"""Thread budgets: who may spin how many threads while a video streams through.

A stabilization runs the decoder, the estimator and the encoder side by side on a few
cores. OpenBLAS starts one worker per core for every numpy matrix product and its workers
busy-wait between products; the estimator's products are small (FlowFitNet's convolutions
are ~0.5 ms each), so the spinning workers took the decoder's core and made the learned
motion pass 1.6x slower on 2 cores (measured with ``synthstab benchmark``). Inside a
streaming pass BLAS therefore gets one thread: the pipeline's parallelism comes from its
stages, not from splitting tiny products.

When as many processes as cores each do their own work (the batch rendering of Silver),
threads inside a process only add hand-offs: :func:`one_thread_per_process` sets the
environment that keeps llvmpipe's rasteriser, OpenCV and BLAS in the calling thread. On
two cores, with two rendering processes, that saved ~8 % of the CPU time per video; DIS
flow and the renders are bit-identical either way.

This module owns ``threadpoolctl`` and these environment variables.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import MutableMapping
from typing import Iterator

from threadpoolctl import threadpool_limits

__all__ = ["single_threaded_blas", "one_thread_per_process", "ONE_THREAD_ENV"]

#: Read once when each library loads: set them before importing numpy, cv2 or pyrender.
ONE_THREAD_ENV = {
    "LP_NUM_THREADS": "0",          # Mesa llvmpipe: rasterise in the calling thread
    "OPENCV_FOR_THREADS_NUM": "1",  # OpenCV's parallel_for (DIS flow, blurs, resizes)
    "OPENBLAS_NUM_THREADS": "1",    # numpy's BLAS (its workers busy-wait)
    "OMP_NUM_THREADS": "1",
}


def one_thread_per_process(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Set :data:`ONE_THREAD_ENV` where the variables are unset; the values now in force."""
    environ = os.environ if environ is None else environ
    for name, value in ONE_THREAD_ENV.items():
        environ.setdefault(name, value)
    return {name: environ[name] for name in ONE_THREAD_ENV}


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Within the block numpy's BLAS uses one thread (restored after; ~1 ms to enter)."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
