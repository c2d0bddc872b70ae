"""Thread limits: BLAS inside a block, and the one-thread environment of batch workers."""

import numpy as np

from pipeline.core.threads import ONE_THREAD_ENV, one_thread_per_process, single_threaded_blas


def test_one_thread_environment_keeps_what_the_user_set():
    environ = {"OMP_NUM_THREADS": "4"}
    values = one_thread_per_process(environ)
    assert values["OMP_NUM_THREADS"] == "4"  # the user's choice stands
    assert {k: v for k, v in values.items() if k != "OMP_NUM_THREADS"} == \
        {k: v for k, v in ONE_THREAD_ENV.items() if k != "OMP_NUM_THREADS"}
    assert environ == values


def test_single_threaded_blas_gives_the_same_product():
    a = np.random.default_rng(0).standard_normal((64, 64))
    with single_threaded_blas():
        inside = a @ a
    np.testing.assert_allclose(inside, a @ a)
