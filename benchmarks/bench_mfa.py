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
   reconstructed covariances (``O(N K D d)`` against ``O(N K D^2 + K D^3)``);
4. K = 1 on real data (``load_breast_cancer``, standardized, 569 x 30, 5
   factors): the gap in mean log-likelihood to
   ``sklearn.decomposition.FactorAnalysis(5, svd_method="lapack",
   max_iter=5000, tol=1e-10)`` and the time ratio to it;
5. K > 1, before and after: MFA with the previous M-step (one EM step on the
   factors, ``_lowrank.em_step``, kept callable in this file only as
   ``OneEMStepMFA``) against the ECME M-step, same init, iterations and time;
6. the M-step path for more features (D = 100, 200): the scatter path
   (``m_step_from_moments``) against the data path (``em_step``), which
   ``_lowrank.SCATTER_MAX_FEATURES`` chooses between.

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
from sklearn.datasets import load_breast_cancer
from sklearn.decomposition import FactorAnalysis
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from skpbd import _gauss
from skpbd.mixture import GMM, MFA, _lowrank

N_FEATURES, N_TRAIN, N_TEST, N_COMPONENTS, N_FACTORS = 50, 1000, 5000, 5, 4
SPREAD = 1.0  # std of the true means: overlapping enough that EM iterates


class OneEMStepMFA(MFA):
    """The previous MFA: one EM step on the factors per M-step (benchmark only)."""

    _m_step_kernel = staticmethod(_lowrank.em_step)


def make_data(
    seed: int = 0, dim: int = N_FEATURES
) -> tuple[np.ndarray, np.ndarray, float]:
    """Train and test samples of a random MFA, and the true held-out score."""
    rng = np.random.default_rng(seed)
    k, d = N_COMPONENTS, N_FACTORS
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


def bench_factor_analysis(repeat: int) -> None:
    x = load_breast_cancer().data
    x = (x - x.mean(0)) / x.std(0)
    fns = {
        "FactorAnalysis(5, lapack, 5000 it, tol=1e-10)": lambda: FactorAnalysis(
            5, svd_method="lapack", max_iter=5000, tol=1e-10
        ).fit(x),
        "FactorAnalysis(5) defaults": lambda: FactorAnalysis(5).fit(x),
        "MFA(1, 5, reg_covar=0, 5000 it, tol=1e-10)": lambda: _quiet_fit(
            lambda: MFA(1, 5, reg_covar=0.0, max_iter=5000, tol=1e-10), x
        ),
        "MFA(1, 5, default reg_covar=1e-6, tol=1e-10)": lambda: _quiet_fit(
            lambda: MFA(1, 5, max_iter=5000, tol=1e-10), x
        ),
        "before: one EM step/iter, reg 0, 5000 it": lambda: _quiet_fit(
            lambda: OneEMStepMFA(1, 5, reg_covar=0.0, max_iter=5000, tol=1e-10), x
        ),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        fitted = {name: fn() for name, fn in fns.items()}
        times = interleaved(fns, repeat=repeat)
    anchor = next(iter(fns))
    ref = fitted[anchor].score(x)
    print(
        "\n4. K = 1, breast cancer standardized (569 x 30), 5 factors; anchor "
        f"{anchor}: {ref:.6f} / sample"
    )
    print(
        f"   {'fit':46s} {'time [min-max]':>24s} {'x anchor':>8s} {'iters':>6s} "
        f"{'ll - anchor':>12s}"
    )
    for name, model in fitted.items():
        print(
            f"   {name:46s} {spread(times[name], 1.0, 's'):>24s} "
            f"{median(times[name]) / median(times[anchor]):8.3f} "
            f"{model.n_iter_:6d} {model.score(x) - ref:12.2e}"
        )


def bench_before_after(train, test, repeat: int) -> None:
    print(
        "\n5. K > 1 before (one EM step per M-step) and after (ECME), same k-means "
        "init, tol=1e-3"
    )
    print(
        f"   {'model':40s} {'fit ms [min-max]':>24s} {'x before':>8s} {'iters':>6s} "
        f"{'train ll':>10s} {'test ll':>9s}"
    )
    for noise in ("diagonal", "isotropic"):
        common = dict(
            n_components=N_COMPONENTS,
            n_factors=N_FACTORS,
            noise=noise,
            random_state=0,
            max_iter=1000,
        )
        makers = {
            f"before, {noise}": lambda c=common: OneEMStepMFA(**c),
            f"after,  {noise}": lambda c=common: MFA(**c),
            f"before, {noise}, tol=1e-6": lambda c=common: OneEMStepMFA(**c, tol=1e-6),
        }
        times = interleaved(
            {n: (lambda m=m: _quiet_fit(m, train)) for n, m in makers.items()},
            repeat=repeat,
        )
        base = median(times[f"before, {noise}"])
        for name, make in makers.items():
            model = _quiet_fit(make, train)
            print(
                f"   {name:40s} {spread(times[name]):>24s} "
                f"{median(times[name]) / base:8.2f} {model.n_iter_:6d} "
                f"{model.score(train):10.4f} {model.score(test):9.4f}"
            )


def bench_paths(repeat: int) -> None:
    print("\n6. M-step path for more features (K=5, d=4, N=1000, tol=1e-3)")
    limit = _lowrank.SCATTER_MAX_FEATURES
    for dim in (100, 200):
        train, _, _ = make_data(dim=dim)

        def fit(path_limit, train=train):
            _lowrank.SCATTER_MAX_FEATURES = path_limit
            try:
                return _quiet_fit(
                    lambda: MFA(N_COMPONENTS, N_FACTORS, random_state=0), train
                )
            finally:
                _lowrank.SCATTER_MAX_FEATURES = limit

        fns = {"scatter": lambda: fit(10**9), "data": lambda: fit(0)}
        times = interleaved(fns, repeat=repeat)
        models = {name: fn() for name, fn in fns.items()}
        scatter, data = models["scatter"], models["data"]
        print(
            f"   D={dim}: scatter path {spread(times['scatter'])} "
            f"({scatter.n_iter_} iters, ll {scatter.score(train):.4f}), "
            f"data path {spread(times['data'])} ({data.n_iter_} iters, "
            f"ll {data.score(train):.4f}): scatter/data = "
            f"{median(times['scatter']) / median(times['data']):.2f}"
        )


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
    bench_factor_analysis(min(args.repeat, 3))
    bench_before_after(train, test, args.repeat)
    bench_paths(min(args.repeat, 3))


if __name__ == "__main__":
    main()
