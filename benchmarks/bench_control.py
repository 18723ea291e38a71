"""Speed of the minimal-intervention controller gains (issue 3).

Run from the repository root::

    python benchmarks/bench_control.py [--repeat R] [--blas-threads T] [--before SRC]
        [--online-only]

Both sides run in this one process on the same data, interleaved repeat by
repeat; medians, the min-max spread and the ratio of the medians are printed
next to the goal. ``--before SRC`` (e.g. ``/work/wt-before/src``) also loads a
previous ``skpbd`` from ``SRC`` into the same process and times it interleaved
with the current one, printing current/previous for every figure:

1. Infinite-horizon gains for N=1,000 GMR rows, D=3 (``LQRImpedance.gains``,
   closed form eq. 5.2.10, batched) against a loop of
   ``scipy.linalg.solve_continuous_are`` on ``Q = diag(Sigma_t^{-1}, 0)``,
   ``R = r I``. Goal: >= 200x, same gains to 1e-8 (relative). With
   ``--before``: the batch for D = 1, 2, 3 against the previous version.
2. Online: the gains of one row (a (1, D + D**2) float64 ndarray) for D = 1,
   2 (the planar closed form) and 3, ``gains`` and ``transform``, as a ratio
   to an anchor timed in the same run: scikit-learn's
   ``GaussianMixture.score_samples`` on one 4-D row with K = 10 (issue 9).
   Goals: ``gains`` for D = 3 <= 0.08x the anchor; with ``--before``, each
   one-row figure <= 1.10x the previous version's.
3. Finite horizon with feedforward, 1,000 steps, D=3 (the backward Riccati
   recursion): time, and its ratio to the infinite-horizon batch of 1.
4. For information: one ``solve_continuous_are`` of the D=3 double integrator,
   ours (ordered Schur, balancing, Newton refinement) against scipy's; and the
   per-row ARE path of ``LQRImpedance`` (a matrix velocity cost, no closed form).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from _timing import blas_line, interleaved, median, spread
from scipy import linalg
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from skpbd.control import LQRImpedance, double_integrator, solve_continuous_are

N, D, R = 1000, 3, 1e-2


def load_before(src: str):
    """``skpbd.control`` of another source tree, loaded beside the current one.

    The current package is imported first; its modules are set aside, the other
    tree is imported under the same names, renamed ``before_skpbd...``, and the
    current modules are put back.
    """
    import skpbd.control  # noqa: F401  (the current tree, imported first)

    current = {k: m for k, m in sys.modules.items() if k.split(".")[0] == "skpbd"}
    for k in current:
        del sys.modules[k]
    sys.path.insert(0, src)
    try:
        import skpbd.control as before
    finally:
        sys.path.remove(src)
    for k in [k for k in sys.modules if k.split(".")[0] == "skpbd"]:
        sys.modules["before_" + k] = sys.modules.pop(k)
    sys.modules.update(current)
    return before


def versus(times: dict, name: str, base: str) -> str:
    """``name/base`` ratio of the medians, formatted."""
    return f"{median(times[name]) / median(times[base]):.2f}"


def gmr_rows(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """Rows ``[mean, vec(cov)]`` with covariances of condition number up to ~1e3."""
    x = rng.normal(size=(n, d, d))
    cov = 0.01 * (x @ np.swapaxes(x, 1, 2) + 0.05 * np.eye(d))
    return np.hstack([rng.normal(size=(n, d)), cov.reshape(n, -1)])


def scipy_gains(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b = double_integrator(D)
    cov = rows[:, D:].reshape(-1, D, D)
    kp = np.empty_like(cov)
    kv = np.empty_like(cov)
    for t in range(len(rows)):
        q = linalg.block_diag(np.linalg.inv(cov[t]), np.zeros((D, D)))
        p = linalg.solve_continuous_are(a, b, q, R * np.eye(D))
        k = b.T @ p / R
        kp[t], kv[t] = k[:, :D], k[:, D:]
    return kp, kv


def relative_diff(got: np.ndarray, want: np.ndarray) -> float:
    """Largest per-row ``max|got - want| / max|want|``."""
    num = np.abs(got - want).max(axis=(1, 2))
    return float((num / np.abs(want).max(axis=(1, 2))).max())


def bench_infinite(rows, repeat, before):
    est = LQRImpedance(control_cost=R).fit(rows)
    fns = {
        "ours (batch)": lambda: est.gains(rows),
        "scipy loop": lambda: scipy_gains(rows),
    }
    times = interleaved(fns, repeat=repeat)
    kp, kv, _ = est.gains(rows)
    kp_ref, kv_ref = scipy_gains(rows)
    diff = max(relative_diff(kp, kp_ref), relative_diff(kv, kv_ref))
    print(f"1. infinite-horizon gains, N={N} rows, D={D}")
    for name in times:
        print(f"   {name:14s} {spread(times[name])}")
    ratio = median(times["scipy loop"]) / median(times["ours (batch)"])
    print(
        f"   ratio scipy/ours {ratio:.0f}x  (goal >= 200x); max relative gain "
        f"diff {diff:.1e} (goal <= 1e-8)"
    )
    if before is not None:
        # The batch against the previous version for D = 1, 2 (planar), 3,
        # timed apart from the slow scipy loop (20 calls per repeat).
        fns = {}
        for d in (1, 2, 3):
            d_rows = rows if d == D else gmr_rows(N, d, np.random.default_rng(0))
            new = LQRImpedance(control_cost=R).fit(d_rows)
            old = before.LQRImpedance(control_cost=R).fit(d_rows)
            fns[f"ours D={d}"] = lambda e=new, r=d_rows: e.gains(r)
            fns[f"before D={d}"] = lambda e=old, r=d_rows: e.gains(r)
        batch = interleaved(fns, repeat=repeat, number=20)
        for d in (1, 2, 3):
            print(
                f"   batch D={d}: ours {spread(batch[f'ours D={d}'])}, before "
                f"{spread(batch[f'before D={d}'])}, ours/before "
                f"{versus(batch, f'ours D={d}', f'before D={d}')}"
            )
    return median(times["ours (batch)"])


def anchor_model() -> tuple[GaussianMixture, np.ndarray]:
    """The anchor of issue 9: a fitted K = 10 GaussianMixture and one 4-D row."""
    rng = np.random.default_rng(1)
    data = rng.normal(size=(500, 4))
    return GaussianMixture(10, random_state=0).fit(data), data[:1].copy()


def bench_online(rows, repeat, before):
    """One row through ``gains`` and ``transform`` for D = 1, 2, 3 (2: planar)."""
    gmm, query = anchor_model()
    fns = {"anchor": lambda: gmm.score_samples(query)}
    lanes = {}
    for d in (1, 2, 3):
        d_rows = rows if d == D else gmr_rows(2, d, np.random.default_rng(0))
        est = LQRImpedance(control_cost=R).fit(d_rows)
        row = d_rows[:1].copy()
        lanes[d] = (est, row, d_rows[:2])
        fns[f"gains D={d}"] = lambda e=est, r=row: e.gains(r)
        fns[f"transform D={d}"] = lambda e=est, r=row: e.transform(r)
        if before is not None:
            old = before.LQRImpedance(control_cost=R).fit(d_rows)
            fns[f"before gains D={d}"] = lambda e=old, r=row: e.gains(r)
            fns[f"before transform D={d}"] = lambda e=old, r=row: e.transform(r)
    # Many short samples (100 calls each): a burst of load hits few of them,
    # and both versions alike.
    times = interleaved(fns, repeat=5 * repeat, number=100)
    anchor = median(times["anchor"])
    print(f"2. online: one float64 row [mean, vec(cov)], D = 1, 2, 3 (D={D}: the goal)")
    for name in times:
        goal = "  (goal <= 0.08x)" if name == f"gains D={D}" else ""
        print(
            f"   {name:22s} {spread(times[name], 1e6, 'us')} per call, "
            f"{median(times[name]) / anchor:.3f}x the anchor{goal}"
        )
    print("   anchor: sklearn GaussianMixture(10).score_samples, one 4-D row")
    if before is not None:
        for d in (1, 2, 3):
            print(
                f"   ours/before D={d}: gains "
                f"{versus(times, f'gains D={d}', f'before gains D={d}')}, transform "
                f"{versus(times, f'transform D={d}', f'before transform D={d}')}"
                "  (goal <= 1.10)"
            )
    agree = 0.0
    for est, row, two in lanes.values():
        one, batch = est.gains(row), est.gains(two)
        for got, want in (
            (one.stiffness, batch.stiffness),
            (one.damping, batch.damping),
        ):
            agree = max(agree, np.abs(got[0] - want[0]).max() / np.abs(want[0]).max())
    print(f"   one-row lane vs batch path (D = 1, 2, 3), max relative diff {agree:.1e}")


def bench_finite(rows, t_infinite, repeat, before):
    kw = {"horizon": "finite", "dt": 0.01, "control_cost": R, "feedforward": True}
    est = LQRImpedance(**kw).fit(rows)
    fns = {"finite": lambda: est.gains(rows)}
    if before is not None:
        old = before.LQRImpedance(**kw).fit(rows)
        fns["before"] = lambda: old.gains(rows)
    times = interleaved(fns, repeat=repeat)
    print(f"3. finite horizon with feedforward, {N} steps, D={D}")
    print(f"   time  {spread(times['finite'])}")
    print(
        f"   ratio finite/infinite-batch {median(times['finite']) / t_infinite:.1f}x "
        "(a sequential recursion against one batched closed form)"
    )
    if before is not None:
        print(f"   ours/before {versus(times, 'finite', 'before')}")


def bench_are(rows, repeat, before):
    a, b = double_integrator(D)
    cov = rows[0, D:].reshape(D, D)
    q = linalg.block_diag(np.linalg.inv(cov), np.zeros((D, D)))
    r = R * np.eye(D)
    fns = {
        "ours": lambda: solve_continuous_are(a, b, q, r),
        "scipy": lambda: linalg.solve_continuous_are(a, b, q, r),
    }
    if before is not None:
        fns["before"] = lambda: before.solve_continuous_are(a, b, q, r)
    times = interleaved(fns, repeat=repeat, number=50)
    p, p_ref = solve_continuous_are(a, b, q, r), linalg.solve_continuous_are(a, b, q, r)
    kw = {"control_cost": R, "velocity_cost": np.diag([0.1, 0.2, 0.3])}
    general = LQRImpedance(**kw).fit(rows[:100])
    gen = {"g": lambda: general.gains(rows[:100])}
    if before is not None:
        old = before.LQRImpedance(**kw).fit(rows[:100])
        gen["before"] = lambda: old.gains(rows[:100])
    t_gen = interleaved(gen, repeat=3)
    print(f"4. one ARE, D={D} double integrator (n=6, m=3)")
    for name in times:
        print(f"   {name:6s} {spread(times[name], 1e6, 'us')} per call")
    print(
        f"   max relative |P diff| {np.abs(p - p_ref).max() / np.abs(p_ref).max():.1e}"
    )
    print(
        "   LQRImpedance per-row ARE path (matrix velocity cost), 100 rows: "
        f"{spread(t_gen['g'])}"
    )
    if before is not None:
        print(
            f"   ours/before: ARE {versus(times, 'ours', 'before')}, per-row ARE "
            f"path {versus(t_gen, 'g', 'before')}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="repeats per timing")
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=None,
        help="cap the BLAS threads (threadpoolctl); default: as is",
    )
    parser.add_argument(
        "--before",
        default=None,
        help="source folder of a previous skpbd to time against, same run",
    )
    parser.add_argument(
        "--online-only",
        action="store_true",
        help="run section 2 (one-row lanes) only: a few seconds",
    )
    args = parser.parse_args()
    if args.blas_threads is not None:
        threadpool_limits(args.blas_threads, user_api="blas")
    before = None if args.before is None else load_before(args.before)
    print(blas_line())
    rows = gmr_rows(N, D, np.random.default_rng(0))
    if args.online_only:
        bench_online(rows, args.repeat, before)
        return
    t_inf = bench_infinite(rows, args.repeat, before)
    bench_online(rows, args.repeat, before)
    bench_finite(rows, t_inf, args.repeat, before)
    bench_are(rows, args.repeat, before)


if __name__ == "__main__":
    main()
