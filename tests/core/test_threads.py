"""Thread budgets: OpenCV's and BLAS's counts are set for a block and restored after."""

import os
import subprocess
import sys

import cv2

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
