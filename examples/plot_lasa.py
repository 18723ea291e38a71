"""
GMR, BIC, DS-GMR and stiffness on recorded handwriting (LASA data set)
======================================================================

Seven demonstrations of a handwritten shape from the LASA handwriting data set
(Khansari-Zadeh and Billard, 2011), loaded with :func:`skpbd.datasets.load_lasa`
(``pip install "skpbd[lasa]"``). Each demonstration has its own duration; time is
rescaled per demonstration to the mean duration (velocities and accelerations with
it), so that the input of the models is the phase of the movement in seconds.

For each shape, the figure shows:

(a) the demonstrations and the GMR flow tube (mean and 2 standard deviations) of
    a GMM on ``(t, x)`` (report §3);
(b) BIC over the number of components on a grid that contains its minimum (the
    grid grows until the minimum is inside it); the chosen K is printed;
(c) DS-GMR (report §4): the attractor path of every demonstration
    (:class:`~skpbd.control.AttractorTransformer`) is encoded by a GMM, GMR
    retrieves it, and the spring-damper system is started from perturbed starts;
    the distances to the unperturbed reproduction, at the start, after 0.5 s and
    at the end, are printed;
(d) the stiffness of the minimal-intervention controller along the GMR path
    (:class:`~skpbd.control.LQRImpedance`, infinite horizon): stiff where the
    demonstrations agree. The largest stiffness eigenvalue and the smallest
    standard deviation of the GMR covariance (the direction in which the
    demonstrations agree most) are printed at the start, half-way and near the end.

Run ``python examples/plot_lasa.py [--out DIR]``; the PNGs go to DIR (default
``examples/output/``). Needs the ``lasa`` extra.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from skpbd.control import AttractorTransformer, LQRImpedance, simulate
from skpbd.datasets import load_lasa
from skpbd.mixture import GMM
from skpbd.plotting import plot_flow_tube_2d, plot_stiffness

SHAPES = ("Sshape", "WShape")
SUBSAMPLE = 20  # 50 samples per demonstration
K_GRID_START = range(2, 13)
STIFFNESS = 50.0  # Kp of the DS-GMR spring-damper, 1/s^2
DT = 0.01  # reproduction step, s
CONTROL_COST = 1e-3  # R = r I of the LQR
N_STD = 2.0
OFFSETS = 8.0 * np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
DEMO_STYLE = {"color": "0.6", "linewidth": 0.8}
BOX = {"facecolor": "white", "alpha": 0.85, "edgecolor": "0.8"}

# sphinx-gallery runs the script from its folder without __file__.
HERE = Path(globals().get("__file__", "plot.py")).resolve().parent


def rescaled(data):
    """Time, positions, velocities, accelerations with every demo lasting T."""
    duration = np.mean([t[-1] for t in data.times])
    t, x, v, a = [], [], [], []
    for tk, xk, vk, ak in zip(
        data.times, data.demos, data.velocities, data.accelerations, strict=True
    ):
        c = tk[-1] / duration  # d(original time) / d(new time)
        t.append(tk / c)
        x.append(xk)
        v.append(vk * c)
        a.append(ak * c**2)
    return duration, np.concatenate(t)[:, None], x, np.concatenate(v), np.concatenate(a)


def bic_curve(X, y):
    """BIC for K on a grid grown until its minimum is inside (not at the top)."""
    ks = list(K_GRID_START)
    bics = []
    while True:
        for k in ks[len(bics) :]:
            gmm = GMM(n_components=k, init_params="time", random_state=0).fit(X, y)
            bics.append(gmm.bic(X, y))
        best = int(np.argmin(bics))
        if best < len(ks) - 2:
            return np.array(ks), np.array(bics), ks[best]
        ks.extend(range(ks[-1] + 1, ks[-1] + 5))


def panel_tube(ax, demos, mean, cov):
    for demo in demos:
        ax.plot(demo[:, 0], demo[:, 1], **DEMO_STYLE)
    plot_flow_tube_2d(mean, cov, n_std=N_STD, ax=ax, color="C2", fill_alpha=0.2)
    ax.plot([], [], **DEMO_STYLE, label="demonstrations")
    ax.plot([], [], color="C2", label=f"GMR mean, {N_STD:g} std tube")
    ax.set_title("(a) GMR flow tube")


def panel_bic(ax, ks, bics, k_best):
    ax.plot(ks, bics, "o-", color="C0", markersize=3)
    ax.plot(k_best, bics[ks == k_best][0], "o", color="C3", markersize=8)
    ax.set_xlabel("number of components K")
    ax.set_ylabel("BIC")
    ax.text(
        0.97,
        0.95,
        f"minimum at K = {k_best}\n(grid {ks[0]}..{ks[-1]})",
        transform=ax.transAxes,
        ha="right",
        va="top",
        color="C3",
    )
    ax.set_title("(b) BIC over K")


def ds_gmr(duration, X, demos, v, a, k):
    """Attractor path from the demonstrations, GMR of it, rollouts from offsets."""
    x = np.concatenate(demos)
    attractor = AttractorTransformer(stiffness=STIFFNESS)
    x_hat = attractor.fit_transform(np.hstack([x, v, a]))
    gmm = GMM(n_components=k, init_params="time", random_state=0).fit(X, x_hat)
    t = np.arange(0.0, duration + DT / 2, DT)[:, None]
    reference = gmm.predict(t)
    start = np.mean([d[0] for d in demos], axis=0)
    kp, kv = attractor.stiffness_, attractor.damping_

    def rollout(x0):
        return simulate(reference, kp, kv, dt=DT, x0=x0, dx0=np.zeros(2)).position

    nominal = rollout(start)
    perturbed = [rollout(start + off) for off in OFFSETS]
    return t[:, 0], nominal, perturbed


def panel_ds(ax, demos, t, nominal, perturbed):
    for demo in demos:
        ax.plot(demo[:, 0], demo[:, 1], **DEMO_STYLE)
    ax.plot(
        nominal[:, 0],
        nominal[:, 1],
        color="k",
        linewidth=1.5,
        label="from the mean start",
    )
    i_half = int(np.searchsorted(t, 0.5))
    gaps = np.array([np.linalg.norm(p - nominal, axis=1) for p in perturbed])
    for n, p in enumerate(perturbed):
        ax.plot(p[:, 0], p[:, 1], color=f"C{n}", linewidth=1.0)
        ax.plot(*p[0], "o", color=f"C{n}", markersize=4)
    ax.plot([], [], color="C0", label="from perturbed starts")
    ax.text(
        0.03,
        0.03,
        "distance to the unperturbed run\n"
        f"t = 0: {gaps[:, 0].max():.1f}   t = 0.5 s: {gaps[:, i_half].max():.2f}\n"
        f"end: {gaps[:, -1].max():.3f}   (max over {len(perturbed)} starts)",
        transform=ax.transAxes,
        fontsize=8,
        va="bottom",
        bbox=BOX,
    )
    ax.set_title(f"(c) DS-GMR, Kp = {STIFFNESS:g}")
    return gaps[:, 0].max(), gaps[:, i_half].max(), gaps[:, -1].max()


def panel_stiffness(ax, demos, X, y, k, t_query):
    gmm = GMM(n_components=k, init_params="time", random_state=0).fit(X, y)
    rows = gmm.transform(t_query)
    mean, cov = gmm.predict(t_query, return_cov=True)
    gains = LQRImpedance(dt=DT, control_cost=CONTROL_COST).fit(rows).gains(rows)
    k_max = np.linalg.eigvalsh(gains.stiffness)[:, -1]
    spread = np.sqrt(np.linalg.eigvalsh(cov)[:, 0])  # along the stiffest axis
    for demo in demos:
        ax.plot(demo[:, 0], demo[:, 1], **DEMO_STYLE)
    ax.plot(mean[:, 0], mean[:, 1], color="C2")
    idx = np.linspace(0, len(t_query) - 1, 14).astype(int)[1:-1]
    scale = 6.0 / np.median(k_max[idx])
    plot_stiffness(mean[idx], gains.stiffness[idx], scale=scale, ax=ax, color="C3")
    n = len(t_query)
    picks = {"start": 0, "half-way": n // 2, "near end": int(0.95 * n)}
    text = f"ellipse half-axes = {scale:.3f} x stiffness eigenvalues (1/s^2)\n"
    text += "\n".join(
        f"{name}: k_max {k_max[i]:.0f}, smallest std {spread[i]:.2f}"
        for name, i in picks.items()
    )
    ax.text(0.03, 0.03, text, transform=ax.transAxes, fontsize=8, va="bottom", bbox=BOX)
    ax.set_title("(d) LQR stiffness along the path")
    return {name: (k_max[i], spread[i]) for name, i in picks.items()}


def figure(shape):
    data = load_lasa(shape, subsample=SUBSAMPLE)
    duration, X, demos, v, a = rescaled(data)
    y = np.concatenate(demos)
    ks, bics, k_best = bic_curve(X, y)
    t_query = np.linspace(0.0, duration, 200)[:, None]
    gmm = GMM(n_components=k_best, init_params="time", random_state=0).fit(X, y)
    mean, cov = gmm.predict(t_query, return_cov=True)

    fig, axes = plt.subplots(2, 2, figsize=(11, 9.5))
    axes = axes.ravel()
    panel_tube(axes[0], demos, mean, cov)
    panel_bic(axes[1], ks, bics, k_best)
    t, nominal, perturbed = ds_gmr(duration, X, demos, v, a, k_best)
    gaps = panel_ds(axes[2], demos, t, nominal, perturbed)
    stiff = panel_stiffness(axes[3], demos, X, y, k_best, t_query)
    for ax in axes[[0, 2, 3]]:
        ax.set_xlabel("$x_1$")
        ax.set_ylabel("$x_2$")
        ax.set_aspect("equal", adjustable="datalim")
    for ax in axes[[0, 2]]:
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"LASA '{shape}': 7 demonstrations, {len(y)} samples")
    fig.tight_layout()
    print(
        f"{shape}: BIC picks K = {k_best} on K = {ks[0]}..{ks[-1]}; DS-GMR distance "
        f"to the unperturbed run {gaps[0]:.1f} -> {gaps[1]:.2f} (0.5 s) -> "
        f"{gaps[2]:.3f} (end); stiffness "
        + ", ".join(
            f"{n} {k:.0f} (smallest std {s:.2f})" for n, (k, s) in stiff.items()
        )
    )
    return fig


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=(__doc__ or "").strip().partition("\n")[0]
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=HERE / "output",
        help="directory for the PNG files",
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for shape in SHAPES:
        fig = figure(shape)
        path = args.out / f"lasa_{shape.lower()}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        print(f"saved {path}")


if __name__ == "__main__":
    main()
