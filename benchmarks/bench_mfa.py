"""MFA vs full-covariance GMM: fit time and held-out log-likelihood.

Data: D=50, N=1000 training samples (and 5000 held-out) drawn from a 5-component
mixture of factor analyzers with 4 factors each. Fitted: ``skpbd.mixture.MFA``
(K=5, d=4, diagonal and isotropic noise), ``skpbd.mixture.GMM`` (full) and
``sklearn.mixture.GaussianMixture`` (full), all with the same k-means
initialization, ``tol=1e-3`` and ``max_iter=200``. Printed, with medians over
repeats (interleaved, see ``_timing.py``) and ratios to the skpbd full GMM:

1. the whole fit, its iteration count and the train / held-out mean
   log-likelihoods (against that of the generating model);
2. one EM iteration of each fitted skpbd model (E-step + M-step through the
   engine's hooks), since iteration counts differ and the k-means
   initialization dominates the variance of whole fits;
3. one E-step's component log-likelihoods for D = 50, 200, 500: the Woodbury /
   determinant-lemma form against the dense Cholesky log-density on the
   reconstructed covariances (``O(N K D d)`` against ``O(N K D^2 + K D^3)``).

Run from the repository root:
``python benchmarks/bench_mfa.py [--repeat R] [--blas-threads T]``. On a loaded
2-core machine the multi-threaded dense BLAS calls swing by 10x or more from
run to run; ``--blas-threads 1`` gives stable figures for both sides.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from _timing import blas_line, interleaved, median, spread
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from skpbd import _gauss
from skpbd.mixture import GMM, MFA, _lowrank

N_FEATURES, N_TRAIN, N_TEST, N_COMPONENTS, N_FACTORS = 50, 1000, 5000, 5, 4
SPREAD = 1.0  # std of the true means: overlapping enough that EM iterates


def make_data(seed: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
    """Train and test samples of a random MFA, and the true held-out score."""
    rng = np.random.default_rng(seed)
    k, dim, d = N_COMPONENTS, N_FEATURES, N_FACTORS
    means = SPREAD * rng.normal(size=(k, dim))
    loadings = rng.normal(size=(k, dim, d))
    noise_var = rng.uniform(0.2, 1.0, size=(k, dim))
    n = N_TRAIN + N_TEST
    labels = rng.integers(k, size=n)
    x = (
        means[labels]
        + np.einsum("nij,nj->ni", loadings[labels], rng.normal(size=(n, d)))
        + rng.normal(size=(n, dim)) * np.sqrt(noise_var[labels])
    )
    test = x[N_TRAIN:]
    log_p = _lowrank.log_pdf(test, means, loadings, noise_var) - np.log(k)
    peak = log_p.max(axis=1, keepdims=True)
    true_score = float((np.log(np.exp(log_p - peak).sum(axis=1)) + peak[:, 0]).mean())
    return x[:N_TRAIN], test, true_score


def models(**params) -> dict:
    common = {"n_components": N_COMPONENTS, "random_state": 0, **params}
    return {
        "GMM full (skpbd, baseline)": lambda: GMM(**common),
        "GaussianMixture full (sklearn)": lambda: GaussianMixture(**common),
        "MFA d=4 diagonal": lambda: MFA(n_factors=N_FACTORS, **common),
        "MFA d=4 isotropic": lambda: MFA(
            n_factors=N_FACTORS, noise="isotropic", **common
        ),
    }


def _quiet_fit(make, train):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return make().fit(train)


def bench_fit(train, test, repeat: int) -> None:
    makers = models(max_iter=200, tol=1e-3)
    times = interleaved(
        {name: (lambda m=m: _quiet_fit(m, train)) for name, m in makers.items()},
        repeat=repeat,
    )
    base = median(times[next(iter(makers))])
    print("1. fit to convergence (tol=1e-3)")
    print(
        f"   {'model':32s} {'fit ms [min-max]':>24s} {'x base':>7s} {'iters':>6s} "
        f"{'train ll':>9s} {'test ll':>9s}"
    )
    for name, make in makers.items():
        model = _quiet_fit(make, train)
        print(
            f"   {name:32s} {spread(times[name]):>24s} "
            f"{median(times[name]) / base:7.2f} {model.n_iter_:6d} "
            f"{model.score(train):9.2f} {model.score(test):9.2f}"
        )


def bench_iteration(train, repeat: int) -> None:
    fns = {}
    for name, make in models(max_iter=200, tol=1e-3).items():
        model = _quiet_fit(make, train)
        if not hasattr(model, "_em_data"):
            continue  # scikit-learn's loop is private: compared in 1. only
        data = model._em_data(train)
        fns[name] = lambda m=model, z=data: m._m_step(z, m._e_step(z)[1])
    times = interleaved(fns, repeat=repeat, number=10)
    base = median(times[next(iter(fns))])
    print("\n2. one EM iteration (the engine's E-step + the model's M-step)")
    for name, values in times.items():
        print(
            f"   {name:32s} {spread(values):>22s}   {median(values) / base:5.2f} x base"
        )


def _e_step_row(rng, dim: int, repeat: int) -> str:
    k, d, n = N_COMPONENTS, N_FACTORS, N_TRAIN
    x = rng.normal(size=(n, dim))
    means = rng.normal(size=(k, dim))
    loadings = rng.normal(size=(k, dim, d))
    noise_var = rng.uniform(0.2, 1.0, size=(k, dim))
    cov = _lowrank.reconstruct_covariances(loadings, noise_var)

    def dense():
        return _gauss.log_pdf(x[None], means, cov).T

    def low_rank():
        return _lowrank.log_pdf(x, means, loadings, noise_var)

    times = interleaved({"dense": dense, "low": low_rank}, repeat=repeat, number=3)
    err = np.abs(low_rank() - dense()).max()
    ratio = median(times["dense"]) / median(times["low"])
    return (
        f"   D={dim:3d}: dense {spread(times['dense']):>22s}, Woodbury "
        f"{spread(times['low']):>22s}: {ratio:5.1f}x faster, max |diff| {err:.1e}"
    )


def bench_e_step(repeat: int) -> None:
    rng = np.random.default_rng(1)
    print(
        f"\n3. E-step component log-likelihoods (N={N_TRAIN}, K={N_COMPONENTS}, "
        f"d={N_FACTORS}); dense = Cholesky on the reconstructed covariances"
    )
    for dim in (N_FEATURES, 200, 500):
        print(_e_step_row(rng, dim, repeat))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=None,
        help="limit the BLAS threads (1 gives stable figures on a loaded machine)",
    )
    args = parser.parse_args()
    if args.blas_threads is not None:
        threadpool_limits(limits=args.blas_threads, user_api="blas")
    train, test, true_score = make_data()
    print(blas_line())
    print(
        f"D={N_FEATURES}, N={N_TRAIN} train / {N_TEST} held out, K={N_COMPONENTS}; "
        f"medians of {args.repeat} interleaved repeats"
    )
    print(f"held-out log-likelihood of the generating MFA: {true_score:.2f} / sample\n")
    bench_fit(train, test, args.repeat)
    bench_iteration(train, args.repeat)
    bench_e_step(args.repeat)


if __name__ == "__main__":
    main()
