"""Save or compare a fixed set of model outputs, to prove a refactor changes nothing.

``python benchmarks/regression_snapshot.py save before.npz`` on the old code, then
``python benchmarks/regression_snapshot.py compare before.npz`` on the new one:
prints, per output, the largest difference relative to that output's magnitude
(``max |new - old| / max |old|``) and fails when any exceeds ``--rtol``.
The inputs are ordinary (realistic scales, no extremes), so that fixes made at
the extremes do not show here.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from skpbd import GMM, MFA, TPGMM, LQRImpedance, WrappedGMM
from skpbd.datasets import make_demonstrations, make_tp_demonstrations
from skpbd.frames import project


def outputs() -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    t, y, _ = make_demonstrations(n_demos=5, n_steps=150, random_state=0)
    X = t[:, None]
    q = np.linspace(-0.1, 1.1, 37)[:, None]
    for cov_type in ("full", "diag", "tied", "spherical"):
        gmm = GMM(6, covariance_type=cov_type, init_params="time", random_state=0)
        gmm.fit(X, y)
        mean, cov = gmm.predict(q, return_cov=True)
        out[f"gmm_{cov_type}_mean"] = mean
        out[f"gmm_{cov_type}_cov"] = cov
        out[f"gmm_{cov_type}_row"] = gmm.transform(q[:1])
        out[f"gmm_{cov_type}_proba"] = gmm.predict_proba(q)
        out[f"gmm_{cov_type}_score"] = gmm.score_samples(X[::7], y[::7])
        out[f"gmm_{cov_type}_transform"] = gmm.transform(q)
        cm = gmm.condition(y[:20], [1, 2], [0])
        out[f"gmm_{cov_type}_condition_mean"] = cm.mean
        out[f"gmm_{cov_type}_condition_cov"] = cm.covariance
        out[f"gmm_{cov_type}_means"] = gmm.means_
        out[f"gmm_{cov_type}_covariances"] = gmm.covariances_
        if cov_type == "full":
            rows = gmm.transform(q)
            for horizon in ("infinite", "finite"):
                lqr = LQRImpedance(horizon=horizon, dt=0.01).fit(rows)
                gains = lqr.gains(rows)
                out[f"lqr_{horizon}_stiffness"] = gains.stiffness
                out[f"lqr_{horizon}_damping"] = gains.damping
                out[f"lqr_{horizon}_row"] = lqr.gains(rows[:1]).stiffness
    rng = np.random.default_rng(0)
    Z = rng.normal(size=(300, 6))
    mfa = MFA(3, n_factors=2, random_state=0, max_iter=30).fit(Z[:, :1], Z[:, 1:])
    mfa_q = Z[:25, :1]
    out["mfa_given_mean"] = GMM.from_parameters(
        mfa.weights_, mfa.means_, mfa.covariances_, n_features_in=1
    ).predict(mfa_q)
    out["mfa_predict_mean"] = mfa.predict(mfa_q, return_cov=True)[0]
    out["mfa_predict_cov"] = mfa.predict(mfa_q, return_cov=True)[1]
    out["mfa_score"] = mfa.score_samples(Z[:40, :1], Z[:40, 1:])
    ang = np.linspace(0, 4 * np.pi, 400)
    wy = np.column_stack(
        [np.mod(ang, 2 * np.pi), np.sin(ang) + 0.05 * rng.normal(size=400)]
    )
    wt = np.linspace(0, 1, 400)[:, None]
    wg = WrappedGMM(4, period=[None, 2 * np.pi, None], random_state=0).fit(wt, wy)
    mean, cov = wg.predict(wt[::9], return_cov=True)
    out["wrapped_mean"] = mean
    out["wrapped_cov"] = cov
    out["wrapped_row"] = wg.transform(wt[:1])
    out["wrapped_score"] = wg.score_samples(wt[::11], wy[::11])
    out["wrapped_proba"] = wg.predict_proba(wt[::9])
    data = make_tp_demonstrations(n_demos=6, n_steps=80, random_state=0)
    local = project(data.y, data.frames)
    tp = TPGMM(5, random_state=0).fit(data.X, local)
    new = data.task.sample_frames(random_state=1)
    tq = data.X[:80]
    mean, cov = tp.predict(tq, new, return_cov=True)
    out["tp_mean"] = mean
    out["tp_cov"] = cov
    out["tp_row"] = tp.transform(tq[:1], frames=new)
    out["tp_transform"] = tp.transform(tq, frames=new)
    out["tp_moving"] = tp.predict(tq, data.frames[:80])
    out["tp_proba"] = tp.predict_proba(tq, new)
    out["tp_score"] = tp.score_samples(data.X[::5], local[::5])
    out["tp_to_gmm_cov"] = tp.to_gmm(new).covariances_
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("mode", choices=["save", "compare"])
    parser.add_argument("path")
    parser.add_argument("--rtol", type=float, default=1e-12)
    args = parser.parse_args(argv)
    new = outputs()
    if args.mode == "save":
        np.savez(args.path, **new)
        print(f"saved {len(new)} outputs to {args.path}")
        return 0
    old = np.load(args.path)
    worst = 0.0
    for name in sorted(old.files):
        if name not in new:
            print(f"{name:32s} missing")
            worst = np.inf
            continue
        a, b = old[name], new[name]
        rel = np.abs(b - a).max() / max(np.abs(a).max(), np.finfo(float).tiny)
        worst = max(worst, rel)
        flag = "" if rel <= args.rtol else "   <-- above rtol"
        print(f"{name:32s} {rel:.2e}{flag}")
    print(f"largest relative difference: {worst:.2e} (rtol {args.rtol:g})")
    return 0 if worst <= args.rtol else 1


if __name__ == "__main__":
    sys.exit(main())
