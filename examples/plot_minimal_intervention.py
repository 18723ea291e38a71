"""Minimal-intervention control from demonstrations (report Fig. 4 and Fig. 5).

Six demonstrations of a 2-D movement agree at the start, half-way and at the end
and spread in between. A GMM on ``(t, x)`` and GMR give a reference
``N(mu_t, Sigma_t)``; ``LQRImpedance`` turns the precision ``Sigma_t^{-1}`` into
stiffness and damping of the double integrator ``x'' = u`` (report section 5):
stiff where the demonstrations agree, compliant where they vary. Both pieces run
as one scikit-learn Pipeline.

Figure 4: (a) the demonstrations and the GMR tube, (b) the acceleration that
tracking the GMR path exactly would need against the LQR command, (c) the LQR
reproduction from an offset start with the stiffness ellipses along the path.
Figure 5: a push in the middle of the movement, reproduced with finite- and
infinite-horizon gains: the paths, the stiffness over time (the finite horizon
anticipates the via-points and relaxes at the end) and the Mahalanobis distance
to the GMR distribution (the reproduction stays inside the demonstrated
variability).

Run ``python examples/plot_minimal_intervention.py [--out DIR]``; the PNGs go to
DIR (default ``examples/output/``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from sklearn.pipeline import make_pipeline

from skpbd.control import LQRImpedance, simulate
from skpbd.datasets import make_demonstrations
from skpbd.mixture import GMM
from skpbd.plotting import plot_flow_tube_2d, plot_stiffness

N_STEPS = 200
DURATION = 2.0
CONTROL_COST = 1e-4  # R = r I; the gains scale as sqrt(1 / r)
N_STD = 2.0
DEMO_STYLE = {"color": "0.6", "linewidth": 0.8}
HORIZON_COLORS = {"finite": "C3", "infinite": "C0"}


def mahalanobis(x, mean, cov):
    err = x - mean
    return np.sqrt(np.einsum("ti,tij,tj->t", err, np.linalg.inv(cov), err))


def fit_controllers(t, y, dt):
    """One GMM -> LQRImpedance Pipeline per horizon; gains along the GMR path."""
    t_query = t[:N_STEPS, None]
    out = {}
    for horizon in ("infinite", "finite"):
        pipe = make_pipeline(
            GMM(n_components=6, init_params="time", random_state=0),
            LQRImpedance(
                horizon=horizon, dt=dt, control_cost=CONTROL_COST, feedforward=True
            ),
        ).fit(t[:, None], y)
        rows = pipe[0].transform(t_query)
        out[horizon] = pipe[-1].gains(rows)
    mean, cov = pipe[0].predict(t_query, return_cov=True)
    return pipe, mean, cov, out


def _tube(ax, demos, mean, cov):
    for demo in demos:
        ax.plot(demo[:, 0], demo[:, 1], **DEMO_STYLE)
    plot_flow_tube_2d(mean, cov, n_std=N_STD, ax=ax, color="C2", fill_alpha=0.2)
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.set_aspect("equal", adjustable="datalim")


def figure4(t_demo, demos, mean, cov, gains, dt):
    ref_acc = np.gradient(np.gradient(mean, dt, axis=0), dt, axis=0)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.3))
    ax = axes[0]
    _tube(ax, demos, mean, cov)
    ax.plot(mean[:, 0], mean[:, 1], color="C2", label="GMR mean")
    ax.set_title(f"(a) demonstrations, GMR $\\pm${N_STD:g} std")
    ax.legend(loc="lower right")

    ax = axes[1]
    ax.plot(t_demo, np.linalg.norm(ref_acc, axis=1), color="C2", label="GMR path")
    for horizon, (kp, kv, ff) in gains.items():
        run = simulate(mean, kp, kv, dt=dt, feedforward=ff)  # from rest at mu_0
        ax.plot(
            t_demo,
            np.linalg.norm(run.acceleration, axis=1),
            color=HORIZON_COLORS[horizon],
            label=f"LQR, {horizon} horizon",
        )
    ax.set_xlabel("t")
    ax.set_ylabel("|acceleration|")
    ax.set_yscale("log")
    ax.set_title("(b) acceleration profiles (start at rest)")
    ax.legend(fontsize=8)

    ax = axes[2]
    kp, kv, ff = gains["infinite"]
    start = mean[0] + np.array([0.08, -0.08])
    repro = simulate(mean, kp, kv, dt=dt, x0=start, feedforward=ff)
    _tube(ax, demos, mean, cov)
    every = slice(0, N_STEPS, 10)
    scale = 0.12 / np.linalg.eigvalsh(kp).max()
    plot_stiffness(mean[every], kp[every], scale=scale, ax=ax, color="C1")
    ax.plot(repro.position[:, 0], repro.position[:, 1], color="C0", label="LQR")
    ax.plot(*start, "o", color="C0")
    ax.set_title("(c) offset start, infinite-horizon stiffness")
    ax.legend(loc="lower right")
    fig.suptitle("Minimal intervention controller from GMR (report Fig. 4)")
    fig.tight_layout()
    return fig


def figure5(t_demo, demos, mean, cov, gains, dt):
    push = np.zeros((N_STEPS, 2))
    window = slice(45, 55)  # 0.1 s push where the demonstrations spread
    push[window] = [0.0, -40.0]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.3))
    _tube(axes[0], demos, mean, cov)
    stats = {}
    for horizon, (kp, kv, ff) in gains.items():
        color = HORIZON_COLORS[horizon]
        run = simulate(mean, kp, kv, dt=dt, feedforward=ff, perturbation=push)
        axes[0].plot(
            run.position[:, 0],
            run.position[:, 1],
            color=color,
            label=f"{horizon} horizon",
        )
        stiff = np.linalg.eigvals(kp).real
        axes[1].plot(t_demo, stiff.max(axis=1), color=color, label=f"{horizon}: max")
        axes[1].plot(
            t_demo,
            stiff.min(axis=1),
            color=color,
            linestyle="--",
            label=f"{horizon}: min",
        )
        dist = mahalanobis(run.position, mean, cov)
        axes[2].plot(t_demo, dist, color=color, label=f"{horizon} horizon")
        stats[horizon] = (dist.max(), stiff.max(), stiff[-1].max())
    pushed_at = mean[window.start]
    axes[0].annotate(
        "push", pushed_at, pushed_at + [0.15, 0.25], arrowprops={"arrowstyle": "->"}
    )
    axes[0].set_title("(a) perturbed reproductions")
    axes[0].legend(loc="lower right")
    axes[1].set_xlabel("t")
    axes[1].set_ylabel("stiffness eigenvalues")
    axes[1].set_title("(b) stiffness along the movement")
    axes[1].legend(fontsize=8)
    for ax in axes[1:]:
        ax.axvspan(t_demo[window.start], t_demo[window.stop], color="0.9")
    axes[2].axhline(N_STD, color="k", linewidth=0.8, linestyle=":")
    axes[2].set_xlabel("t")
    axes[2].set_ylabel("Mahalanobis distance to GMR")
    axes[2].set_title(f"(c) inside the demonstrated variability ({N_STD:g} std)")
    axes[2].legend()
    fig.suptitle("Finite vs infinite horizon (report Fig. 5)")
    fig.tight_layout()
    return fig, stats


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent / "output",
        help="directory for the PNG files (default: examples/output/)",
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    t, y, demos = make_demonstrations(
        n_demos=6, n_steps=N_STEPS, duration=DURATION, random_state=0
    )
    t_demo = t[:N_STEPS]
    dt = t_demo[1] - t_demo[0]
    print(f"data: {len(demos)} demonstrations x {N_STEPS} steps, dt={dt:.4f}")
    pipe, mean, cov, gains = fit_controllers(t, y, dt)
    print(f"pipeline: {' -> '.join(pipe.named_steps)}")
    for horizon, (kp, _, _) in gains.items():
        eig = np.linalg.eigvals(kp).real
        print(
            f"{horizon:8s} stiffness eigenvalues {eig.min():.0f} .. {eig.max():.0f}; "
            f"at the end {eig[-1].max():.0f}"
        )
    kp, kv, _ = gains["infinite"]
    ratio = np.abs(kv - np.array([_sqrtm(2 * k) for k in kp])).max()
    print(f"infinite horizon: max |Kv - (2 Kp)^(1/2)| = {ratio:.1e} (eq. 5.2.10)")

    fig4 = figure4(t_demo, demos, mean, cov, gains, dt)
    fig5, stats = figure5(t_demo, demos, mean, cov, gains, dt)
    for horizon, (dist, _, _) in stats.items():
        print(f"{horizon:8s} perturbed run: max Mahalanobis distance {dist:.2f}")
    for name, fig in [
        ("fig4_minimal_intervention.png", fig4),
        ("fig5_finite_vs_infinite.png", fig5),
    ]:
        path = args.out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        print(f"saved {path}")


def _sqrtm(mat):
    eigval, eigvec = np.linalg.eigh(mat)
    return (eigvec * np.sqrt(eigval)) @ eigvec.T


if __name__ == "__main__":
    main()
