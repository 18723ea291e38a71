"""Speed of TP-GMM (fit, reproduction, online tick) and of DTW (issue 5).

Run from the repository root::

    python benchmarks/bench_tpgmm.py [--repeat R] [--blas-threads T] [--before SRC]

Data: ``make_tp_demonstrations``, 10 demonstrations x 200 steps, 2 frames, 2-D
outputs + time; K=5. Every comparison runs both sides in this one process,
interleaved repeat by repeat, and prints medians, the min-max spread and, for
every figure, its ratio to an anchor timed in the same repeats: scikit-learn's
``GaussianMixture.score_samples`` on one 4-D row, K = 10 (fitted on 500 rows).
Ratios to the anchor hold across machines and loads; the script runs on any
checkout (``PYTHONPATH=<tree>/src``), so two versions compare ratio by ratio:

1. ``TPGMM.fit`` (default ``init_params='time'``, ``tol=1e-3``) on the local
   observations ``(2000, 2, 2)``, and ``GMM.fit`` on the same rows in global
   coordinates ``[t, y]`` (2000 x 3), same K and init. Both are also given per EM
   iteration (they do not need the same number of iterations). Goal: TPGMM fit
   <= 5 ms (report: 1-4 s; PbDlib's Python and C++: 50-100 ms).
2. Reproduction: ``predict(t, frames, return_cov=True)`` for 200 time steps with
   constant frames (product of eq. 6.0.5-6.0.7, then GMR). Goal: <= 0.1 ms
   (PbDlib: 0.2-1 ms). For reference, the same with per-query (moving) frames
   ``(200, 2, 3, 3)``, and a per-step loop in the style of PbDlib (inverse
   covariances, product and GMR for each step and component).
3. The online control tick (the goal of issue 9): ``TPGMM.transform`` of one
   query with constant frames, then ``LQRImpedance.transform``; D = 2, P = 2,
   K = 5. Goal: <= 0.24x the anchor. For reference the tick with moving frames
   (new frames ``(1, 2, 3, 3)`` every tick: product, GMR terms, GMR, gains) and
   its parts: ``transform``, ``predict`` (mean and covariance), ``gains``.
4. DTW between two 200-step 2-D trajectories: ``dtw_path`` (row-wise min-plus
   scan) against the scalar double loop over the same cost matrix; and
   ``dtw_align`` of the 10 demonstrations onto the first.

With ``--before SRC`` (a checkout's ``src`` folder, e.g. ``/work/wt-before/src``)
the prediction figures of sections 2 and 3 are also timed on that version,
imported as ``skpbd_before`` in this process and interleaved with the current
one, and each prints the ratio current / before (a refactor keeps it <= 1.1):
the median of the per-repeat wall-clock ratios and the ratio of the median CPU
times. On a shared machine set ``OPENBLAS_NUM_THREADS=1`` before the run (the
CPU time of one thread is then the figure that other processes disturb least).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import numpy as np
from _timing import blas_line, interleaved, load_before, median, spread
from scipy.spatial.distance import cdist
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from skpbd.alignment import dtw_align, dtw_path
from skpbd.control import LQRImpedance
from skpbd.datasets import make_tp_demonstrations
from skpbd.frames import project
from skpbd.mixture import GMM, TPGMM

K = 5


def _anchor():
    """scikit-learn's ``GaussianMixture.score_samples`` on one 4-D row, K = 10."""
    rng = np.random.default_rng(0)
    gm = GaussianMixture(10, random_state=0).fit(rng.standard_normal((500, 4)))
    row = rng.standard_normal((1, 4))
    return lambda: gm.score_samples(row)


ANCHOR = _anchor()


