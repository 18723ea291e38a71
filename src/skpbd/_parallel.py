"""Threads for blocked loops over samples (E-step, scoring).

numpy's ufuncs and BLAS calls release the GIL, so blocks of samples processed by
a pool of threads run on every core. Two rules keep it safe and reproducible:

* one block per task and one task per thread, with BLAS limited to one thread
  meanwhile, so the pool does not oversubscribe the cores with BLAS's own
  threads;
* the blocks are the same whatever the number of threads, and each block's result
  is written to its own slice of the output. Results then agree for any thread
  count up to the rounding of BLAS itself, whose kernels may order a product's
  sums differently with one thread than with several (a few ulps, measured).

The pools are kept between calls: starting one took ~0.3 ms, more than the
E-step of a few thousand samples (measured).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, wait
from contextlib import contextmanager
from functools import cache

import numpy as np

from ._validation import check_int

__all__ = ["map_blocks", "n_threads", "single_threaded_blas", "thread_buffer"]

# Below this many blocks a pool costs more (~0.1 ms to hand the tasks over and
# wake the threads) than it can save.
MIN_PARALLEL_BLOCKS = 4


@cache
def _blas_libraries():
    """threadpoolctl's controllers of the BLAS libraries numpy loaded.

    Selected once (the selection scans the loaded libraries); each controller's
    ``num_threads`` reads the library's current limit, so user limits set later
    (``threadpool_limits``) are seen.
    """
    from threadpoolctl import ThreadpoolController

    return tuple(ThreadpoolController().select(user_api="blas").lib_controllers)


# Per thread: .depth, single_threaded_blas blocks entered; .outside, the BLAS
# threads allowed outside them.
_limit = threading.local()


def _blas_threads() -> int:
    """Threads the BLAS library may use (its own limit, or threadpoolctl's): the
    limit outside :func:`single_threaded_blas`, which does not count as one."""
    if getattr(_limit, "depth", 0):
        return _limit.outside
    return max([lib.num_threads for lib in _blas_libraries()] or [1])


@contextmanager
def single_threaded_blas():
    """BLAS limited to one thread inside the block, restored after it.

    Every product of the blocked kernels is thin (an inner or an outer
    dimension of a few columns): BLAS's own threads gain little on them, and
    when another process holds a core they wait for it. Measured under load
    (2 cores busy): a (4, 5000) x (5000, 78) product took 160 ms on two BLAS
    threads against 0.4 ms on one. The limit costs ~8 us (cached
    controllers); a block nested in another of the same thread (an EM
    iteration's kernels inside the fit's) costs nothing.
    """
    depth = getattr(_limit, "depth", 0)
    if depth:
        _limit.depth = depth + 1
        try:
            yield
        finally:
            _limit.depth = depth
        return
    libs = _blas_libraries()
    before = [lib.num_threads for lib in libs]
    for lib, threads in zip(libs, before, strict=True):
        if threads != 1:
            lib.set_num_threads(1)
    _limit.outside = max(before or [1])
    _limit.depth = 1
    try:
        yield
    finally:
        _limit.depth = 0
        for lib, threads in zip(libs, before, strict=True):
            if threads != 1:
                lib.set_num_threads(threads)


_kept = threading.local()  # per thread: .buffers, {name: flat float64 array}


def thread_buffer(name: str, size: int, *, low: int = 0, high: int) -> np.ndarray:
    """``size`` float64 elements of a work buffer kept by the calling thread.

    Fresh arrays of a megabyte or more page-fault on this kind of VM whenever
    the allocator has returned them to the system between calls (measured: 515
    faults and +70% CPU per 10k-query GMR predict after a small fit; the
    E-step's blocks at every EM iteration). Each thread (the caller and the
    kept pools') keeps one buffer per ``name``, as large as the largest request
    of ``low`` to ``high`` elements it made; other requests get a fresh array
    (small ones come from the heap without faults, large ones are not kept).

    The contents stay valid until the same thread's next request under
    ``name``: a caller copies its results out before it returns.

    Parameters
    ----------
    name : str
        The buffer's key, one per distinct use (``"module.purpose"``).
    size : int
        Elements wanted.
    low, high : int
        Sizes outside ``[low, high]`` are not kept.

    Returns
    -------
    ndarray of shape (size,)
        A view of the kept buffer, or a fresh array; uninitialized.
    """
    if not low <= size <= high:
        return np.empty(size)
    kept = getattr(_kept, "buffers", None)
    if kept is None:
        kept = _kept.buffers = {}
    flat = kept.get(name)
    if flat is None or flat.size < size:
        flat = kept[name] = np.empty(size)
    return flat[:size]


_pools: dict[int, ThreadPoolExecutor] = {}


def _forget_pools() -> None:
    """A forked child has none of its parent's threads: it starts new pools."""
    _pools.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pools)


def _pool(workers: int) -> ThreadPoolExecutor:
    """A kept pool of ``workers`` threads (the caller is one more)."""
    pool = _pools.get(workers)
    if pool is None:
        pool = _pools[workers] = ThreadPoolExecutor(
            workers, thread_name_prefix="skpbd-blocks"
        )
    return pool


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
    if isinstance(n_jobs, int) and not isinstance(n_jobs, bool) and n_jobs < 0:
        return max(1, (os.cpu_count() or 1) + 1 + n_jobs)  # ~9 us: only here
    return check_int(n_jobs, "n_jobs", low=1)


def map_blocks(fn: Callable[[slice], None], n: int, step: int, n_jobs) -> None:
    """Call ``fn(slice)`` for consecutive blocks of ``step`` of ``n`` samples.

    Parameters
    ----------
    fn : callable
        Processes one block and writes its result in place; must not touch
        another block's output.
    n, step : int
        Samples and block length; the blocks do not depend on the thread count.
    n_jobs : int or None
        Threads, as :func:`n_threads` reads it; resolved only when there are
        at least ``MIN_PARALLEL_BLOCKS`` blocks (fewer run serially, and a
        small fit's iterations do not query the BLAS library for its limit).
    """
    blocks = [slice(start, min(start + step, n)) for start in range(0, n, step)]
    threads = 1 if len(blocks) < MIN_PARALLEL_BLOCKS else n_threads(n_jobs)
    # One task per thread, each a contiguous run of blocks: fewer futures and
    # each thread's data stay together in memory (one thread: one run, no pool).
    runs = [
        blocks[len(blocks) * i // threads : len(blocks) * (i + 1) // threads]
        for i in range(threads)
    ]

    def run(chunk):
        for cols in chunk:
            fn(cols)

    with single_threaded_blas():
        # The calling thread runs the first run itself: one thread less to wake.
        futures = [_pool(threads - 1).submit(run, chunk) for chunk in runs[1:]]
        try:
            run(runs[0])
        finally:
            if futures:
                wait(futures)  # no block may still write when this returns
        for future in futures:
            future.result()  # re-raises a block's exception
