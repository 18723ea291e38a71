"""Threaded E-step: the same results for any number of threads.

The blocks do not depend on the thread count; only BLAS's own kernels may round a
block's product differently with one thread and with several (a few ulps), so
the results are held equal to 1e-12 relative to their magnitude. The one-pass EM
iteration (E-step and the M-step's sums block by block) is held equal to the
E-step followed by the statistic of its responsibilities.
"""

import os

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning

from skpbd import GMM, TPGMM
from skpbd._parallel import MIN_PARALLEL_BLOCKS, n_threads
from skpbd.datasets import make_tp_demonstrations
from skpbd.frames import project
from skpbd.mixture._estep import BlockedLogProb, e_step, e_step_stats
from skpbd.mixture._stats import accumulate

pytestmark = pytest.mark.filterwarnings("ignore", category=ConvergenceWarning)


def _close(actual, desired):
    np.testing.assert_allclose(
        actual, desired, rtol=0, atol=1e-12 * np.abs(desired).max()
    )


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
def test_fit_and_scores_do_not_depend_on_the_thread_count(covariance_type):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60_000, 3)) + rng.integers(0, 4, (60_000, 1)) * 3.0
    fits = [
        GMM(
            6,
            covariance_type=covariance_type,
            random_state=0,
            max_iter=5,
            tol=0,
            n_jobs=n_jobs,
        ).fit(X)
        for n_jobs in (1, 2, 3)
    ]
    # Enough blocks that two and three threads share them.
    data = fits[0]._em_data(X)
    step = BlockedLogProb(data, *fits[0]._components()).step
    assert -(-data.n_samples // step) >= max(3, MIN_PARALLEL_BLOCKS)
    for other in fits[1:]:
        _close(other.lower_bounds_, fits[0].lower_bounds_)
        _close(other.means_, fits[0].means_)
        _close(other.score_samples(X), fits[0].score_samples(X))


def test_tpgmm_scores_do_not_depend_on_the_thread_count():
    data = make_tp_demonstrations(n_demos=40, n_steps=500, random_state=0)
    local = project(data.y, data.frames)
    one = TPGMM(5, random_state=0, max_iter=3, tol=0, n_jobs=1).fit(data.X, local)
    two = TPGMM(5, random_state=0, max_iter=3, tol=0, n_jobs=2).fit(data.X, local)
    _close(one.means_, two.means_)
    _close(one.score_samples(data.X, local), two.score_samples(data.X, local))


def test_thread_counts():
    cores = os.cpu_count() or 1
    assert n_threads(3) == 3
    assert n_threads(-1) == cores
    assert n_threads(-2) == max(1, cores - 1)
    assert n_threads(None) >= 1
    assert MIN_PARALLEL_BLOCKS >= 2
    with pytest.raises(ValueError, match="n_jobs"):
        n_threads(0)
    with pytest.raises(ValueError, match="n_jobs"):
        GMM(2, n_jobs=0).fit(np.random.default_rng(0).normal(size=(10, 2)))


def _one_pass_against_two_steps(data, params, diagonal):
    """The fused pass's bound and statistic against the E-step's
    responsibilities accumulated afterwards, for 1 and 2 threads."""
    log_norm, resp = e_step(data, *params)
    ref = accumulate(data, resp.copy(), diagonal=diagonal)
    bound_ref = log_norm.mean()
    for n_jobs in (1, 2):
        bound, stats = e_step_stats(data, *params, n_jobs=n_jobs, diagonal=diagonal)
        assert abs(bound - bound_ref) <= 1e-12 * abs(bound_ref)
        for name in ("count", "mean", "cov"):
            _close(getattr(stats, name), getattr(ref, name))
        np.testing.assert_array_equal(stats.origin, ref.origin)


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
def test_one_pass_statistics_equal_e_step_then_accumulate(covariance_type):
    rng = np.random.default_rng(1)
    X = rng.normal(size=(50_000, 3)) + rng.integers(0, 4, (50_000, 1)) * 3.0
    gmm = GMM(
        5, covariance_type=covariance_type, max_iter=2, tol=0, random_state=0
    ).fit(X)
    data = gmm._em_data(X)
    params = gmm._components()
    assert -(-len(X) // BlockedLogProb(data, *params).step) >= MIN_PARALLEL_BLOCKS
    _one_pass_against_two_steps(data, params, covariance_type == "diag")


def test_one_pass_statistics_of_frames_equal_e_step_then_accumulate():
    demos = make_tp_demonstrations(n_demos=40, n_steps=500, random_state=0)
    local = project(demos.y, demos.frames)
    tp = TPGMM(5, random_state=0, max_iter=2, tol=0).fit(demos.X, local)
    data = tp._em_data(tp._fit_data(demos.X, local))
    params = tp._components()
    assert -(-data.n_samples // BlockedLogProb(data, *params).step) >= 4
    _one_pass_against_two_steps(data, params, False)


def test_single_threaded_blas_limits_and_restores():
    # Oracle: threadpoolctl's own report of every BLAS library's thread count.
    from threadpoolctl import threadpool_info, threadpool_limits

    from skpbd._parallel import single_threaded_blas

    def blas_threads():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    with threadpool_limits(2, user_api="blas"):
        outside = blas_threads()
        with single_threaded_blas():
            assert blas_threads() == [1] * len(outside)
            with single_threaded_blas():  # nested: still one, then still one
                assert blas_threads() == [1] * len(outside)
            assert blas_threads() == [1] * len(outside)
        assert blas_threads() == outside
        with pytest.raises(RuntimeError), single_threaded_blas():
            raise RuntimeError  # restored on the way out of an exception too
        assert blas_threads() == outside


def test_n_jobs_none_inside_the_limit_is_the_limit_outside_it():
    # EM runs its iterations inside single_threaded_blas; n_jobs=None must still
    # mean the threads BLAS was allowed before (threadpoolctl's report), not 1.
    from threadpoolctl import threadpool_info, threadpool_limits

    from skpbd import _parallel

    for limit in (1, 2):
        with threadpool_limits(limit, user_api="blas"):
            outside = max(
                i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"
            )
            assert n_threads(None) == outside
            with _parallel.single_threaded_blas():
                assert n_threads(None) == outside
                with _parallel.single_threaded_blas():
                    assert n_threads(None) == outside


def test_em_with_n_jobs_none_runs_its_blocks_on_the_pool(monkeypatch):
    # Many blocks and two BLAS threads outside the fit: the E-step hands blocks
    # to a pool of n_threads(None) - 1 workers (counted by a spy on _pool).
    from threadpoolctl import threadpool_limits

    from skpbd import _parallel

    workers = []
    real_pool = _parallel._pool

    def spy(n):
        workers.append(n)
        return real_pool(n)

    monkeypatch.setattr(_parallel, "_pool", spy)
    X = np.random.default_rng(0).normal(size=(40_000, 3))
    with threadpool_limits(2, user_api="blas"):
        GMM(8, max_iter=2, tol=0, random_state=0, n_jobs=None).fit(X)
    assert workers and set(workers) == {1}


def test_thread_buffer_is_kept_per_thread_and_name():
    from concurrent.futures import ThreadPoolExecutor

    from skpbd._parallel import thread_buffer

    a = thread_buffer("test.a", 100, high=1000)
    assert np.shares_memory(a, thread_buffer("test.a", 50, high=1000))
    assert not np.shares_memory(a, thread_buffer("test.b", 100, high=1000))
    assert not np.shares_memory(a, thread_buffer("test.a", 2000, high=1000))
    assert not np.shares_memory(a, thread_buffer("test.a", 100, low=200, high=1000))
    assert thread_buffer("test.a", 2000, high=1000).shape == (2000,)
    with ThreadPoolExecutor(1) as pool:
        other = pool.submit(thread_buffer, "test.a", 100, high=1000).result()
    assert not np.shares_memory(a, other)