def _timed(fns, repeat, number):
    """:func:`interleaved` with the anchor as one more entry (called often enough
    per repeat to take ~300 calls, at least 25, and given per call)."""
    calls = max(25, 300 // number)

    def anchor():
        for _ in range(calls):
            ANCHOR()

    times = interleaved({**fns, "anchor": anchor}, repeat=repeat, number=number)
    times["anchor"] = [t / calls for t in times["anchor"]]
    return times


def _report(name, times, goal=None, scale=1e3, unit="ms", anchor=None, ratio_goal=None):
    line = f"  {name:<44} {spread(times, scale, unit)}"
    if anchor is not None:
        ratio = median(times) / median(anchor)
        line += f"  = {ratio:.3g}x anchor"
        if ratio_goal is not None:
            ok = ratio <= ratio_goal
            line += f"   goal <= {ratio_goal:g}x: {'met' if ok else 'NOT met'}"
    if goal is not None:
        ok = median(times) * scale <= goal
        line += f"   goal <= {goal:g} {unit}: {'met' if ok else 'NOT met'}"
    print(line)


def _ratio(name, slow, fast, goal=None):
    ratio = median(slow) / median(fast)
    line = f"  {name:<44} {ratio:.2f}x"
    if goal is not None:
        line += f"   goal >= {goal:g}x: {'met' if ratio >= goal else 'NOT met'}"
    print(line)


def bench_fit(data, local, repeat):
    print("\n1. fit, 10 demos x 200 steps, 2 frames, 2-D + time, K=5")
    tp = TPGMM(K, random_state=0).fit(data.X, local)
    gmm = GMM(K, init_params="time", random_state=0).fit(data.X, data.y)
    times = _timed(
        {
            "tpgmm": lambda: TPGMM(K, random_state=0).fit(data.X, local),
            "gmm": lambda: GMM(K, init_params="time", random_state=0).fit(
                data.X, data.y
            ),
        },
        repeat=repeat,
        number=3,
    )
    an = times["anchor"]
    _report(f"TPGMM.fit ({tp.n_iter_} EM iterations)", times["tpgmm"], 5.0, anchor=an)
    _report(
        f"GMM.fit, same rows global ({gmm.n_iter_} iterations)", times["gmm"], anchor=an
    )
    _ratio("GMM fit time / TPGMM fit time (same rows)", times["gmm"], times["tpgmm"])
    per_tp = [t / tp.n_iter_ for t in times["tpgmm"]]
    per_gmm = [t / gmm.n_iter_ for t in times["gmm"]]
    _report("TPGMM per EM iteration", per_tp, scale=1e6, unit="us")
    _report("GMM per EM iteration", per_gmm, scale=1e6, unit="us")
    print(
        f"  TPGMM / GMM time per iteration: {median(per_tp) / median(per_gmm):.2f} "
        "(2 frames: twice the data columns)"
    )
    return tp


def _loop_reproduction(tp, t, frames):
    """PbDlib-style reproduction: for each step and component, invert, multiply,
    condition (the baseline; not used by skpbd)."""
    d = tp.n_outputs_
    a = [np.eye(3) for _ in range(2)]
    b = [np.zeros(3) for _ in range(2)]
    for j in range(2):
        a[j][1:, 1:] = frames[j, :d, :d]
        b[j][1:] = frames[j, :d, d]
    means = np.empty((len(t), d))
    covs = np.empty((len(t), d, d))
    for n, tn in enumerate(t[:, 0]):
        mus, sigmas, h = [], [], []
        for i in range(K):
            prec = np.zeros((3, 3))
            info = np.zeros(3)
            for j in range(2):
                s = a[j] @ tp.covariances_[i, j] @ a[j].T
                inv = np.linalg.inv(s)
                prec += inv
                info += inv @ (a[j] @ tp.means_[i, j] + b[j])
            sigma = np.linalg.inv(prec)
            mu = sigma @ info
            h.append(
                tp.weights_[i]
                * np.exp(-0.5 * (tn - mu[0]) ** 2 / sigma[0, 0])
                / np.sqrt(2 * np.pi * sigma[0, 0])
            )
            slope = sigma[1:, :1] / sigma[0, 0]
            mus.append(mu[1:] + slope[:, 0] * (tn - mu[0]))
            sigmas.append(sigma[1:, 1:] - slope @ sigma[:1, 1:])
        h = np.array(h) / np.sum(h)
        mus = np.array(mus)
        means[n] = h @ mus
        dev = mus - means[n]
        covs[n] = np.einsum("k,kij->ij", h, np.array(sigmas)) + (dev.T * h) @ dev
    return means, covs


def bench_reproduction(tp, data, repeat):
    print("\n2. reproduction, 200 steps, product + GMR mean and covariance")
    t = data.X[:200]
    frames = data.task.sample_frames(random_state=1)
    moving = data.task.sample_frames(200, random_state=2)
    ref_mean, ref_cov = _loop_reproduction(tp, t, frames)
    mean, cov = tp.predict(t, frames, return_cov=True)
    err = max(np.abs(mean - ref_mean).max(), np.abs(cov - ref_cov).max())
    print(f"  max |skpbd - per-step loop| over means and covariances: {err:.1e}")
    other = data.task.sample_frames(random_state=4)
    state = {"n": 0}

    def new_situation():  # alternate two situations: the product is rebuilt
        state["n"] ^= 1
        return tp.predict(t, (frames, other)[state["n"]], return_cov=True)

    times = _timed(
        {
            "const": lambda: tp.predict(t, frames, return_cov=True),
            "new": new_situation,
            "moving": lambda: tp.predict(t, moving, return_cov=True),
        },
        repeat=repeat,
        number=200,
    )
    loop = interleaved(
        {"loop": lambda: _loop_reproduction(tp, t, frames)}, repeat=repeat, number=1
    )["loop"]
    an = times["anchor"]
    _report("constant frames (2, 3, 3)", times["const"], 0.1, anchor=an)
    _report("  a new situation every call", times["new"], 0.1, anchor=an)
    _report("moving frames (200, 2, 3, 3)", times["moving"], anchor=an)
    _report("per-step loop, PbDlib style (baseline)", loop)
    _ratio("speed-up over the per-step loop", loop, times["const"])


def bench_tick(tp, data, repeat):
    print("\n3. online tick: TPGMM.transform (one query) -> LQRImpedance")
    t = data.X[:200]
    lqr = LQRImpedance(control_cost=1e-2).fit(tp.transform(t[:5], data.situations[0]))
    rng = np.random.default_rng(0)
    queries = t[rng.integers(200, size=64)][:, None, :].copy()
    frames = data.task.sample_frames(64, random_state=3)[:, None].copy()
    constant = data.task.sample_frames(random_state=1)
    state = {"n": 0}

    def tick():  # the goal: constant frames
        n = state["n"] = (state["n"] + 1) % 64
        return lqr.transform(tp.transform(queries[n], constant))

    def moving_tick():
        n = state["n"] = (state["n"] + 1) % 64
        return lqr.gains(tp.transform(queries[n], frames[n]))

    def predict_only():
        n = state["n"] = (state["n"] + 1) % 64
        return tp.predict(queries[n], frames[n], return_cov=True)

    def transform_only():
        n = state["n"] = (state["n"] + 1) % 64
        return tp.transform(queries[n], frames[n])

    row = tp.transform(queries[0], frames[0])
    times = _timed(
        {
            "tick": tick,
            "moving": moving_tick,
            "transform": transform_only,
            "predict": predict_only,
            "gains": lambda: lqr.gains(row),
        },
        # Many short repeats: the machine's speed drifts in spells of seconds,
        # and the median of many short samples is the typical tick.
        repeat=max(3 * repeat, 25),
        number=300,
    )
    us = {"scale": 1e6, "unit": "us", "anchor": times["anchor"]}
    _report("anchor: GaussianMixture.score_samples, 1 row", times["anchor"], **us)
    _report(
        "tick, constant frames (transform + LQR)", times["tick"], ratio_goal=0.24, **us
    )
    _report("tick, moving frames (transform + gains)", times["moving"], **us)
    _report("  TPGMM.transform alone, moving frames", times["transform"], **us)
    _report("  TPGMM.predict alone, moving frames", times["predict"], **us)
    _report("  LQRImpedance.gains alone", times["gains"], **us)


def _dtw_loop(x, y):
    cost = cdist(x, y).tolist()
    t1, t2 = len(x), len(y)
    acc = [[np.inf] * (t2 + 1) for _ in range(t1 + 1)]
    acc[0][0] = 0.0
    for i in range(1, t1 + 1):
        row, prev, c = acc[i], acc[i - 1], cost[i - 1]
        for j in range(1, t2 + 1):
            row[j] = c[j - 1] + min(prev[j - 1], prev[j], row[j - 1])
    return acc[t1][t2]


def _prediction_calls(tp, lqr, data):
    """The prediction figures of sections 2 and 3 as calls on one model."""
    t = data.X[:200]
    frames = data.task.sample_frames(random_state=1)
    other = data.task.sample_frames(random_state=4)
    moving = data.task.sample_frames(200, random_state=2)
    rng = np.random.default_rng(0)
    queries = t[rng.integers(200, size=64)][:, None, :].copy()
    per_tick = data.task.sample_frames(64, random_state=3)[:, None].copy()
    state = {"new": 0, "tick": 0, "moving": 0}

    def new_situation():
        state["new"] ^= 1
        return tp.predict(t, (frames, other)[state["new"]], return_cov=True)

    def tick():
        n = state["tick"] = (state["tick"] + 1) % 64
        return lqr.transform(tp.transform(queries[n], frames))

    def moving_tick():
        n = state["moving"] = (state["moving"] + 1) % 64
        return lqr.gains(tp.transform(queries[n], per_tick[n]))

    return {
        "reproduction, a new situation every call": (new_situation, 100),
        "reproduction, moving frames (200, 2, 3, 3)": (
            lambda: tp.predict(t, moving, return_cov=True),
            10,
        ),
        "  the same, mean only (as bench_before.py)": (
            lambda: tp.predict(t, moving),
            10,
        ),
        "tick, constant frames": (tick, 300),
        "tick, moving frames (+ gains)": (moving_tick, 300),
    }


def _both_clocks(fns, repeat, number):
    """Seconds per call of each function by wall clock and by CPU time
    (``time.process_time``: what a busy machine's other processes do not
    add), one value per repeat, the functions interleaved repeat by repeat."""
    for fn in fns.values():
        fn()
    wall = {name: [] for name in fns}
    cpu = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            for _ in range(number):
                fn()
            cpu[name].append((time.process_time() - start_cpu) / number)
            wall[name].append((time.perf_counter() - start) / number)
    return wall, cpu


def bench_before(data, local, before, repeat):
    print("\n5. current / before (both versions in this process, interleaved)")
    calls = {}
    for name, package in (("ours", sys.modules["skpbd"]), ("before", before)):
        tp = package.mixture.TPGMM(K, random_state=0).fit(data.X, local)
        rows = tp.transform(data.X[:5], data.situations[0])
        lqr = package.control.LQRImpedance(control_cost=1e-2).fit(rows)
        calls[name] = _prediction_calls(tp, lqr, data)
    print(f"  {'':<44} wall (per repeat)   CPU time")
    for figure in calls["ours"]:
        number = calls["ours"][figure][1]
        wall, cpu = _both_clocks(
            {name: calls[name][figure][0] for name in calls},
            repeat=max(3 * repeat, 15),
            number=number,
        )
        pairs = zip(wall["ours"], wall["before"], strict=True)
        per_repeat = median([a / b for a, b in pairs])
        ratio_cpu = median(cpu["ours"]) / median(cpu["before"])
        print(
            f"  {figure:<44} {per_repeat:.2f}                {ratio_cpu:.2f}"
            "   (refactor: <= 1.1)"
        )


def bench_dtw(data, repeat):
    print("\n4. DTW, 200 x 200 steps, 2-D")
    x, y = data.demos[0], data.demos[1]
    _, cost = dtw_path(x, y)
    assert abs(cost - _dtw_loop(x, y)) <= 1e-9 * cost
    times = _timed(
        {
            "path": lambda: dtw_path(x, y),
            "loop": lambda: _dtw_loop(x, y),
            "band": lambda: dtw_path(x, y, band=20),
        },
        repeat=repeat,
        number=5,
    )
    an = times["anchor"]
    _report("dtw_path (row scan, with backtracking)", times["path"], anchor=an)
    _report("dtw_path, band=20", times["band"], anchor=an)
    _report("scalar double loop, cost only (baseline)", times["loop"])
    _ratio("speed-up of dtw_path over the loop", times["loop"], times["path"])
    align = interleaved(
        {"align": lambda: dtw_align(data.demos)}, repeat=repeat, number=1
    )["align"]
    _report("dtw_align, 10 demonstrations", align)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=None,
        help="limit BLAS threads (steadier figures on a loaded machine)",
    )
    parser.add_argument(
        "--before",
        default=None,
        help="src folder of another checkout: time its predictions alongside",
    )
    args = parser.parse_args(argv)
    if args.blas_threads is not None:
        threadpool_limits(args.blas_threads, user_api="blas")
    print(blas_line())
    data = make_tp_demonstrations(n_demos=10, n_steps=200, random_state=0)
    local = project(data.y, data.frames)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tp = bench_fit(data, local, args.repeat)
    bench_reproduction(tp, data, args.repeat)
    bench_tick(tp, data, args.repeat)
    bench_dtw(data, args.repeat)
    if args.before is not None:
        bench_before(data, local, load_before(args.before), args.repeat)


if __name__ == "__main__":
    main()
