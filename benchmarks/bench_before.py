"""Every public hot path against a previous version of skpbd, in one process.

Issue 9's refactor must leave each benchmark within 10% of the version before it.
The per-area scripts time their own figures; this one sweeps the public API
(fit, score_samples, predict batch and one row, predict_proba, transform, gains)
of every estimator on the same data, timing the current tree and another
checkout's ``src/skpbd`` (imported as ``skpbd_before``) interleaved, repeat by
repeat, and prints current / before per case (median of the repeats, and the
median of the per-repeat ratios, which cancels slow spells that hit both).

Run from the repository root::

    python benchmarks/bench_before.py --before /work/wt-before/src [--repeat 9]
        [--only SUBSTRING]

Fits run a fixed number of EM iterations (``tol=0``) from the same start, and
MFA also to convergence and to the same likelihood: issue 11 replaced its M-step
(fewer, dearer iterations), so the two versions stop at different likelihoods;
"to the current fit's likelihood" times the previous version for the fewest EM
iterations that reach the bound the current one stops at.
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import sys
import time
import warnings

import numpy as np
from _timing import blas_line, load_before

import skpbd


def _gmm_data(n: int, d: int, k: int = 10) -> np.ndarray:
    params = np.random.default_rng(12345)
    centres = params.normal(scale=4.0, size=(k, d))
    factors = 0.5 * params.normal(size=(k, d, d)) + np.eye(d)
    rng = np.random.default_rng(0)
    labels = rng.integers(k, size=n)
    noise = rng.normal(size=(n, d))
    return centres[labels] + np.einsum("nij,nj->ni", factors[labels], noise)


def _trajectory(n: int = 5000):
    rng = np.random.default_rng(0)
    t = rng.uniform(0.0, 1.0, size=n)
    y = np.c_[np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), t**2]
    return t[:, None], y + 0.05 * rng.normal(size=y.shape)


def _precisions_init(full: np.ndarray, cov: str) -> np.ndarray:
    """``precisions_init`` of a covariance type from (K, D, D) precisions."""
    if cov == "diag":
        return np.diagonal(full, axis1=1, axis2=2).copy()
    if cov == "spherical":
        return np.diagonal(full, axis1=1, axis2=2).mean(axis=1)
    return full[0] if cov == "tied" else full


def _current_mfa_bound(Z: np.ndarray) -> float:
    """The bound the current MFA (diagonal noise, default tol) stops at."""
    model = skpbd.MFA(4, n_factors=3, random_state=0).fit(Z[:, :2], Z[:, 2:])
    return model.lower_bound_


def _iterations_to_reach(lib, Z: np.ndarray, target: float) -> dict:
    """``max_iter`` and ``tol=0`` for the fewest EM iterations of ``lib``'s MFA
    whose bound reaches ``target`` (doubling, then bisection)."""

    def bound(n):
        model = lib.MFA(4, n_factors=3, max_iter=n, tol=0.0, random_state=0)
        return model.fit(Z[:, :2], Z[:, 2:]).lower_bound_

    low, high = 1, 8
    while bound(high) < target and high < 4096:
        low, high = high, 2 * high
    while high - low > 1:
        mid = (low + high) // 2
        low, high = (mid, high) if bound(mid) < target else (low, mid)
    print(f"  (before: {high} EM iterations reach the current bound {target:.6f})")
    return {"max_iter": high, "tol": 0.0}


def cases(lib) -> dict[str, object]:
    """Zero-argument callables of ``lib`` (a version of skpbd), by case name."""
    datasets = importlib.import_module(f"{lib.__name__}.datasets")
    frames = importlib.import_module(f"{lib.__name__}.frames")
    alignment = importlib.import_module(f"{lib.__name__}.alignment")
    out = {}
    X = _gmm_data(20_000, 4)
    Xq = _gmm_data(100_000, 4)
    t, y = _trajectory()
    tq = np.linspace(-0.1, 1.1, 10_000)[:, None]
    one = tq[:1].copy()
    for cov in ("full", "diag", "tied", "spherical"):
        start = lib.GMM(10, covariance_type=cov, max_iter=3, random_state=0).fit(X)
        init = dict(
            weights_init=start.weights_,
            means_init=start.means_,
            precisions_init=_precisions_init(start.precisions_, cov),
        )

        def fit(cov=cov, init=init):
            lib.GMM(10, covariance_type=cov, max_iter=10, tol=0.0, **init).fit(X)

        out[f"GMM({cov}).fit 20k x 4, 10 iterations"] = fit
        out[f"GMM({cov}).score_samples 100k x 4"] = lambda m=start: m.score_samples(Xq)
        reg = lib.GMM(10, covariance_type=cov, init_params="time", random_state=0)
        reg.fit(t, y)
        out[f"GMM({cov}).predict(return_cov) 10k"] = lambda m=reg: m.predict(
            tq, return_cov=True
        )
        out[f"GMM({cov}).predict(return_cov) one row"] = lambda m=reg: m.predict(
            one, return_cov=True
        )
        if cov == "full":  # one demonstration's reproduction
            out["GMM(full).predict(return_cov) 200"] = lambda m=reg: m.predict(
                tq[::50], return_cov=True
            )
        out[f"GMM({cov}).predict_proba 10k"] = lambda m=reg: m.predict_proba(tq)

    angles = np.linspace(0, 8 * np.pi, 4000)
    wy = np.c_[np.mod(angles, 2 * np.pi), np.sin(angles)]
    wy += 0.05 * np.random.default_rng(1).normal(size=wy.shape)
    wt = np.linspace(0, 1, 4000)[:, None]
    period = [None, 2 * np.pi, None]
    wrapped = lib.WrappedGMM(6, period=period, random_state=0).fit(wt, wy)
    winit = dict(
        weights_init=wrapped.weights_,
        means_init=wrapped.means_,
        precisions_init=wrapped.precisions_,
    )
    out["WrappedGMM.fit 4k x 3, 10 iterations"] = lambda: lib.WrappedGMM(
        6, period=period, max_iter=10, tol=0.0, **winit
    ).fit(wt, wy)
    out["WrappedGMM.predict(return_cov) 4k"] = lambda: wrapped.predict(
        wt, return_cov=True
    )
    out["WrappedGMM.predict(return_cov) one row"] = lambda: wrapped.predict(
        wt[:1], return_cov=True
    )
    out["WrappedGMM.score_samples 4k"] = lambda: wrapped.score_samples(wt, wy)

    Z = np.random.default_rng(0).normal(size=(5000, 12))
    Z[:, 1:] += Z[:, :1] * np.linspace(0.5, 2, 11)
    out["MFA(diag noise).fit 5k x 12, 10 iterations"] = lambda: lib.MFA(
        4, n_factors=3, max_iter=10, tol=0.0, random_state=0
    ).fit(Z[:, :2], Z[:, 2:])
    for noise in ("diagonal", "isotropic"):  # issue 11 changed the M-step
        out[f"MFA({noise}).fit 5k x 12 to convergence"] = lambda noise=noise: lib.MFA(
            4, n_factors=3, noise=noise, random_state=0
        ).fit(Z[:, :2], Z[:, 2:])
    same = {} if lib is skpbd else _iterations_to_reach(lib, Z, _current_mfa_bound(Z))
    out["MFA(diagonal).fit 5k x 12 to the current fit's likelihood"] = lambda: lib.MFA(
        4, n_factors=3, random_state=0, **same
    ).fit(Z[:, :2], Z[:, 2:])
    mfa = lib.MFA(4, n_factors=3, random_state=0).fit(Z[:, :2], Z[:, 2:])
    out["MFA.predict(return_cov) 5k"] = lambda: mfa.predict(Z[:, :2], return_cov=True)
    out["MFA.score_samples 5k"] = lambda: mfa.score_samples(Z[:, :2], Z[:, 2:])

    data = datasets.make_tp_demonstrations(n_demos=10, n_steps=200, random_state=0)
    local = frames.project(data.y, data.frames)
    tp = lib.TPGMM(5, random_state=0).fit(data.X, local)
    new = data.task.sample_frames(random_state=1)
    tx = data.X[:200]
    out["TPGMM.fit (2000, 2, 2), 20 iterations"] = lambda: lib.TPGMM(
        5, max_iter=20, tol=0.0, random_state=0
    ).fit(data.X, local)
    out["TPGMM.predict 200, cached situation"] = lambda: tp.predict(tx, new)
    demo_frames = data.frames[:200]  # one demonstration's frames, recorded per sample
    out["TPGMM.predict 200, per-row frames of one demo"] = lambda: tp.predict(
        tx, demo_frames
    )
    moving = data.task.sample_frames(200, random_state=2)
    out["TPGMM.predict 200, moving frames"] = lambda: tp.predict(tx, moving)
    out["TPGMM.score_samples 2000"] = lambda: tp.score_samples(data.X, local)

    full = lib.GMM(10, init_params="time", random_state=0).fit(t, y)
    rows = full.transform(tq[::10])
    lqr = lib.LQRImpedance().fit(rows)
    out["LQRImpedance.gains 1000 rows"] = lambda: lqr.gains(rows)
    out["LQRImpedance.gains one row"] = lambda: lqr.gains(rows[:1])
    out["LQRImpedance.transform one row"] = lambda: lqr.transform(rows[:1])
    finite = lib.LQRImpedance(horizon="finite").fit(rows)
    out["LQRImpedance(finite).gains 1000 rows"] = lambda: finite.gains(rows)
    seq = np.cumsum(np.random.default_rng(0).normal(size=(200, 2)), axis=0)
    out["dtw_path 200 x 200"] = lambda: alignment.dtw_path(seq, seq[::-1])
    return out


def _number(fn) -> int:
    """Calls per repeat so that one repeat lasts about 20 ms."""
    start = time.perf_counter()
    fn()
    once = time.perf_counter() - start
    return max(1, int(0.02 / max(once, 1e-7)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--before", required=True, help="an old checkout's src")
    parser.add_argument("--repeat", type=int, default=9)
    parser.add_argument("--only", default="", help="run cases containing this")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    old = load_before(args.before)
    print(blas_line())
    new_cases, old_cases = cases(skpbd), cases(old)
    print(f"{'case':44s} {'current':>10s} {'before':>10s}  cur/bef  [per-repeat]")
    worst = []
    for name, fn in new_cases.items():
        if args.only not in name:
            continue
        pair = {"current": fn, "before": old_cases[name]}
        number = _number(pair["before"])
        for f in pair.values():
            f()
        times = {key: [] for key in pair}
        for _ in range(args.repeat):
            for key, f in pair.items():
                start = time.perf_counter()
                for _ in range(number):
                    f()
                times[key].append((time.perf_counter() - start) / number)
        cur, bef = (
            statistics.median(times["current"]),
            statistics.median(times["before"]),
        )
        per = sorted(
            a / b for a, b in zip(times["current"], times["before"], strict=True)
        )
        ratio = statistics.median(per)
        worst.append((ratio, name))
        flag = "" if ratio <= 1.10 else "  <-- slower than 1.10"
        print(
            f"{name:44s} {cur * 1e3:9.3f}ms {bef * 1e3:9.3f}ms  {cur / bef:6.2f}"
            f"  [{ratio:.2f}; {per[0]:.2f}-{per[-1]:.2f}]{flag}"
        )
    slow = [w for w in worst if w[0] > 1.10]
    print(f"{len(worst)} cases, {len(slow)} above 1.10 (median per-repeat ratio)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
