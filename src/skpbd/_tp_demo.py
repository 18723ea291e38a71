"""The task-parameterized end-to-end pipeline of report §7.

Demonstrations of a two-object task in several situations, performed at their own
pace -> DTW on the frame views -> local observations in every frame -> TPGMM (K by
BIC) -> a new situation -> GMR reference and covariance -> minimal-intervention
LQR gains -> simulated reproduction, compared with the ground truth of the new
situation (and with a plain GMM on global coordinates).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import NamedTuple

import numpy as np
from sklearn.utils import Bunch

from .alignment import dtw_align
from .control import LQRImpedance, simulate
from .datasets import make_tp_demonstrations
from .frames import project, unproject
from .mixture import GMM, TPGMM

N_FRAMES = 2


class Reproduction(NamedTuple):
    """One model's reproduction in one new situation.

    Attributes
    ----------
    mean : ndarray of shape (T, D)
        GMR reference.
    cov : ndarray of shape (T, D, D)
        GMR covariance.
    path : ndarray of shape (T, D)
        Simulated motion of the LQR-controlled double integrator.
    reference_error : float
        Mean distance of ``mean`` to the ground truth.
    error : float
        Mean distance of ``path`` to the ground truth.
    """

    mean: np.ndarray
    cov: np.ndarray
    path: np.ndarray
    reference_error: float
    error: float


def _reproduce(mean, cov, truth, dt) -> Reproduction:
    """Finite-horizon LQR tracking of a GMR reference, from the true start."""
    lqr = LQRImpedance(horizon="finite", dt=dt, control_cost=1e-3, feedforward=True)
    rows = np.hstack([mean, cov.reshape(len(cov), -1)])
    kp, kv, ff = lqr.fit(rows).gains(rows)
    path = simulate(mean, kp, kv, dt=dt, x0=truth[0], feedforward=ff).position
    return Reproduction(
        mean,
        cov,
        path,
        float(np.linalg.norm(mean - truth, axis=1).mean()),
        float(np.linalg.norm(path - truth, axis=1).mean()),
    )


def run(
    n_demos: int = 12,
    n_steps: int = 200,
    components: range = range(3, 9),
    n_situations: int = 20,
    random_state: int = 0,
) -> Bunch:
    """Run the pipeline and return every intermediate result.

    Parameters
    ----------
    n_demos : int, default=12
    n_steps : int, default=200
    components : range, default=range(3, 9)
        Candidate numbers of components, chosen by BIC.
    n_situations : int, default=20
        New situations in which both models reproduce the task.
    random_state : int, default=0

    Returns
    -------
    Bunch
        ``data`` (the demonstrations), ``aligned`` (their DTW-aligned global
        paths, (n_demos, T, 2)), ``warp`` (mean distance of the DTW paths from the
        diagonal, in samples), ``t`` (T,), ``components`` and ``bic``,
        ``tpgmm``, ``gmm``, ``situations`` (n_situations, 2, 3, 3), ``truths``
        (n_situations, T, 2), and the reproductions ``tp`` and ``plain``: lists
        of :class:`Reproduction`, one per situation.
    """
    data = make_tp_demonstrations(
        n_demos, n_steps, time_warp=0.5, random_state=random_state
    )
    # DTW on the views of each demonstration from its own frames: at the start the
    # start-frame view agrees across situations, at the end the goal-frame view.
    views = [
        project(demo, frames).reshape(n_steps, -1)
        for demo, frames in zip(data.demos, data.situations, strict=True)
    ]
    aligned, paths = dtw_align(views, band=n_steps // 4, return_paths=True)
    warp = float(np.mean([np.abs(p[:, 0] - p[:, 1]).mean() for p in paths]))
    t = data.t[:n_steps]
    X = np.tile(t, n_demos)[:, None]
    local = aligned.reshape(-1, N_FRAMES, 2)
    frames = np.repeat(data.situations, n_steps, axis=0)
    glob = unproject(local, frames)[:, 0]  # every view maps to the same point

    models = [TPGMM(k, random_state=random_state).fit(X, local) for k in components]
    bic = [m.bic(X, local) for m in models]
    tpgmm = models[int(np.argmin(bic))]
    gmm = GMM(tpgmm.n_components, init_params="time", random_state=random_state)
    gmm.fit(X, glob)

    situations = data.task.sample_frames(n_situations, random_state=random_state + 1)
    dt = float(t[1] - t[0])
    plain_mean, plain_cov = gmm.predict(t[:, None], return_cov=True)
    truths, tp, plain = [], [], []
    for new in situations:
        truth = data.task.trajectory(t, new)
        truths.append(truth)
        tp.append(
            _reproduce(*tpgmm.predict(t[:, None], new, return_cov=True), truth, dt)
        )
        plain.append(_reproduce(plain_mean, plain_cov, truth, dt))
    return Bunch(
        data=data,
        aligned=glob.reshape(n_demos, n_steps, 2),
        warp=warp,
        t=t,
        components=list(components),
        bic=bic,
        tpgmm=tpgmm,
        gmm=gmm,
        situations=situations,
        truths=np.stack(truths),
        tp=tp,
        plain=plain,
    )


def _draw_frames(ax, frames, color, scale=0.3):
    for frame in frames:
        origin = frame[:2, 2]
        for k, style in ((0, "-"), (1, ":")):
            tip = origin + scale * frame[:2, k]
            ax.plot(*np.c_[origin, tip], style, color=color, lw=1.5)


def save_figure(result: Bunch, path: Path) -> None:
    """Report Fig. 6-8 style: demonstrations, model, new situation, control."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import plot_ellipses, plot_gaussians

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax = axes[0]
    for n, demo in enumerate(result.data.demos):
        color = f"C{n % 10}"
        ax.plot(demo[:, 0], demo[:, 1], color=color, lw=1)
        _draw_frames(ax, result.data.situations[n], color)
    ax.set(
        title="demonstrations, their frames",
        xlabel="$y_1$",
        ylabel="$y_2$",
    )

    ax = axes[1]
    tpgmm = result.tpgmm
    for j, name in enumerate(("start frame", "goal frame")):
        plot_gaussians(
            tpgmm.means_[:, j, 1:],
            tpgmm.covariances_[:, j, 1:, 1:],
            n_std=1.0,
            ax=ax,
            color=f"C{j}",
        )
        ax.plot([], [], color=f"C{j}", label=name)
    ax.plot(0, 0, "k+", ms=12)
    ax.legend(loc="best", fontsize=8)
    ax.set(
        title=f"TP-GMM, K={tpgmm.n_components}, in each frame",
        xlabel="local $y_1$",
        ylabel="local $y_2$",
    )

    ax = axes[2]
    # The situation of median TP-GMM error, so that the picture is typical.
    errors = [rep.error for rep in result.tp]
    k = int(np.argsort(errors)[len(errors) // 2])
    tp, plain = result.tp[k], result.plain[k]
    step = max(1, len(result.t) // 25)
    plot_ellipses(
        tp.mean[::step], tp.cov[::step], n_std=1.0, ax=ax, color="C0", fill_alpha=0.1
    )
    ax.plot(*result.truths[k].T, "k", lw=2, label="ground truth")
    ax.plot(*tp.path.T, "C0", lw=1.5, label=f"TP-GMM + LQR (err {tp.error:.3f})")
    ax.plot(
        *plain.path.T, "C3--", lw=1.2, label=f"plain GMM + LQR (err {plain.error:.3f})"
    )
    _draw_frames(ax, result.situations[k], "0.5")
    ax.legend(loc="best", fontsize=8)
    ax.set(
        title="new situation: GMR (1 std), reproduction",
        xlabel="$y_1$",
        ylabel="$y_2$",
    )
    for ax in axes:
        ax.set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run the §7 pipeline, print the reproduction errors, save a figure.

    Parameters
    ----------
    argv : list of str, default=None
        ``--out FILE`` (figure path), ``--seed N``; default: ``sys.argv``.

    Returns
    -------
    int
        Exit status (0 on success).
    """
    parser = argparse.ArgumentParser(prog="python -m skpbd", description=__doc__)
    parser.add_argument("--out", default="skpbd-tp-demo.png", help="figure path")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    args = parser.parse_args(argv)
    result = run(random_state=args.seed)
    data = result.data
    print(
        f"demonstrations: {len(data.demos)} situations x {len(result.t)} steps, "
        "2 frames (start and goal objects), each at its own pace"
    )
    print(f"DTW on the frame views: mean shift {result.warp:.1f} samples")
    print(
        "BIC by K: "
        + ", ".join(
            f"{k}: {b:.0f}" for k, b in zip(result.components, result.bic, strict=True)
        )
    )
    print(
        f"TPGMM: K = {result.tpgmm.n_components}, {result.tpgmm.n_iter_} EM iterations"
    )
    n = len(result.situations)
    print(
        f"{n} new situations, GMR reference + finite-horizon LQR from the true start;"
        " mean distance to the ground truth (median over situations [min-max]):"
    )
    for name, reps in (("TPGMM", result.tp), ("plain GMM", result.plain)):
        for what in ("reference_error", "error"):
            vals = np.array([getattr(r, what) for r in reps])
            label = "GMR reference" if what == "reference_error" else "reproduction"
            print(
                f"  {name:<9} {label:<13} {np.median(vals):.4f} "
                f"[{vals.min():.4f}-{vals.max():.4f}]"
            )
    save_figure(result, Path(args.out))
    print(f"figure saved to {args.out}")
    return 0
