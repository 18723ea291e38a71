"""
GMM and GMR on time-indexed demonstrations (report Fig. 1 and 2)
================================================================

Five demonstrations of a 2-D movement ``x(t)`` that agree at the start, half-way
and at the end and spread in between. Their joint density ``P(t, x1, x2)`` is
learned with EM (report §2), then Gaussian mixture regression (report §3, eq.
3.0.8 and 3.0.14) retrieves ``P(x | t)``: a mean path and a covariance at every
time, drawn as a "flow tube" that narrows where the demonstrations agree.

Figure 1 follows EM from a random initialization, iteration by iteration; figure 2
shows the fitted model over the data in (t, x1), (t, x2) and (x1, x2), and the
GMR tubes below it. Figure 2's K is the BIC minimum over K = 2..12 (it prints
the curve's minimum and how far the GMR mean leaves the demonstrations). With
too few components (K = 5, the earlier version of this figure) the GMR mean rose
above all five demonstrations near t = 0.42 (by 0.016) and at t = 0 (by 0.046):
each component contributes its linear regression, and a component that spans a
curved stretch extrapolates its line beyond the data, here the broad component
of the rising phase until the narrow via-point component at t = 0.5 takes over.
The BIC choice, K = 9, keeps the mean within 0.008 of the demonstrations.

The figures stay open after saving, so that sphinx-gallery shows them.

Run ``python examples/plot_gmm_gmr.py [--out DIR]``; the PNGs go to DIR
(default ``examples/output/``).
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from sklearn.exceptions import ConvergenceWarning

from skpbd.datasets import make_demonstrations
from skpbd.mixture import GMM
from skpbd.plotting import plot_flow_tube, plot_flow_tube_2d, plot_mixture

# sphinx-gallery runs the script from its folder without __file__.
HERE = Path(globals().get("__file__", "plot.py")).resolve().parent

N_COMPONENTS = 5  # Figure 1 (EM from a random start)
COMPONENTS = range(2, 13)  # Figure 2: K by BIC over this grid
N_STD = 2.0  # ellipses and tubes at two standard deviations
LABELS = ("t", "$x_1$", "$x_2$")
DEMO_STYLE = {"color": "0.6", "linewidth": 0.8}


def _plot_demos(ax, t, demos, dims):
    """Each demonstration as a line in the (dims) plane of [t, x1, x2]."""
    for demo in demos:
        z = np.column_stack([t, demo])
        ax.plot(z[:, dims[0]], z[:, dims[1]], **DEMO_STYLE)
    ax.set_xlabel(LABELS[dims[0]])
    ax.set_ylabel(LABELS[dims[1]])


def em_iterations(t, y, demos, t_demo):
    """Figure 1: the GMM after 1, 3, 10 EM iterations and at convergence."""
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.4), sharex=True, sharey=True)
    for ax, n_iter in zip(axes, (1, 3, 10, None), strict=True):
        gmm = GMM(
            n_components=N_COMPONENTS,
            init_params="random",
            max_iter=n_iter or 500,
            random_state=3,
        )
        with warnings.catch_warnings():  # stopping early on purpose
            warnings.simplefilter("ignore", ConvergenceWarning)
            gmm.fit(t[:, None], y)
        _plot_demos(ax, t_demo, demos, (1, 2))
        plot_mixture(gmm, dims=(1, 2), n_std=N_STD, ax=ax, color="C3")
        title = "converged" if n_iter is None else f"{n_iter} EM iteration"
        title += "s" if n_iter not in (1, None) else ""
        ax.set_title(f"{title}\nlog-lik. {gmm.score(t[:, None], y):.2f} / sample")
    fig.suptitle("EM from a random initialization (report Fig. 1)")
    fig.tight_layout()
    return fig, gmm


def outside(gmm, t_demo, demos):
    """Largest distance of the GMR mean outside the demonstrations' envelope."""
    mean = gmm.predict(t_demo[:, None])
    stack = np.stack(demos)
    gap = np.maximum(mean - stack.max(axis=0), stack.min(axis=0) - mean)
    i, j = np.unravel_index(np.argmax(gap), gap.shape)
    return max(gap[i, j], 0.0), t_demo[i]


