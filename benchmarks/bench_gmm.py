"""Speed of GMM (EM, score_samples) and GMR against scikit-learn and gmr (issue 2).

Run from the repository root::

    python benchmarks/bench_gmm.py [--repeat R] [--blas-threads T]

Every comparison runs both sides in this one process on the same data and the
same model, interleaved repeat by repeat, and prints medians, the min-max spread
and the ratio of the medians next to the goal:

1. EM, full covariance, N=20,000, D=4, K=10, both started from the same weights,
   means and precisions: time per iteration = (fit with M2 iterations - fit with
   M1 iterations) / (M2 - M1), with ``tol=0`` so that both run exactly that many
   iterations; the fixed costs (validation, initialization, final steps) cancel.
   The log-likelihoods after M2 iterations must agree. Goal: >= 4x.
2. ``score_samples`` on 100,000 x 4 with the fitted K=10 model. Goal: >= 4x.
3. GMR mean and covariance for 10,000 queries (1 input, 3 outputs, K=10) against
   ``gmr``'s means-only ``GMM.predict`` on the same model. Goal: >= 4x. With
   ``--before``, also the CPU time of the calling thread (BLAS limited to it),
   which a loaded machine's preemptions do not inflate.
4. One query (a (1, 1) float64 ndarray) of ``predict(..., return_cov=True)``,
   microseconds per call, and ``gmr``'s per-query time. Goal: <= 20 us.
5. The online goal of issue 9, as a ratio to an anchor timed in the same run:
   one GMR query (mean and covariance, figure 4) against scikit-learn's
   ``GaussianMixture.score_samples`` on one 4-D row with K = 10 (the model of
   figure 1). Goal: <= 0.08x.

With ``--before SRC`` (a checkout's ``src`` folder, e.g. ``/work/wt-before/src``)
the same figures are also timed for that version of skpbd, imported in this
process under another name and interleaved with the current one, and each
figure prints the ratio current / before (a refactor must keep them <= 1.1).

Memory is measured by ``bench_gmm_memory.py``.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from _timing import blas_line, interleaved, load_before, median, spread
from gmr import GMM as GmrGMM
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from skpbd.mixture import GMM

K = 10


def mixture_data(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples of one fixed K-component mixture with random covariances.

    The mixture depends on ``d`` only; ``rng`` draws the samples.
    """
    params = np.random.default_rng(12345)
    centers = params.normal(scale=4.0, size=(K, d))
    factors = 0.5 * params.normal(size=(K, d, d)) + np.eye(d)
    labels = rng.integers(K, size=n)
    noise = rng.normal(size=(n, d))
    return centers[labels] + np.einsum("nij,nj->ni", factors[labels], noise)


def common_start(X: np.ndarray, rng: np.random.Generator) -> dict:
    """One starting point for both libraries: K data points as means, equal
    weights, the inverse data covariance as every precision."""
    d = X.shape[1]
    precision = np.linalg.inv(np.cov(X.T))
    return {
        "weights_init": np.full(K, 1.0 / K),
        "means_init": X[rng.choice(len(X), K, replace=False)],
        "precisions_init": np.broadcast_to(precision, (K, d, d)).copy(),
    }



def before_line(times, new="ours", old="before"):
    if old in times:
        ratio = median(times[new]) / median(times[old])
        print(f"   current / before {ratio:.2f}  (refactor: <= 1.1)")


