"""Thread budgets: who may spin how many threads while a video streams through.

A stabilization runs the decoder, the estimator and the encoder side by side on a few
cores. OpenBLAS starts one worker per core for every numpy matrix product and its workers
busy-wait between products; the estimator's products are small (FlowFitNet's convolutions
are ~0.5 ms each), so the spinning workers took the decoder's core and made the learned
motion estimation 1.6x slower on 2 cores (measured with ``synthstab benchmark``). Inside a
streaming pass BLAS therefore gets one thread: the pipeline's parallelism comes from its
stages, not from splitting tiny products.

This module owns ``threadpoolctl``.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

from threadpoolctl import threadpool_limits

__all__ = ["single_threaded_blas"]


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Within the block numpy's BLAS uses one thread (restored after; ~1 ms to enter)."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
