"""Online, out-of-core and multi-core EM (issue: partial_fit, Dask, every core).

Run from the repository root::

    python benchmarks/bench_online.py [--repeat 5] [--n 1000000]

Prints, each against an anchor timed in the same run:

1. one EM iteration on N x 3 data, K = 10, full covariances, with all cores:
   skpbd's ``GMM`` (default ``n_jobs=None``: the BLAS thread limit) against
   scikit-learn's ``GaussianMixture`` (its default threading), same start;
   the goal is <= 0.1x. Per iteration = (time of 6 iterations - time of 1) / 5,
   so initialization is not counted.
2. the speed-up of the same iteration from ``n_jobs=1`` to ``n_jobs=2``;
3. ``partial_fit`` cost per chunk against one E-step + M-step of the same chunk
   (the floor: a step cannot cost less than an E-step and an M-step);
4. peak memory (tracemalloc) of an out-of-core loop of ``partial_fit`` over
   chunks of an ``np.load(..., mmap_mode="r")`` file, against the in-memory fit,
   each in its own subprocess.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
from _timing import blas_line, interleaved, median, spread
from sklearn.mixture import GaussianMixture

from skpbd import GMM

K = 10


def mixture_data(n: int, rng: np.random.Generator) -> np.ndarray:
    centres = rng.normal(scale=4.0, size=(K, 3))
    return centres[rng.integers(0, K, n)] + rng.normal(size=(n, 3))


def _start(X: np.ndarray):
    """A common start: weights, means and precisions of a short k-means GMM."""
    warnings.simplefilter("ignore")
    init = GMM(K, max_iter=2, random_state=0).fit(X[:20_000])
    return dict(
        weights_init=init.weights_,
        means_init=init.means_,
        precisions_init=init.precisions_,
    )


def per_iteration(X: np.ndarray, repeat: int) -> None:
    start = _start(X)
    fns = {}
    for iters in (1, 6):
        common = dict(max_iter=iters, tol=0.0, random_state=0, **start)
        fns[f"sklearn{iters}"] = lambda c=common: GaussianMixture(
            K, init_params="random_from_data", **c
        ).fit(X)
        for jobs in (None, 1, 2):
            fns[f"skpbd{iters}-{jobs}"] = lambda c=common, j=jobs: GMM(
                K, init_params="random_from_data", n_jobs=j, **c
            ).fit(X)
    times = interleaved(fns, repeat=repeat)

    def it(prefix, suffix=""):
        one, six = times[f"{prefix}1{suffix}"], times[f"{prefix}6{suffix}"]
        return [(b - a) / 5 for a, b in zip(one, six, strict=True)]

    sk = it("sklearn")
    ours = {j: it("skpbd", f"-{j}") for j in (None, 1, 2)}
    print(f"1. one EM iteration, N={len(X):,} x 3, K={K}, full (median [min-max]):")
    print(f"   GaussianMixture          {spread(sk)}")
    for j in (None, 1, 2):
        print(
            f"   skpbd GMM n_jobs={str(j):5s}   {spread(ours[j])}   "
            f"ratio {median(ours[j]) / median(sk):.3f}x"
        )
    ratio = median(ours[None]) / median(sk)
    print(
        f"   goal <= 0.1x with all cores: {ratio:.3f}x, "
        f"{'met' if ratio <= 0.1 else 'NOT met'}"
    )
    print(f"2. speed-up n_jobs=1 -> 2: {median(ours[1]) / median(ours[2]):.2f}x")


def partial_fit_cost(X: np.ndarray, repeat: int, chunk: int = 10_000) -> None:
    warnings.simplefilter("ignore")
    model = GMM(K, random_state=0).fit(X[:chunk])
    part = X[chunk : 2 * chunk]
    data = model._em_data(part)

    def step():
        _, resp = model._e_step(data)
        model._m_step(data, resp)

    online = GMM(K, random_state=0).partial_fit(X[:chunk])
    times = interleaved(
        {"e+m": step, "partial_fit": lambda: online.partial_fit(part)}, repeat=repeat
    )
    ratio = median(times["partial_fit"]) / median(times["e+m"])
    print(
        f"3. partial_fit per chunk of {chunk:,}: {spread(times['partial_fit'])}; "
        f"one E-step + M-step {spread(times['e+m'])}; ratio {ratio:.2f}x"
    )


def child(mode: str, path: str, chunk: int) -> None:
    import tracemalloc

    warnings.simplefilter("ignore")
    X = np.load(path, mmap_mode="r")
    tracemalloc.start()
    if mode == "out-of-core":
        model = GMM(K, random_state=0)
        for start in range(0, len(X), chunk):
            model.partial_fit(np.asarray(X[start : start + chunk]))
    else:
        model = GMM(K, random_state=0, max_iter=10).fit(np.asarray(X))
    _, peak = tracemalloc.get_traced_memory()
    print(json.dumps({"peak": peak}))


def memory(X: np.ndarray, chunk: int = 50_000) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "stream.npy")
        np.save(path, X)
        peaks = {}
        for mode in ("out-of-core", "in-memory"):
            out = subprocess.run(
                [sys.executable, __file__, "--child", mode, path, str(chunk)],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
            peaks[mode] = json.loads(out.strip().splitlines()[-1])["peak"]
    print(
        f"4. peak memory beyond the mapped file, N={len(X):,} x 3, K={K}: "
        f"out of core (chunks of {chunk:,}) {peaks['out-of-core'] / 1e6:.1f} MB "
        f"({peaks['out-of-core'] / (chunk * K):.0f} bytes per chunk sample and "
        f"component); in memory {peaks['in-memory'] / 1e6:.1f} MB; ratio "
        f"{peaks['out-of-core'] / peaks['in-memory']:.3f}"
    )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], sys.argv[3], int(sys.argv[4]))
        return
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--n", type=int, default=1_000_000)
    args = parser.parse_args()
    print(blas_line())
    X = mixture_data(args.n, np.random.default_rng(0))
    per_iteration(X, args.repeat)
    partial_fit_cost(X, args.repeat)
    memory(X)


if __name__ == "__main__":
    main()
