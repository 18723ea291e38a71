"""The task-parameterized end-to-end pipeline of report §7.

Demonstrations of a two-object task in several situations, performed at their own
pace -> DTW on the frame views -> local observations in every frame -> TPGMM (K by
BIC) -> a new situation -> GMR reference and covariance -> minimal-intervention
LQR gains -> simulated reproduction, compared with the ground truth of the new
situation (and with a plain GMM on global coordinates).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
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
    stiffness : ndarray of shape (T, D, D)
        Finite-horizon LQR stiffness along the reproduction.
    reference_error : float
        Mean distance of ``mean`` to the ground truth.
    error : float
        Mean distance of ``path`` to the ground truth.
    """

    mean: np.ndarray
    cov: np.ndarray
    path: np.ndarray
    stiffness: np.ndarray
    reference_error: float
    error: float


#: The candidate numbers of components: a grid wide enough to contain the BIC
#: minimum of this data for the seeds tried (K near 30, see :func:`run`).
COMPONENTS = (2, 4, 6, 8, 10, 12, 16, 20, 24, 28, 32, 36, 40, 48)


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
        kp,
        float(np.linalg.norm(mean - truth, axis=1).mean()),
        float(np.linalg.norm(path - truth, axis=1).mean()),
    )


def run(
    n_demos: int = 12,
    n_steps: int = 200,
    components: Sequence[int] = COMPONENTS,
    n_situations: int = 20,
    random_state: int = 0,
) -> Bunch:
    """Run the pipeline and return every intermediate result.

    K is the BIC minimum over ``components``. On these demonstrations (12
    DTW-aligned demonstrations of 200 samples each, white noise 0.005) the BIC
    curve keeps falling until K is about 30: every sample counts as independent
    evidence, so each extra component that follows the curved path a little
    more closely gains more log-likelihood (it grows with N = 2,400) than BIC's
    penalty costs (it grows with log N). The report does not choose K by BIC
    (it lists BIC among other model-selection criteria, Fig. 2); the figure
    shows next to the BIC curve the GMR reference error in the new situations,
    which is what the choice is for.

    Parameters
    ----------
    n_demos : int, default=12
    n_steps : int, default=200
    components : sequence of int, default=COMPONENTS
        Candidate numbers of components, chosen by BIC.
    n_situations : int, default=20
        New situations in which both models reproduce the task.
    random_state : int, default=0

    Returns
    -------
    Bunch
        ``data`` (the demonstrations), ``aligned`` (their DTW-aligned global
        paths, (n_demos, T, 2)), ``warp`` (mean distance of the DTW paths from the
        diagonal, in samples), ``n_samples`` (rows given to EM), ``t`` (T,),
        ``components``, ``bic`` and
        ``bic_inside`` (whether the minimum is inside the grid, not at an end),
        ``reference_error_by_k`` (median GMR reference error over the new
        situations, for each K), ``tpgmm``, ``gmm``, ``situations``
        (n_situations, 2, 3, 3), ``truths`` (n_situations, T, 2), and the
        reproductions ``tp`` and ``plain``: lists of :class:`Reproduction`, one
        per situation.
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

    components = [int(k) for k in components]
    models = [TPGMM(k, random_state=random_state).fit(X, local) for k in components]
    bic = [m.bic(X, local) for m in models]
    best = int(np.argmin(bic))
    tpgmm = models[best]
    # The same K for the plain GMM; EM on the global paths of different
    # situations needs more than the default 100 iterations for some seeds.
    gmm = GMM(
        tpgmm.n_components, init_params="time", max_iter=1000, random_state=random_state
    )
    gmm.fit(X, glob)

    situations = data.task.sample_frames(n_situations, random_state=random_state + 1)
    truths = np.stack([data.task.trajectory(t, new) for new in situations])
    query = t[:, None]
    reference_error_by_k = [
        float(
            np.median(
                [
                    np.linalg.norm(m.predict(query, new) - truth, axis=1).mean()
                    for new, truth in zip(situations, truths, strict=True)
                ]
            )
        )
        for m in models
    ]
    dt = float(t[1] - t[0])
    plain_mean, plain_cov = gmm.predict(query, return_cov=True)
    tp, plain = [], []
    for new, truth in zip(situations, truths, strict=True):
        tp.append(_reproduce(*tpgmm.predict(query, new, return_cov=True), truth, dt))
        plain.append(_reproduce(plain_mean, plain_cov, truth, dt))
    return Bunch(
        data=data,
        aligned=glob.reshape(n_demos, n_steps, 2),
        n_samples=len(X),
        warp=warp,
        t=t,
        components=components,
        bic=bic,
        bic_inside=0 < best < len(components) - 1,
        reference_error_by_k=reference_error_by_k,
        tpgmm=tpgmm,
        gmm=gmm,
        situations=situations,
        truths=truths,
        tp=tp,
        plain=plain,
    )


FRAME_STYLE = {"start": ("C0", "o"), "goal": ("C3", "s")}
_PLOT_HINT = (
    "python -m skpbd draws its figure with matplotlib, which is not installed.\n"
    'Install the plot extra:  pip install "skpbd[plot]"\n'
    "or run without the figure:  python -m skpbd --no-plot"
)


def _frames(ax, situations, plot_frames, label=True, **kwargs):
    """Start and goal frames of one or more situations, with a legend entry."""
    pairs = np.reshape(situations, (-1, N_FRAMES, 3, 3))
    for j, name in enumerate(FRAME_STYLE):
        color, marker = FRAME_STYLE[name]
        plot_frames(
            pairs[:, j],
            ax=ax,
            color=color,
            marker=marker,
            label=f"{name} object frame" if label else None,
            **kwargs,
        )


def _symmetric(kp):
    """The symmetric part (the discrete finite-horizon gains are ~1 % off)."""
    return 0.5 * (kp + np.swapaxes(kp, -1, -2))


def _stiffness_scale(stiffness, length=0.12):
    """A round key value (the median stiffest direction), its drawing scale.

    The stiffness spans more than an order of magnitude along a reproduction
    (stiff at both ends, compliant in between); a key at the median keeps the
    compliant middle visible.
    """
    key = float(f"{np.median(np.linalg.eigvalsh(_symmetric(stiffness))[..., -1]):.0e}")
    return key, length / key


def save_figure(result: Bunch, path: Path) -> None:
    """Demonstrations and frames, the model, BIC over K, new situations, control.

    Top row: (a) the demonstrations with their frames, (b) the TP-GMM in each
    frame, (c) BIC over K with the chosen K and the GMR reference error of each
    K, (d) the reproduction error of both models in every new situation (the
    numbers the printed medians summarize). Bottom row: (e-g) three new
    situations (the best, the median and the worst for TP-GMM), with the
    finite-horizon stiffness along the TP-GMM reproduction, (h) that stiffness
    over time.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import (
        plot_frames,
        plot_gaussians,
        plot_stiffness,
        plot_stiffness_key,
    )

    fig, axes = plt.subplots(2, 4, figsize=(21, 10))
    tpgmm = result.tpgmm
    k_best = tpgmm.n_components

    ax = axes[0, 0]
    for n, demo in enumerate(result.data.demos):
        ax.plot(*demo.T, color=f"C{n % 10}", lw=0.8, alpha=0.8)
    _frames(ax, result.data.situations, plot_frames)
    ax.plot([], [], "k-", label="frame axis $A e_1$")
    ax.plot([], [], "k:", label="frame axis $A e_2$")
    ax.legend(loc="upper left", fontsize=7)
    ax.set(
        title=f"(a) {len(result.data.demos)} demonstrations, each in its situation",
        xlabel="$y_1$",
        ylabel="$y_2$",
    )

    ax = axes[0, 1]
    for j, name in enumerate(FRAME_STYLE):
        color = FRAME_STYLE[name][0]
        plot_gaussians(
            tpgmm.means_[:, j, 1:],
            tpgmm.covariances_[:, j, 1:, 1:],
            n_std=1.0,
            ax=ax,
            color=color,
            fill_alpha=0.1,
        )
        ax.plot([], [], color=color, label=f"in the {name} frame")
    ax.plot(0, 0, "k+", ms=12, label="frame origin")
    ax.legend(loc="upper left", fontsize=7)
    ax.set(
        title=f"(b) TP-GMM, K={k_best}, 1 std, local coordinates",
        xlabel="local $y_1$",
        ylabel="local $y_2$",
    )

    ax = axes[0, 2]
    ks, bic = np.array(result.components), np.array(result.bic)
    ax.plot(ks, bic, "o-", color="C0", ms=4, label="BIC")
    ax.plot(k_best, bic[ks == k_best], "*", color="C3", ms=16, label=f"K={k_best}")
    ax.set(title="(c) K by BIC (minimum starred)", xlabel="K", ylabel="BIC")
    twin = ax.twinx()
    twin.plot(
        ks, result.reference_error_by_k, "s--", color="C2", ms=3, label="GMR error"
    )
    twin.set_ylabel("median GMR reference error, new situations", color="C2")
    note = (
        f"BIC minimum at K={k_best}, inside the grid"
        if result.bic_inside
        else f"BIC still falling at K={k_best}, the END of the grid"
    )
    i_err = int(np.argmin(result.reference_error_by_k))
    note += (
        f"\nsmallest GMR error at K={ks[i_err]}"
        f" ({result.reference_error_by_k[i_err]:.3f}; at K={k_best}:"
        f" {result.reference_error_by_k[int(np.flatnonzero(ks == k_best)[0])]:.3f})"
        f"\nBIC counts {result.n_samples:,} dense, correlated samples as"
        "\nindependent: extra components keep paying off"
    )
    ax.text(
        0.97,
        0.6,
        note,
        transform=ax.transAxes,
        ha="right",
        fontsize=7,
        bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.9},
    )
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [line.get_label() for line in lines], fontsize=7)

    ax = axes[0, 3]
    err = {
        "TP-GMM": np.array([r.error for r in result.tp]),
        "plain GMM": np.array([r.error for r in result.plain]),
    }
    n = len(result.tp)
    for i in range(n):
        ax.plot([0, 1], [err["TP-GMM"][i], err["plain GMM"][i]], color="0.8", lw=0.8)
    for x, vals in enumerate(err.values()):
        color = "C0" if x == 0 else "C3"
        ax.plot(np.full(n, x), vals, "o", color=color, ms=4)
        med = float(np.median(vals))
        ax.plot([x - 0.2, x + 0.2], [med, med], color=color, lw=2.5)
        ax.text(x + 0.22, med, f"median {med:.3f}", va="center", fontsize=8)
    wins = int((err["TP-GMM"] < err["plain GMM"]).sum())
    ax.text(
        0.5,
        0.03,
        f"TP-GMM better in {wins} of {n}",
        transform=ax.transAxes,
        ha="center",
        va="bottom",
        fontsize=8,
    )
    ax.set(
        xticks=[0, 1],
        xticklabels=list(err),
        xlim=(-0.5, 1.8),
        ylim=(0, None),
        ylabel="mean distance to the ground truth",
        title=f"(d) reproduction error, {n} new situations",
    )

    order = np.argsort(err["TP-GMM"])
    shown = {"best": order[0], "median": order[n // 2], "worst": order[-1]}
    key, scale = _stiffness_scale(
        np.stack([result.tp[i].stiffness for i in shown.values()])
    )
    step = max(1, len(result.t) // 20)
    for ax, (which, i) in zip(axes[1, :3], shown.items(), strict=True):
        tp, plain = result.tp[i], result.plain[i]
        ax.plot(*result.truths[i].T, "k", lw=2.5, label="ground truth")
        ax.plot(*tp.path.T, "C0", lw=1.5, label=f"TP-GMM + LQR, error {tp.error:.3f}")
        ax.plot(
            *plain.path.T,
            "C3--",
            lw=1.2,
            label=f"plain GMM + LQR, error {plain.error:.3f}",
        )
        kp = _symmetric(tp.stiffness)
        # Ellipses up to 5x the key; the stiff ends are drawn in panel (h).
        drawn = np.arange(0, len(kp), step)
        drawn = drawn[np.linalg.eigvalsh(kp[drawn])[:, -1] <= 5 * key]
        plot_stiffness(
            tp.path[drawn],
            kp[drawn],
            scale=scale,
            ax=ax,
            color="C1",
            label=f"TP-GMM stiffness (where < {5 * key:g})",
        )
        plot_stiffness_key(key, scale, ax=ax, loc="lower right", color="C1")
        _frames(ax, result.situations[i], plot_frames, label=False)
        ax.legend(loc="upper left", fontsize=7)
        ax.set(
            title=f"({'efg'[list(shown).index(which)]}) new situation {i}: "
            f"{which} of {n} for TP-GMM",
            xlabel="$y_1$",
            ylabel="$y_2$",
        )

    ax = axes[1, 3]
    for (which, i), style in zip(shown.items(), ("-", "--", ":"), strict=True):
        kp = result.tp[i].stiffness
        eig = np.linalg.eigvalsh(_symmetric(kp))
        ax.plot(
            result.t, eig[:, -1], "C1" + style, label=f"situation {i} ({which}): max"
        )
        ax.plot(result.t, eig[:, 0], "C4" + style, label=f"situation {i}: min")
    ax.set(
        title="(h) TP-GMM stiffness along the reproduction",
        xlabel="t",
        ylabel="stiffness (1/s$^2$)",
    )
    ax.legend(fontsize=7)
    for ax in (axes[0, 0], axes[0, 1], *axes[1, :3]):
        ax.set_aspect("equal", adjustable="datalim")
    fig.suptitle(
        "python -m skpbd: TP-GMM (report §6-7) against a plain GMM on global"
        " coordinates, finite-horizon minimal-intervention LQR"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run the §7 pipeline, print the reproduction errors, save a figure.

    Parameters
    ----------
    argv : list of str, default=None
        ``--out FILE`` (figure path), ``--seed N``, ``--no-plot``; default:
        ``sys.argv``.

    Returns
    -------
    int
        Exit status: 0 on success, 1 when matplotlib is missing for the figure
        (checked before any work).
    """
    parser = argparse.ArgumentParser(prog="python -m skpbd", description=__doc__)
    parser.add_argument("--out", default="skpbd-tp-demo.png", help="figure path")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument(
        "--no-plot", action="store_true", help="print the results, save no figure"
    )
    args = parser.parse_args(argv)
    if not args.no_plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            print(_PLOT_HINT, file=sys.stderr)
            return 1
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
    where = (
        "the minimum, inside the grid"
        if result.bic_inside
        else "at an END of the grid: the minimum is outside it"
    )
    print(
        f"TPGMM: K = {result.tpgmm.n_components} ({where}), "
        f"{result.tpgmm.n_iter_} EM iterations"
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
    if not args.no_plot:
        save_figure(result, Path(args.out))
        print(f"figure saved to {args.out}")
    return 0
