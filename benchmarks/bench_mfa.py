"""MFA vs full-covariance GMM: fit time and held-out log-likelihood.

Data: D=50, N=1000 training samples (and 5000 held-out) drawn from a 5-component
mixture of factor analyzers with 4 factors each. Fitted: ``skpbd.mixture.MFA``
(K=5, d=4, diagonal and isotropic noise), ``skpbd.mixture.GMM`` (full) and
``sklearn.mixture.GaussianMixture`` (full), all with the same k-means
initialization, ``tol=1e-3`` and ``max_iter=200``; one EM iteration of each
fitted model is timed on its own (iteration counts differ). Also times one E-step
(the component log-likelihoods) through the low-rank structure against the dense
Cholesky log-density on the reconstructed covariances.

Prints medians of repeated runs and ratios against the full GMM baseline.

Run ``python benchmarks/bench_mfa.py [--repeats R]``.
"""

from __future__ import annotations

import argparse
import timeit
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from skpbd import _gauss
from skpbd.mixture import GMM, _lowrank
from skpbd.mixture._mfa import MFA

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


def models() -> dict:
    common = {"n_components": N_COMPONENTS, "max_iter": 200, "tol": 1e-3}
    return {
        "GMM full (skpbd, baseline)": lambda: GMM(random_state=0, **common),
        "GaussianMixture full (sklearn)": lambda: GaussianMixture(
            random_state=0, **common
        ),
        "MFA d=4 diagonal": lambda: MFA(n_factors=N_FACTORS, random_state=0, **common),
        "MFA d=4 isotropic": lambda: MFA(
            n_factors=N_FACTORS, noise="isotropic", random_state=0, **common
        ),
    }


def _em_iteration_time(model, train, repeats: int) -> float:
    """Median time of one E-step + M-step of a fitted model (the engine's loop)."""
    data = model._em_data(train)

    def iteration():
        model._m_step(data, model._e_step(data)[1])

    number = 10
    return float(np.median(timeit.repeat(iteration, number=number, repeat=repeats)))


def bench_fit(train, test, repeats: int) -> None:
    rows = []
    for name, make in models().items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            times = timeit.repeat(
                lambda m=make: m().fit(train), number=1, repeat=repeats
            )
            model = make().fit(train)
            score_train, score_test = model.score(train), model.score(test)
            per_iter = (
                _em_iteration_time(model, train, repeats) / 10
                if hasattr(model, "_em_data")
                else float("nan")
            )
        rows.append(
            (
                name,
                float(np.median(times)),
                model.n_iter_,
                per_iter,
                score_train,
                score_test,
            )
        )
    base_fit, base_iter = rows[0][1], rows[0][3]
    print(
        f"{'model':32s} {'fit [ms]':>9s} {'x base':>7s} {'iters':>6s} "
        f"{'ms/iter':>8s} {'x base':>7s} {'train ll':>9s} {'test ll':>9s}"
    )
    for name, fit, n_iter, per_iter, train_ll, test_ll in rows:
        print(
            f"{name:32s} {1e3 * fit:9.1f} {fit / base_fit:7.2f} {n_iter:6d} "
            f"{1e3 * per_iter:8.2f} {per_iter / base_iter:7.2f} "
            f"{train_ll:9.2f} {test_ll:9.2f}"
        )
    print(
        "(fit: whole fit with k-means init, median; ms/iter: one E+M step of "
        "the fitted model, median; ll: mean log-likelihood per sample)"
    )


def bench_e_step(train, repeats: int) -> None:
    mfa = MFA(N_COMPONENTS, N_FACTORS, random_state=0).fit(train)
    args = (train, mfa.means_, mfa.loadings_, mfa.noise_variance_)
    cov = mfa.covariances_
    number = 20
    low = (
        np.median(
            timeit.repeat(
                lambda: _lowrank.log_pdf(*args), number=number, repeat=repeats
            )
        )
        / number
    )
    dense = (
        np.median(
            timeit.repeat(
                lambda: _gauss.log_pdf(train[None], mfa.means_, cov),
                number=number,
                repeat=repeats,
            )
        )
        / number
    )
    err = np.abs(
        _lowrank.log_pdf(*args) - _gauss.log_pdf(train[None], mfa.means_, cov).T
    ).max()
    print(
        f"\nE-step log-likelihoods (N={N_TRAIN}, K={N_COMPONENTS}, "
        f"D={N_FEATURES}, d={N_FACTORS}):"
    )
    print(f"  dense Cholesky on covariances_ {1e3 * dense:7.2f} ms (baseline)")
    print(
        f"  Woodbury + determinant lemma   {1e3 * low:7.2f} ms  "
        f"({dense / low:.1f}x faster; max |difference| {err:.1e})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    train, test, true_score = make_data()
    print(
        f"D={N_FEATURES}, N={N_TRAIN} train / {N_TEST} test, K={N_COMPONENTS}; "
        f"median of {args.repeats} fits"
    )
    print(f"held-out log-likelihood of the generating MFA: {true_score:.2f} / sample\n")
    bench_fit(train, test, args.repeats)
    bench_e_step(train, args.repeats)


if __name__ == "__main__":
    main()
