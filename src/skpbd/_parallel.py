"""Threads for blocked loops over samples (E-step, scoring).

numpy's ufuncs and BLAS calls release the GIL, so blocks of samples processed by
a pool of threads run on every core. Two rules keep it safe and reproducible:

* one block per task and one task per thread, with BLAS limited to one thread
  meanwhile (``threadpoolctl``), so the pool does not oversubscribe the cores with
  BLAS's own threads;
* the blocks are the same whatever the number of threads, and each block's result
  is written to its own slice of the output. Results then agree for any thread
  count up to the rounding of BLAS itself, whose kernels may order a product's
  sums differently with one thread than with several (a few ulps, measured).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import cache

from ._validation import check_int

__all__ = ["map_blocks", "n_threads", "runs_serially"]

# Below this many blocks a pool costs more (~0.1 ms to start, ~0.6 ms to limit
# BLAS) than it can save.
MIN_PARALLEL_BLOCKS = 4


@cache
def _controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _blas_threads() -> int:
    """Threads the BLAS library may use now (its own limit, or threadpoolctl's)."""
    libs = _controller().select(user_api="blas").lib_controllers
    return max([lib.num_threads for lib in libs] or [1])


def n_threads(n_jobs) -> int:
    """Threads for ``n_jobs``, with scikit-learn's conventions.

    Parameters
    ----------
    n_jobs : int or None
        None follows the BLAS library's thread limit (every core unless
        ``threadpoolctl`` or ``OMP_NUM_THREADS`` says otherwise); ``k >= 1``
        asks for ``k`` threads; ``-1`` every core, ``-2`` all but one, and so on.

    Returns
    -------
    int >= 1
    """
    if n_jobs is None:
        return _blas_threads()
    cores = os.cpu_count() or 1
    if isinstance(n_jobs, int) and not isinstance(n_jobs, bool) and n_jobs < 0:
        return max(1, cores + 1 + n_jobs)
    return check_int(n_jobs, "n_jobs", low=1)


def runs_serially(n: int, step: int, threads: int) -> bool:
    """Whether :func:`map_blocks` runs these blocks in the calling thread."""
    return threads <= 1 or -(-n // step) < MIN_PARALLEL_BLOCKS


def map_blocks(fn: Callable[[slice], None], n: int, step: int, threads: int) -> None:
    """Call ``fn(slice)`` for consecutive blocks of ``step`` of ``n`` samples.

    Parameters
    ----------
    fn : callable
        Processes one block and writes its result in place; must not touch
        another block's output.
    n, step : int
        Samples and block length; the blocks do not depend on ``threads``.
    threads : int
        Pool size; the blocks run serially when it is 1 or there are fewer than
        ``MIN_PARALLEL_BLOCKS`` of them.
    """
    blocks = [slice(start, min(start + step, n)) for start in range(0, n, step)]
    if runs_serially(n, step, threads):
        for cols in blocks:
            fn(cols)
        return
    # One task per thread, each a contiguous run of blocks: fewer futures and
    # each thread's data stay together in memory.
    runs = [
        blocks[len(blocks) * i // threads : len(blocks) * (i + 1) // threads]
        for i in range(threads)
    ]

    def run(chunk):
        for cols in chunk:
            fn(cols)

    with (
        _controller().limit(limits=1, user_api="blas"),
        ThreadPoolExecutor(threads) as pool,
    ):
        # list() re-raises the first exception of a block.
        list(pool.map(run, runs))