def bench_em(X, start, repeat, before=None, m1=5, m2=45):
    def fit(cls, m):
        # init_params='random' is the cheapest initialization; both libraries
        # then overwrite it with the user start.
        return cls(
            n_components=K,
            covariance_type="full",
            tol=0.0,
            max_iter=m,
            init_params="random",
            random_state=0,
            **start,
        ).fit(X)

    classes = [("ours", GMM), ("sklearn", GaussianMixture)]
    if before is not None:
        classes.append(("before", before.mixture.GMM))
    times = interleaved(
        {
            (name, m): (lambda cls=cls, m=m: fit(cls, m))
            for name, cls in classes
            for m in (m1, m2)
        },
        repeat=repeat,
    )
    per_iter = {
        name: [
            (b - a) / (m2 - m1)
            for a, b in zip(times[name, m1], times[name, m2], strict=True)
        ]
        for name, _ in classes
    }
    ours, theirs = fit(GMM, m2), fit(GaussianMixture, m2)
    ll_ours, ll_sk = ours.score(X), theirs.score(X)
    print(f"1. EM full, N={len(X)}, D={X.shape[1]}, K={K}, iterations {m1}->{m2}")
    for name in ("ours", "sklearn"):
        print(f"   {name:8s} per iteration {spread(per_iter[name])}")
    ratio = median(per_iter["sklearn"]) / median(per_iter["ours"])
    print(f"   ratio sklearn/ours {ratio:.1f}x  (goal >= 4x)")
    before_line(per_iter)
    print(
        f"   mean log-likelihood after {m2} iterations: ours {ll_ours:.12f}, "
        f"sklearn {ll_sk:.12f}, rel. diff {abs(ll_ours - ll_sk) / abs(ll_sk):.1e}; "
        f"lower_bound_ rel. diff "
        f"{abs(ours.lower_bound_ - theirs.lower_bound_) / abs(theirs.lower_bound_):.1e}"
    )
    print(
        "   max |means diff| "
        f"{np.abs(ours.means_ - theirs.means_).max():.1e}, max |cov diff| "
        f"{np.abs(ours.covariances_ - theirs.covariances_).max():.1e}"
    )
    return ours, theirs


def bench_score_samples(ours, theirs, Xq, repeat, old=None):
    fns = {
        "ours": lambda: ours.score_samples(Xq),
        "sklearn": lambda: theirs.score_samples(Xq),
    }
    if old is not None:
        fns["before"] = lambda: old.score_samples(Xq)
    times = interleaved(fns, repeat=repeat)
    diff = np.abs(ours.score_samples(Xq) - theirs.score_samples(Xq)).max()
    print(f"2. score_samples {Xq.shape[0]} x {Xq.shape[1]}, K={K}")
    for name in times:
        print(f"   {name:8s} {spread(times[name])}")
    ratio = median(times["sklearn"]) / median(times["ours"])
    print(f"   ratio sklearn/ours {ratio:.1f}x  (goal >= 4x); max |diff| {diff:.1e}")
    before_line(times)


def gmr_model(rng, gmm_class=GMM):
    """A K=10 joint model of [t, y] with 1 input and 3 outputs, and gmr's copy."""
    t = rng.uniform(0.0, 1.0, size=5000)
    y = np.c_[np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), t**2]
    y += 0.05 * rng.normal(size=y.shape)
    ours = gmm_class(n_components=K, init_params="time", random_state=0)
    ours.fit(t[:, None], y)
    theirs = GmrGMM(
        n_components=K,
        priors=ours.weights_,
        means=ours.means_,
        covariances=ours.covariances_,
    )
    return ours, theirs


def bench_gmr(ours, theirs, repeat, old=None, n_queries=10_000):
    t_q = np.linspace(-0.1, 1.1, n_queries)[:, None]
    inputs = np.array([0])
    fns = {
        "ours (mean+cov)": lambda: ours.predict(t_q, return_cov=True),
        "gmr (mean only)": lambda: theirs.predict(inputs, t_q),
    }
    if old is not None:
        fns["before"] = lambda: old.predict(t_q, return_cov=True)
    times = interleaved(fns, repeat=repeat)
    mean, cov = ours.predict(t_q, return_cov=True)
    mean_diff = np.abs(mean - theirs.predict(inputs, t_q)).max()
    # Covariance oracle on a few queries: gmr's conditional mixture collapsed to
    # one Gaussian (moment matching, eq. 3.0.14).
    picks = np.linspace(0, n_queries - 1, 7).astype(int)
    cov_diff = max(
        np.abs(cov[i] - theirs.condition(inputs, t_q[i]).to_mvn().covariance).max()
        for i in picks
    )
    print(f"3. GMR {n_queries} queries, 1 input -> 3 outputs, K={K}")
    for name in times:
        print(f"   {name:16s} {spread(times[name])}")
    ratio = median(times["gmr (mean only)"]) / median(times["ours (mean+cov)"])
    print(
        f"   ratio gmr/ours {ratio:.1f}x  (goal >= 4x); max |mean diff| "
        f"{mean_diff:.1e}; max |cov diff| on {len(picks)} queries {cov_diff:.1e}"
    )
    before_line(times, "ours (mean+cov)")
    if old is not None:
        # On a loaded machine the call after gmr's (two BLAS threads, ~0.1 s)
        # is often preempted for a time slice; the CPU time of this thread,
        # with BLAS on this thread only, is not.
        with threadpool_limits(1, user_api="blas"):
            cpu = cpu_interleaved(
                {"ours": fns["ours (mean+cov)"], "before": fns["before"]},
                repeat=3 * repeat,
            )
        print(
            f"   CPU time, one BLAS thread: ours {spread(cpu['ours'])}, before "
            f"{spread(cpu['before'])}"
        )
        before_line(cpu)