def gmm_and_gmr(t, y, demos, t_demo):
    """Figure 2: GMM over the data (top) and the GMR flow tubes (bottom)."""
    models = {
        k: GMM(n_components=k, init_params="time", random_state=0).fit(t[:, None], y)
        for k in COMPONENTS
    }
    bic = {k: m.bic(t[:, None], y) for k, m in models.items()}
    k_best = min(bic, key=bic.get)
    inside = COMPONENTS[0] < k_best < COMPONENTS[-1]
    gmm = models[k_best]
    gap, t_gap = outside(gmm, t_demo, demos)
    gap_k5, t_k5 = outside(models[N_COMPONENTS], t_demo, demos)
    t_query = np.linspace(t.min(), t.max(), 200)
    mean, cov = gmm.predict(t_query[:, None], return_cov=True)

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for ax, dims in zip(axes[0], [(0, 1), (0, 2), (1, 2)], strict=True):
        _plot_demos(ax, t_demo, demos, dims)
        plot_mixture(gmm, dims=dims, n_std=N_STD, ax=ax, color="C3")
        ax.set_title(f"GMM, K={k_best}: ({LABELS[dims[0]]}, {LABELS[dims[1]]})")
    for j, ax in enumerate(axes[1, :2]):
        _plot_demos(ax, t_demo, demos, (0, j + 1))
        plot_flow_tube(t_query, mean, cov, dim=j, n_std=N_STD, ax=ax, color="C0")
        ax.set_title(f"GMR: E[{LABELS[j + 1]} | t] $\\pm$ {N_STD:g} std")
    ax = axes[1, 2]
    _plot_demos(ax, t_demo, demos, (1, 2))
    plot_flow_tube_2d(mean, cov, n_std=N_STD, ax=ax, color="C0")
    ax.set_title(f"GMR in ($x_1$, $x_2$): union of {N_STD:g}-std ellipses")
    where = "minimum inside" if inside else "at an END of"
    fig.suptitle(
        "GMM encoding of P(t, x) and GMR retrieval of P(x | t) (report Fig. 2)\n"
        f"K={k_best} by BIC ({where} the grid K={COMPONENTS[0]}..{COMPONENTS[-1]}); "
        f"GMR mean outside all demonstrations by at most {gap:.3f} (t={t_gap:.2f}); "
        f"with K={N_COMPONENTS}: {gap_k5:.3f} (t={t_k5:.2f})"
    )
    fig.tight_layout()
    return fig, gmm, t_query, mean, cov, (bic, gap, gap_k5)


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

    t, y, demos = make_demonstrations(n_demos=5, n_steps=100, random_state=0)
    t_demo = t[: len(demos[0])]
    print(f"data: {len(demos)} demonstrations x {len(t_demo)} steps, y {y.shape}")

    fig1, _ = em_iterations(t, y, demos, t_demo)
    fig2, gmm, t_query, mean, cov, (bic, gap, gap_k5) = gmm_and_gmr(t, y, demos, t_demo)
    print("BIC by K: " + ", ".join(f"{k}: {b:.0f}" for k, b in bic.items()))
    print(
        f"GMR mean outside the demonstrations by at most {gap:.3f} "
        f"(K={N_COMPONENTS}: {gap_k5:.3f})"
    )

    print(
        f"GMM: K={gmm.n_components}, init 'time', {gmm.n_iter_} EM iterations, "
        f"converged={gmm.converged_}, mean log-likelihood {gmm.lower_bound_:.3f}, "
        f"BIC {gmm.bic(t[:, None], y):.1f}"
    )
    with np.printoptions(precision=3, suppress=True):
        print("weights:", gmm.weights_)
        print("means [t, x1, x2]:")
        print(gmm.means_)
    std = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    for j in range(std.shape[1]):
        k_min, k_max = np.argmin(std[:, j]), np.argmax(std[:, j])
        print(
            f"GMR {LABELS[j + 1].strip('$')}: std from {std[k_min, j]:.3f} "
            f"(t={t_query[k_min]:.2f}) to {std[k_max, j]:.3f} (t={t_query[k_max]:.2f})"
        )

    for name, fig in [("fig1_em.png", fig1), ("fig2_gmm_gmr.png", fig2)]:
        path = args.out / name
        fig.savefig(path, dpi=110)
        print(f"saved {path}")


if __name__ == "__main__":
    main()
