"""Thread budgets: OpenCV's and BLAS's counts are set for a block and restored after."""

import os
import subprocess
import sys

import cv2
import pytest

from pipeline.core import threads


def test_opencv_threads_sets_and_restores_the_count():
    before = cv2.getNumThreads()
    with threads.opencv_threads(1):
        assert cv2.getNumThreads() == 1
    assert cv2.getNumThreads() == before
    with threads.opencv_threads(None):  # None leaves the count alone
        assert cv2.getNumThreads() == before


def test_single_threaded_libraries_restores_opencv_after_an_error():
    before = cv2.getNumThreads()
    try:
        with threads.single_threaded_libraries():
            assert cv2.getNumThreads() == 1
            raise RuntimeError("inside")
    except RuntimeError:
        pass
    assert cv2.getNumThreads() == before


def _blas_env_after(code: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code + "\nimport os; print(os.environ.get('OPENBLAS_NUM_THREADS'))"],
                         env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_one_blas_thread_is_asked_for_only_before_numpy_is_imported():
    call = "from pipeline.core.threads import one_blas_thread_from_start; one_blas_thread_from_start()"
    assert _blas_env_after(call) == "1"
    assert _blas_env_after("import numpy\n" + call) == "None"  # too late: nothing is changed


_FAULTS = """
import resource, sys
import numpy as np
from pipeline.core import threads
kept = threads.keep_freed_memory() if sys.argv[1] == "keep" else None
np.ones(1 << 19)  # a 4 MB block first, allocated and freed
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for size in [3 << 17, 5 << 17] * 20:  # 3 and 5 MB blocks in turn, as a frame's temporaries come and go
    a = np.ones(size)
    del a
print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_keeping_freed_memory_spares_the_page_faults_of_reallocating_a_frame():
    def faults(mode: str) -> tuple[str, int]:
        out = subprocess.run([sys.executable, "-c", _FAULTS, mode], capture_output=True, text=True, check=True)
        kept, n = out.stdout.split()
        return kept, int(n)

    (_, default), (kept, keeping) = faults("default"), faults("keep")
    assert kept == "True"
    assert threads.keep_freed_memory(1920 * 1080) is False  # 1080p keeps glibc's adaptive default
    assert keeping < 0.3 * default  # each 5 MB block was mapped and zero-filled again, page by page