def cpu_interleaved(fns, repeat):
    """Like ``_timing.interleaved``, in CPU seconds of the calling thread."""
    for fn in fns.values():
        fn()
    times = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            start = time.thread_time()
            fn()
            times[name].append(time.thread_time() - start)
    return times


def bench_online(ours, theirs, anchor, repeat, old=None):
    x = np.array([[0.37]])
    row = np.array([[0.3, -1.2, 2.0, 0.7]])
    inputs = np.array([0])
    fns = {
        "ours": lambda: ours.predict(x, return_cov=True),
        "anchor": lambda: anchor.score_samples(row),
    }
    if old is not None:
        fns["before"] = lambda: old.predict(x, return_cov=True)
    times = interleaved(fns, repeat=repeat, number=2000)
    gmr_t = interleaved(
        {"gmr": lambda: theirs.predict(inputs, x)}, repeat=repeat, number=200
    )["gmr"]
    ours_t = times["ours"]
    mean, cov = ours.predict(x, return_cov=True)
    batch_mean, batch_cov = ours.predict(np.repeat(x, 2, axis=0), return_cov=True)
    agree = max(np.abs(mean - batch_mean[:1]).max(), np.abs(cov - batch_cov[:1]).max())
    print("4. online: one (1, 1) float64 query, predict(return_cov=True)")
    print(f"   ours          {spread(ours_t, 1e6, 'us')} per call (goal <= 20 us)")
    print(f"   gmr mean only {spread(gmr_t, 1e6, 'us')} per call")
    print(
        f"   ratio gmr/ours {median(gmr_t) / median(ours_t):.0f}x; one-row lane vs "
        f"batch path max |diff| {agree:.1e}"
    )
    before_line(times)
    print(
        "5. online goal: one GMR query (mean + cov) / sklearn "
        "GaussianMixture.score_samples of one 4-D row, K=10"
    )
    print(f"   anchor        {spread(times['anchor'], 1e6, 'us')} per call")
    ratio = median(ours_t) / median(times["anchor"])
    print(f"   ratio ours/anchor {ratio:.3f}x  (goal <= 0.08x)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="repeats per timing")
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=None,
        help="cap the BLAS threads of both sides (threadpoolctl); default: as is",
    )
    parser.add_argument(
        "--before",
        default=None,
        help="src folder of another skpbd checkout to time alongside (ratios)",
    )
    args = parser.parse_args()
    before = None if args.before is None else load_before(args.before)
    warnings.simplefilter("ignore", ConvergenceWarning)  # tol=0 runs never converge
    if args.blas_threads is not None:
        threadpool_limits(args.blas_threads, user_api="blas")
    print(blas_line())
    rng = np.random.default_rng(0)
    X = mixture_data(20_000, 4, rng)
    ours, theirs = bench_em(X, common_start(X, rng), args.repeat, before)
    old = None
    if before is not None:
        old = before.mixture.GMM.from_parameters(
            ours.weights_, ours.means_, ours.covariances_
        )
    bench_score_samples(ours, theirs, mixture_data(100_000, 4, rng), args.repeat, old)
    state = rng.bit_generator.state
    ours_gmr, theirs_gmr = gmr_model(rng)
    old_gmr = None
    if before is not None:
        rng.bit_generator.state = state  # the same data for the same model
        old_gmr, _ = gmr_model(rng, before.mixture.GMM)
    bench_gmr(ours_gmr, theirs_gmr, args.repeat, old_gmr)
    bench_online(ours_gmr, theirs_gmr, theirs, args.repeat, old_gmr)


if __name__ == "__main__":
    main()
