"""Which side is right where a refactor moved a snapshot output by more than 1e-12.

``regression_snapshot.py compare`` reports three ordinary outputs that moved by
more than 1e-12 relative between main at b8a98d2 and the refactored kernels:
``gmm_full_condition_cov``, ``lqr_infinite_stiffness`` and ``tp_score``. This
script recomputes each of them in 40-digit arithmetic (mpmath) from the inputs
each version actually used, so that the two questions are separated:

* is each version's output correct for its own inputs (error against the exact
  value of the same inputs)?
* did the inputs themselves move (parameters after EM, GMR rows), and by how much
  does the exact function amplify that?

Run from the repository root with the ``bench`` extra and an old checkout::

    python benchmarks/snapshot_exact.py --before /work/wt-before/src \
        --snapshot /work/snapshot/before.npz

The snapshot file is the one ``regression_snapshot.py save`` wrote on the old
version (it holds the old GMR rows that fed the old LQR gains).
"""

from __future__ import annotations

import argparse
import sys

import mpmath as mp
import numpy as np
from _timing import load_before

import skpbd
from skpbd import GMM, LQRImpedance
from skpbd.datasets import make_demonstrations, make_tp_demonstrations
from skpbd.frames import project

mp.mp.dps = 40


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """``max |a - b| / max |b|``, the measure of ``regression_snapshot.py``."""
    return float(np.abs(a - b).max() / np.abs(b).max())


def _mat(a: np.ndarray) -> mp.matrix:
    """A 40-digit copy of a float64 vector (a column) or matrix."""
    return mp.matrix(np.asarray(a).tolist())


def _log_normal(x, mu, cov) -> mp.mpf:
    d = x - mu
    quad = (d.T * mp.inverse(cov) * d)[0]
    return -(mp.log(mp.det(cov)) + len(mu) * mp.log(2 * mp.pi) + quad) / 2


def exact_condition_cov(weights, means, covs, x_in, i_in, i_out) -> np.ndarray:
    """Eq. 3.0.5, 3.0.3-3.0.4 and 3.0.14 per query, in 40 digits."""
    out = []
    for x in x_in:
        xv = _mat(x)
        logs, mus, conds = [], [], []
        for k in range(len(weights)):
            s_ii = _mat(covs[k][np.ix_(i_in, i_in)])
            s_oi = _mat(covs[k][np.ix_(i_out, i_in)])
            s_oo = _mat(covs[k][np.ix_(i_out, i_out)])
            m_i, m_o = _mat(means[k][i_in]), _mat(means[k][i_out])
            inv = mp.inverse(s_ii)
            logs.append(mp.log(weights[k]) + _log_normal(xv, m_i, s_ii))
            mus.append(m_o + s_oi * inv * (xv - m_i))
            conds.append(s_oo - s_oi * inv * s_oi.T)
        top = max(logs)
        h = [mp.e ** (v - top) for v in logs]
        total = sum(h)
        h = [v / total for v in h]
        mean = sum((h[k] * mus[k] for k in range(len(h))), mp.zeros(len(i_out), 1))
        cov = mp.zeros(len(i_out), len(i_out))
        for k in range(len(h)):
            dev = mus[k] - mean
            cov += h[k] * (conds[k] + dev * dev.T)
        out.append(np.array(cov.tolist(), dtype=float))
    return np.array(out)


def exact_stiffness(rows: np.ndarray) -> np.ndarray:
    """``Kp = Sigma^{-1/2}`` (eq. 5.2.10, unit costs) of ``[mean, vec(cov)]`` rows."""
    d = int(round((-1 + (1 + 4 * rows.shape[1]) ** 0.5) / 2))
    out = []
    for row in rows:
        cov = _mat(row[d:].reshape(d, d))
        vals, vecs = mp.eigsy((cov + cov.T) / 2)
        root = mp.diag([1 / mp.sqrt(vals[i]) for i in range(d)])
        out.append(np.array((vecs * root * vecs.T).tolist(), dtype=float))
    return np.array(out)


