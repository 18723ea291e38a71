"""
Task-parameterized GMM in several situations (report Fig. 6-8)
==============================================================

A 2-D movement goes from a start object to a goal object; both objects have random
poses, including scaling and shear (their frames ``A`` are not rotations). The
movement leaves the start along the start object's first axis and reaches the goal
along the goal's first axis.

* Figure 6: demonstrations recorded in one situation (a plain GMM suffices) and in
  different situations (what TP-GMM is for).
* Figure 7: a frame ``(A, b)`` and how a Gaussian defined in it is seen globally,
  ``N(A mu + b, A Sigma A^T)`` (eq. 6.0.5).
* Figure 8: the model and the reproduction in a new situation: each frame's
  Gaussians mapped to the new poses, their product (eq. 6.0.5-6.0.7), the GMR
  reference with its covariance, the minimal-intervention LQR stiffness and the
  simulated reproduction, against the ground truth and a plain GMM fitted on
  global coordinates.

The figures stay open after saving, so that sphinx-gallery shows them.

Run ``python examples/plot_task_parameterized.py [--out DIR]``; the PNGs go to DIR
(default ``examples/output/``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from skpbd.control import LQRImpedance, simulate
from skpbd.datasets import TPTask, make_tp_demonstrations
from skpbd.frames import from_affine, project
from skpbd.mixture import GMM, TPGMM
from skpbd.plotting import (
    plot_ellipses,
    plot_frames,
    plot_gaussians,
    plot_stiffness_key,
)

# sphinx-gallery runs the script from its folder without __file__.
HERE = Path(globals().get("__file__", "plot.py")).resolve().parent

N_COMPONENTS = 6
N_STEPS = 100


def draw_frames(ax, frames, color="k", scale=0.35, label=None):
    """Each frame as its origin and two basis vectors: first solid, second dotted."""
    plot_frames(frames, ax=ax, color=color, scale=scale, label=label, lw=1.8)


def figure_6(data_same, data_diff):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True, sharey=True)
    for ax, data, title in (
        (axes[0], data_same, "(a) one situation"),
        (axes[1], data_diff, "(b) different situations"),
    ):
        for n, demo in enumerate(data.demos):
            ax.plot(*demo.T, color=f"C{n}", lw=1)
            draw_frames(ax, data.situations[n], color=f"C{n}")
        ax.set(title=title, xlabel="$y_1$", ylabel="$y_2$", aspect="equal")
    fig.suptitle("Demonstrations of the same task (report Fig. 6)")
    fig.tight_layout()
    return fig


def figure_7():
    """A local Gaussian and its global image through a sheared frame."""
    a = np.array([[1.2, 0.6], [0.3, 0.8]])
    b = np.array([1.5, 0.5])
    frame = from_affine(a, b)
    mu, sigma = np.array([0.6, 0.4]), np.array([[0.05, 0.015], [0.015, 0.02]])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    ax = axes[0]
    draw_frames(ax, np.eye(3), scale=1.0)
    plot_ellipses(mu, sigma, n_std=2.0, ax=ax, color="C0")
    ax.set(title=r"local: $\mathcal{N}(\mu, \Sigma)$ in the frame")
    ax = axes[1]
    draw_frames(ax, np.eye(3), color="0.6", scale=1.0)
    draw_frames(ax, frame, scale=1.0)
    plot_ellipses(a @ mu + b, a @ sigma @ a.T, n_std=2.0, ax=ax, color="C0")
    ax.annotate("b", b, textcoords="offset points", xytext=(-12, -12))
    ax.set(title=r"global: $\mathcal{N}(A\mu + b,\ A \Sigma A^\top)$")
    for ax in axes:
        ax.set_aspect("equal", adjustable="datalim")
    fig.suptitle("A frame of reference (A, b) with a non-orthogonal A (report Fig. 7)")
    fig.tight_layout()
    return fig


def reproduce(mean, cov, x0, dt):
    """Finite-horizon minimal-intervention LQR tracking, simulated from x0."""
    lqr = LQRImpedance(horizon="finite", dt=dt, control_cost=1e-3, feedforward=True)
    rows = np.hstack([mean, cov.reshape(len(cov), -1)])
    gains = lqr.fit(rows).gains(rows)
    path = simulate(
        mean,
        gains.stiffness,
        gains.damping,
        dt=dt,
        x0=x0,
        feedforward=gains.feedforward,
    ).position
    return path, gains.stiffness


def figure_8(tpgmm, gmm, task, t):
    new = task.sample_frames(random_state=7)
    truth = task.trajectory(t, new)
    dt = float(t[1] - t[0])
    mean, cov = tpgmm.predict(t[:, None], new, return_cov=True)
    path, stiffness = reproduce(mean, cov, truth[0], dt)
    plain_mean, plain_cov = gmm.predict(t[:, None], return_cov=True)
    plain_path, _ = reproduce(plain_mean, plain_cov, truth[0], dt)
    err = np.linalg.norm(path - truth, axis=1).mean()
    plain_err = np.linalg.norm(plain_path - truth, axis=1).mean()

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax = axes[0]
    for j, color in enumerate(("C0", "C1")):
        a3 = np.eye(3)
        a3[1:, 1:] = new[j, :2, :2]
        b3 = np.r_[0.0, new[j, :2, 2]]
        means = tpgmm.means_[:, j] @ a3.T + b3
        covs = a3 @ tpgmm.covariances_[:, j] @ a3.T
        plot_gaussians(
            means, covs, dims=(1, 2), n_std=1.0, ax=ax, color=color, fill_alpha=0.15
        )
        ax.plot([], [], color=color, label=f"frame {j + 1} Gaussians, mapped")
    draw_frames(ax, new, label="frames: origin b, axes A (1st solid, 2nd dotted)")
    ax.legend(loc="lower right", fontsize=8)
    ax.set(
        title="each frame's view in the new situation", xlabel="$y_1$", ylabel="$y_2$"
    )

    ax = axes[1]
    product = tpgmm.to_gmm(new)
    plot_gaussians(
        product.means_,
        product.covariances_,
        dims=(1, 2),
        n_std=1.0,
        ax=ax,
        color="C2",
        fill_alpha=0.2,
    )
    step = 5
    plot_ellipses(
        mean[::step], cov[::step], n_std=1.0, ax=ax, color="C0", fill_alpha=0.08
    )
    ax.plot(*mean.T, "C0", lw=1.5, label="GMR reference")
    ax.plot(*truth.T, "k", lw=1.5, label="ground truth")
    draw_frames(ax, new)
    ax.legend(loc="lower right", fontsize=8)
    ax.set(title="product of the frames (green) and GMR (1 std)", xlabel="$y_1$")

    ax = axes[2]
    # The finite-horizon gain is not symmetric; its symmetric part is drawn with
    # half-axes scale * sqrt(eigenvalue) (the stiffness spans 50x), the key
    # circle at a round value near the stiffest direction.
    sym = 0.5 * (stiffness + np.swapaxes(stiffness, 1, 2))
    eig = np.linalg.eigvalsh(sym)
    key = float(f"{eig.max():.0e}")
    scale = 0.2 / np.sqrt(key)
    plot_ellipses(
        mean[::step], sym[::step] * scale**2, ax=ax, color="C4", fill_alpha=0.1
    )
    plot_stiffness_key(key, scale, ax=ax, loc="upper left", color="C4", sqrt=True)
    ax.text(
        0.98,
        0.98,
        f"stiffness {eig.min():.0f} .. {eig.max():.0f} 1/s$^2$\n"
        "(ellipse half-axes ~ sqrt)",
        transform=ax.transAxes,
        ha="right",
        va="top",
        fontsize=8,
    )
    ax.plot(*truth.T, "k", lw=1.5, label="ground truth")
    ax.plot(*path.T, "C0", lw=1.5, label=f"TP-GMM + LQR, error {err:.3f}")
    ax.plot(
        *plain_path.T, "C3--", lw=1.2, label=f"plain GMM + LQR, error {plain_err:.3f}"
    )
    draw_frames(ax, new)
    ax.legend(loc="lower right", fontsize=8)
    ax.set(title="stiffness (purple) and reproduction", xlabel="$y_1$")
    for ax in axes:
        ax.set_aspect("equal", adjustable="datalim")
    fig.suptitle("Reproduction in a new situation (report Fig. 8)")
    fig.tight_layout()
    return fig, err, plain_err


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=(__doc__ or "").strip().partition("\n")[0]
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=HERE / "output",
        help="directory for the PNG files (default: examples/output/)",
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    data = make_tp_demonstrations(n_demos=10, n_steps=N_STEPS, random_state=0)
    # The same task repeated in the pose of the first demonstration (Fig. 6a).
    same = make_tp_demonstrations(n_demos=5, n_steps=N_STEPS, random_state=1)
    same.demos = [
        d
        - same.task.trajectory(same.t[:N_STEPS], s)
        + data.task.trajectory(data.t[:N_STEPS], data.situations[0])
        for d, s in zip(same.demos, same.situations, strict=True)
    ]
    same.situations = np.broadcast_to(data.situations[0], same.situations.shape)

    local = project(data.y, data.frames)
    tpgmm = TPGMM(n_components=N_COMPONENTS, random_state=0).fit(data.X, local)
    gmm = GMM(n_components=N_COMPONENTS, init_params="time", random_state=0)
    gmm.fit(data.X, data.y)
    print(
        f"data: {len(data.demos)} demonstrations x {N_STEPS} steps in their own "
        f"situations; local observations {local.shape}"
    )
    print(
        f"TPGMM: K={N_COMPONENTS}, {tpgmm.n_iter_} EM iterations, converged="
        f"{tpgmm.converged_}, BIC {tpgmm.bic(data.X, local):.1f}"
    )

    fig6 = figure_6(same, data)
    fig7 = figure_7()
    fig8, err, plain_err = figure_8(tpgmm, gmm, TPTask(), data.t[:N_STEPS])
    print(
        "new situation, mean distance of the LQR reproduction to the ground truth: "
        f"TPGMM {err:.4f}, plain GMM {plain_err:.4f}"
    )
    for name, fig in (
        ("fig6_tp_demonstrations.png", fig6),
        ("fig7_frame.png", fig7),
        ("fig8_tp_reproduction.png", fig8),
    ):
        path = args.out / name
        fig.savefig(path, dpi=110)
        print(f"saved {path}")


if __name__ == "__main__":
    main()
