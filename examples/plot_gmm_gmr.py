"""GMM and GMR on time-indexed demonstrations (report Fig. 1 and Fig. 2).

Five demonstrations of a 2-D movement ``x(t)`` that agree at the start, half-way
and at the end and spread in between. Their joint density ``P(t, x1, x2)`` is
learned with EM (report §2), then Gaussian mixture regression (report §3, eq.
3.0.8 and 3.0.14) retrieves ``P(x | t)``: a mean path and a covariance at every
time, drawn as a "flow tube" that narrows where the demonstrations agree.

Figure 1 follows EM from a random initialization, iteration by iteration; figure 2
shows the fitted model over the data in (t, x1), (t, x2) and (x1, x2), and the
GMR tubes below it.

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

N_COMPONENTS = 5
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


def gmm_and_gmr(t, y, demos, t_demo):
    """Figure 2: GMM over the data (top) and the GMR flow tubes (bottom)."""
    gmm = GMM(n_components=N_COMPONENTS, init_params="time", random_state=0)
    gmm.fit(t[:, None], y)
    t_query = np.linspace(t.min(), t.max(), 200)
    mean, cov = gmm.predict(t_query[:, None], return_cov=True)

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for ax, dims in zip(axes[0], [(0, 1), (0, 2), (1, 2)], strict=True):
        _plot_demos(ax, t_demo, demos, dims)
        plot_mixture(gmm, dims=dims, n_std=N_STD, ax=ax, color="C3")
        ax.set_title(f"GMM, K={N_COMPONENTS}: ({LABELS[dims[0]]}, {LABELS[dims[1]]})")
    for j, ax in enumerate(axes[1, :2]):
        _plot_demos(ax, t_demo, demos, (0, j + 1))
        plot_flow_tube(t_query, mean, cov, dim=j, n_std=N_STD, ax=ax, color="C0")
        ax.set_title(f"GMR: E[{LABELS[j + 1]} | t] $\\pm$ {N_STD:g} std")
    ax = axes[1, 2]
    _plot_demos(ax, t_demo, demos, (1, 2))
    plot_flow_tube_2d(mean, cov, n_std=N_STD, ax=ax, color="C0")
    ax.set_title(f"GMR in ($x_1$, $x_2$): union of {N_STD:g}-std ellipses")
    fig.suptitle(
        "GMM encoding of P(t, x) and GMR retrieval of P(x | t) (report Fig. 2)"
    )
    fig.tight_layout()
    return fig, gmm, t_query, mean, cov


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

    t, y, demos = make_demonstrations(n_demos=5, n_steps=100, random_state=0)
    t_demo = t[: len(demos[0])]
    print(f"data: {len(demos)} demonstrations x {len(t_demo)} steps, y {y.shape}")

    fig1, _ = em_iterations(t, y, demos, t_demo)
    fig2, gmm, t_query, mean, cov = gmm_and_gmr(t, y, demos, t_demo)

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
        plt.close(fig)
        print(f"saved {path}")


if __name__ == "__main__":
    main()
