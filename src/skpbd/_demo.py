"""The end-to-end demonstration run by ``python -m skpbd``.

Synthetic time-indexed demonstrations -> GMM by EM with K chosen by BIC ->
GMR reference trajectory with its covariance -> figure.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .datasets import make_demonstrations
from .mixture import GMM


def main(argv: list[str] | None = None) -> int:
    """Fit demonstrations, regress the reference, print a summary, save a figure.

    Parameters
    ----------
    argv : list of str, default=None
        Command-line arguments (``--out FILE``, ``--seed N``); default: sys.argv.

    Returns
    -------
    int
        Exit status (0 on success).
    """
    parser = argparse.ArgumentParser(prog="python -m skpbd", description=__doc__)
    parser.add_argument("--out", default="skpbd-demo.png", help="figure path")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    args = parser.parse_args(argv)

    t, y, demos = make_demonstrations(n_demos=6, n_steps=200, random_state=args.seed)
    X = t[:, None]
    candidates = range(2, 11)
    models = [
        GMM(k, init_params="time", random_state=args.seed).fit(X, y) for k in candidates
    ]
    bics = [m.bic(X, y) for m in models]
    gmm = models[int(np.argmin(bics))]
    print(
        f"demonstrations: {len(demos)} x {demos[0].shape[0]} steps, "
        f"{y.shape[1]}-D positions"
    )
    print(
        "BIC by K: "
        + ", ".join(f"{k}: {b:.0f}" for k, b in zip(candidates, bics, strict=True))
    )
    print(
        f"chosen K = {gmm.n_components} ({gmm.n_iter_} EM iterations, "
        f"mean log-likelihood {gmm.score(X, y):.3f})"
    )
    t_query = np.linspace(t.min(), t.max(), 200)[:, None]
    mean, cov = gmm.predict(t_query, return_cov=True)
    std = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    print(
        "GMR reference: std along the path from "
        f"{std.min():.4f} to {std.max():.4f} (via-points where it is smallest)"
    )
    _save_figure(Path(args.out), t, demos, gmm, t_query, mean, cov)
    print(f"figure saved to {args.out}")
    return 0


def _save_figure(path, t, demos, gmm, t_query, mean, cov) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import plot_flow_tube, plot_flow_tube_2d, plot_mixture

    n_steps = demos[0].shape[0]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for d, ax in enumerate(axes[:2]):
        for demo in demos:
            ax.plot(t[:n_steps], demo[:, d], color="0.6", lw=0.8)
        plot_mixture(gmm, dims=(0, d + 1), ax=ax, alpha=0.4)
        plot_flow_tube(t_query[:, 0], mean, cov, dim=d, n_std=2.0, ax=ax)
        ax.set(xlabel="t", ylabel=f"x{d + 1}", title=f"GMM and GMR, x{d + 1}(t)")
    for demo in demos:
        axes[2].plot(demo[:, 0], demo[:, 1], color="0.6", lw=0.8)
    plot_flow_tube_2d(mean, cov, n_std=2.0, ax=axes[2])
    axes[2].set(xlabel="x1", ylabel="x2", title="GMR reference (2 std)")
    axes[2].set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