def exact_tp_score(tp, X, local) -> np.ndarray:
    """``log sum_k pi_k prod_j N([x, y_j] | mu_kj, Sigma_kj)`` in 40 digits."""
    scores = []
    for n in range(len(X)):
        logs = []
        for k in range(len(tp.weights_)):
            value = mp.log(tp.weights_[k])
            for j in range(tp.means_.shape[1]):
                xi = _mat(np.r_[X[n], local[n, j]])
                mean, cov = _mat(tp.means_[k, j]), _mat(tp.covariances_[k, j])
                value += _log_normal(xi, mean, cov)
            logs.append(value)
        top = max(logs)
        scores.append(float(top + mp.log(sum(mp.e ** (v - top) for v in logs))))
    return np.array(scores)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--before", required=True, help="an old checkout's src folder")
    parser.add_argument("--snapshot", required=True, help="the old version's .npz")
    args = parser.parse_args(argv)
    old = load_before(args.before)
    snap = np.load(args.snapshot)
    versions = (("current", skpbd), ("before", old))

    t, y, _ = make_demonstrations(n_demos=5, n_steps=150, random_state=0)
    X = t[:, None]
    print("gmm_full_condition_cov (condition(y[:20], [1, 2], [0]), same parameters):")
    for name, lib in versions:
        gmm = lib.GMM(6, init_params="time", random_state=0).fit(X, y)
        got = gmm.condition(y[:20], [1, 2], [0]).covariance
        exact = exact_condition_cov(
            gmm.weights_, gmm.means_, gmm.covariances_, y[:20], [1, 2], [0]
        )
        print(f"   {name:8s} error against exact {rel(got, exact):.2e}")

    print("lqr_infinite_stiffness (each version's own GMR rows):")
    q = np.linspace(-0.1, 1.1, 37)[:, None]
    rows = GMM(6, init_params="time", random_state=0).fit(X, y).transform(q)
    rows_old = snap["gmm_full_transform"]
    got = LQRImpedance(horizon="infinite").fit(rows).gains(rows).stiffness
    exact_new, exact_old = exact_stiffness(rows), exact_stiffness(rows_old)
    print(f"   current  error against exact {rel(got, exact_new):.2e}")
    got_old = snap["lqr_infinite_stiffness"]
    print(f"   before   error against exact {rel(got_old, exact_old):.2e}")
    d = int(round((-1 + (1 + 4 * rows.shape[1]) ** 0.5) / 2))
    same = old.LQRImpedance(horizon="infinite").fit(rows).gains(rows).stiffness
    print(f"   before, given the current rows: {rel(same, got):.2e} from current")
    moved = rel(rows[:, d:], rows_old[:, d:])
    print(
        f"   inputs: covariance block of the rows moved {moved:.2e}; the exact "
        f"stiffness of the two inputs differs by {rel(exact_new, exact_old):.2e}"
    )

    print("tp_score (each version's own fitted parameters):")
    data = make_tp_demonstrations(n_demos=6, n_steps=80, random_state=0)
    local = project(data.y, data.frames)
    fitted, exact = {}, {}
    for name, lib in versions:
        tp = lib.TPGMM(5, random_state=0).fit(data.X, local)
        fitted[name] = tp
        exact[name] = exact_tp_score(tp, data.X[::5], local[::5])
        got = tp.score_samples(data.X[::5], local[::5])
        error = rel(got, exact[name])
        print(f"   {name:8s} error against exact {error:.2e} ({tp.n_iter_} iterations)")
    new, before = fitted["current"], fitted["before"]
    print(
        f"   inputs: means moved {rel(new.means_, before.means_):.2e}, covariances "
        f"{rel(new.covariances_, before.covariances_):.2e}, weights "
        f"{rel(new.weights_, before.weights_):.2e}; the exact scores of the two "
        f"parameter sets differ by {rel(exact['current'], exact['before']):.2e}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
