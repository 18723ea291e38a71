"""
Minimal-intervention control from demonstrations (report Fig. 4 and 5)
======================================================================

Six demonstrations of a 2-D movement agree at the start, half-way and at the end
and spread in between. A GMM on ``(t, x)`` and GMR give a reference
``N(x_hat_t, Sigma_t)``; ``LQRImpedance`` turns the precision ``Sigma_t^{-1}`` into
stiffness and damping of the double integrator ``x'' = u`` (report section 5):
stiff where the demonstrations agree, compliant where they vary. Both pieces run
as one scikit-learn Pipeline.

**Figure 4** checks the report's caption: (b) reproducing the reference path
defined by the centers ``x_hat_t`` of the Gaussians retrieved by GMR, with its
acceleration profile, against (c) the LQR reproduction, which should reduce the
accelerations and jerks while staying inside the demonstrated variability. GMR
retrieves one Gaussian per time step (section 5: "a reference trajectory in the
form of a full distribution N(x_hat_t, Sigma_t) varying at each time step t"), so
the path of (b) is the GMR mean, reproduced exactly (the script also prints the
other reading, a stiff tracker of the K component centers in turn, whose
accelerations are far larger still). Both
start in the demonstrated state (``x_hat_0`` and its velocity). The figure prints
mean and max ``|acceleration|`` and mean ``|jerk|`` of both (finite differences of
the positions, the same for every path) and says which controller bears the
caption out: the finite-horizon LQR (eq. 5.0.2, with its feedforward) does; the
infinite-horizon LQR (eq. 5.0.3) does not, because it holds each target fixed and
lags the moving reference. An earlier version of this figure started the LQR at
rest while the reference moved at about 3 units/s; the start-up transient then
made every LQR number larger than the reference's.

**Figure 5** shows the difference between the two horizons: their stiffness along
the movement (the finite horizon anticipates the via-points and relaxes at the
end) and their response to a push, measured as the difference between the pushed
and the unpushed run.

The figures stay open after saving, so that sphinx-gallery shows them.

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
from skpbd.plotting import plot_flow_tube_2d, plot_stiffness, plot_stiffness_key

# sphinx-gallery runs the script from its folder without __file__.
HERE = Path(globals().get("__file__", "plot.py")).resolve().parent

N_STEPS = 200
DURATION = 2.0
CONTROL_COST = 1e-3  # R = r I; the gains scale as sqrt(1 / r)
N_STD = 2.0
DEMO_STYLE = {"color": "0.6", "linewidth": 0.8}
HORIZON_COLORS = {"finite": "C3", "infinite": "C0"}
PUSH = np.array([0.0, -60.0])  # acceleration of the push, applied for 0.1 s
PUSH_STEPS = slice(45, 55)  # t = 0.45 .. 0.55, where the demonstrations spread
BOX = {"boxstyle": "round", "facecolor": "white", "alpha": 0.9}


def mahalanobis(x, mean, cov):
    """``((x - mean)^T cov^{-1} (x - mean))^(1/2)`` row by row."""
    err = x - mean
    return np.sqrt(np.einsum("ti,tij,tj->t", err, np.linalg.inv(cov), err))


def motion_profile(position, dt):
    """|acceleration| and |jerk| of a sampled path, by finite differences."""
    vel = np.gradient(position, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    jerk = np.gradient(acc, dt, axis=0)
    return np.linalg.norm(acc, axis=1), np.linalg.norm(jerk, axis=1)


def motion_stats(position, dt):
    """Mean and max |acceleration| and mean |jerk| (the numbers of Fig. 4)."""
    acc, jerk = motion_profile(position, dt)
    return {"mean |a|": acc.mean(), "max |a|": acc.max(), "mean |j|": jerk.mean()}


def fit_controllers(t, y, dt):
    """One GMM -> LQRImpedance Pipeline per horizon; gains along the GMR path."""
    t_query = t[:N_STEPS, None]
    out = {}
    for horizon in ("finite", "infinite"):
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


def reproduce(mean, gains, dt, **kwargs):
    """The LQR tracker of eq. 5.1.31 from the demonstrated start state."""
    kp, kv, ff = gains
    v0 = np.gradient(mean, dt, axis=0)[0]
    return simulate(mean, kp, kv, dt=dt, dx0=v0, feedforward=ff, **kwargs)


def _tube(ax, demos, mean, cov):
    for demo in demos:
        ax.plot(demo[:, 0], demo[:, 1], **DEMO_STYLE)
    plot_flow_tube_2d(mean, cov, n_std=N_STD, ax=ax, color="C2", fill_alpha=0.2)
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.set_aspect("equal", adjustable="datalim")


def _table(stats):
    rows = [f"{'':13s}{'mean|a|':>8s}{'max|a|':>8s}{'mean|j|':>8s}"]
    for name, s in stats.items():
        rows.append(
            f"{name:13s}{s['mean |a|']:8.2f}{s['max |a|']:8.1f}{s['mean |j|']:8.1f}"
        )
    return "\n".join(rows)


def _verdict(stats, name):
    ref, run = stats["GMR centers"], stats[name]
    lower = [k for k in ref if run[k] < ref[k]]
    if len(lower) == len(ref):
        return f"{name}: all three lower (caption holds)"
    higher = ", ".join(k for k in ref if k not in lower)
    return (
        f"{name}: {higher} NOT lower\n  (eq. 5.0.3 holds each target fixed; "
        "-Kv x' brakes\n  the moving reference, which it then lags)"
    )


def figure4(t_demo, demos, mean, cov, gains, dt):
    runs = {f"LQR {h}": reproduce(mean, g, dt) for h, g in gains.items()}
    stats = {"GMR centers": motion_stats(mean, dt)}
    stats.update({name: motion_stats(run.position, dt) for name, run in runs.items()})
    dist = mahalanobis(runs["LQR finite"].position, mean, cov)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    ax = axes[0]
    _tube(ax, demos, mean, cov)
    ax.plot(mean[:, 0], mean[:, 1], color="C2", label="GMR centers $\\hat{x}_t$")
    ax.set_title(f"(a) demonstrations, GMR $\\pm${N_STD:g} std")
    ax.legend(loc="lower right")

    ax = axes[1]
    acc, _ = motion_profile(mean, dt)
    ax.plot(t_demo, acc, color="C2", lw=2, label="(b) GMR centers")
    for name, run in runs.items():
        horizon = name.split()[1]
        acc, _ = motion_profile(run.position, dt)
        ax.plot(
            t_demo,
            acc,
            color=HORIZON_COLORS[horizon],
            linestyle="-" if horizon == "finite" else "--",
            lw=1.2,
            label=f"(c) {name} horizon",
        )
    ax.set_ylim(0, 1.9 * max(line.get_ydata().max() for line in ax.lines))
    ax.set_xlabel("t")
    ax.set_ylabel("|acceleration|")
    ax.set_title("(b) acceleration along the GMR path and the LQR")
    ax.legend(fontsize=7, loc="upper right", bbox_to_anchor=(1.0, 0.62))
    ax.text(
        0.02,
        0.97,
        _table(stats)
        + "\n"
        + _verdict(stats, "LQR finite")
        + "\n"
        + _verdict(stats, "LQR infinite"),
        transform=ax.transAxes,
        va="top",
        family="monospace",
        fontsize=7,
        bbox=BOX,
    )

    ax = axes[2]
    kp = gains["finite"].stiffness
    # The discrete-time finite-horizon gains are symmetric to about 1 % only
    # (printed by main): draw their symmetric part.
    kp = 0.5 * (kp + np.swapaxes(kp, 1, 2))
    repro = runs["LQR finite"].position
    _tube(ax, demos, mean, cov)
    every = slice(0, N_STEPS - 10, 10)  # the gains fade to 0 at the very end
    key = float(f"{np.linalg.eigvalsh(kp).max():.0e}")
    scale = 0.12 / key
    plot_stiffness(mean[every], kp[every], scale=scale, ax=ax, color="C1")
    plot_stiffness_key(key, scale, ax=ax, loc="upper right", color="C1")
    ax.plot(*mean.T, color="C2", lw=1, linestyle="--", label="GMR centers")
    ax.plot(*repro.T, color="C3", lw=1.5, label="LQR, finite horizon")
    ax.set_title("(c) LQR reproduction, stiffness ellipses")
    ax.legend(loc="lower right", fontsize=8)
    ax.text(
        0.02,
        0.03,
        f"max Mahalanobis distance to GMR {dist.max():.2f}\n"
        f"(inside the {N_STD:g}-std boundary: {dist.max() < N_STD})",
        transform=ax.transAxes,
        fontsize=8,
        bbox=BOX,
    )
    fig.suptitle(
        "Minimal intervention controller from GMR (report Fig. 4), "
        f"R = {CONTROL_COST:g} I, both started in the demonstrated state"
    )
    fig.tight_layout()
    return fig, stats, dist.max()


def _recovery_time(t, dev, after):
    """Time from the end of the push until |dev| stays below 10 % of its peak."""
    late = np.flatnonzero(dev >= 0.1 * dev.max())
    return t[late[-1]] - t[after] if late.size else 0.0


def figure5(t_demo, demos, mean, cov, gains, dt):
    push = np.zeros((N_STEPS, 2))
    push[PUSH_STEPS] = PUSH
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    _tube(axes[0], demos, mean, cov)
    stats = {}
    for horizon, g in gains.items():
        color = HORIZON_COLORS[horizon]
        free = reproduce(mean, g, dt).position
        pushed = reproduce(mean, g, dt, perturbation=push).position
        dev = np.linalg.norm(pushed - free, axis=1)
        axes[0].plot(*free.T, color=color, lw=0.8, linestyle=":")
        axes[0].plot(*pushed.T, color=color, lw=1.5, label=f"{horizon}, pushed")
        stiff = np.linalg.eigvalsh(0.5 * (g.stiffness + g.stiffness.mT))
        axes[1].plot(t_demo, stiff[:, -1], color=color, label=f"{horizon}: max")
        axes[1].plot(
            t_demo, stiff[:, 0], color=color, linestyle="--", label=f"{horizon}: min"
        )
        peak = int(np.argmax(dev))
        rec = _recovery_time(t_demo, dev, PUSH_STEPS.stop)
        axes[2].plot(
            t_demo,
            dev,
            color=color,
            label=f"{horizon}: peak {dev[peak]:.3f} at t={t_demo[peak]:.2f}, "
            f"back < 10% after {rec:.2f} s",
        )
        stats[horizon] = {
            "peak": dev[peak],
            "t_peak": t_demo[peak],
            "recovery": rec,
            "mahalanobis": mahalanobis(pushed, mean, cov).max(),
            "mahalanobis_free": mahalanobis(free, mean, cov).max(),
            "stiffness_end": stiff[-1, -1],
        }
    axes[0].plot([], [], color="0.3", lw=0.8, linestyle=":", label="without push")
    at = mean[PUSH_STEPS.start]
    tail = at - 0.35 * PUSH / np.linalg.norm(PUSH)
    axes[0].annotate("", at, tail, arrowprops={"arrowstyle": "->", "lw": 2})
    axes[0].text(*(tail + [0.05, 0.0]), "push")
    axes[0].set_title("(a) reproductions with and without the push")
    axes[0].legend(loc="lower right", fontsize=8)
    axes[1].set_xlabel("t")
    axes[1].set_ylabel("stiffness eigenvalues (1/s$^2$)")
    axes[1].set_title("(b) stiffness along the movement")
    axes[1].legend(fontsize=8)
    axes[1].text(
        0.02,
        0.97,
        "at the end: "
        + ", ".join(f"{h} {s['stiffness_end']:.0f}" for h, s in stats.items()),
        transform=axes[1].transAxes,
        va="top",
        fontsize=8,
        bbox=BOX,
    )
    for ax in axes[1:]:
        ax.axvspan(t_demo[PUSH_STEPS.start], t_demo[PUSH_STEPS.stop], color="0.88")
    axes[2].set_xlabel("t")
    axes[2].set_ylabel("|pushed - unpushed position|")
    axes[2].set_title(
        f"(c) response to a push of {np.linalg.norm(PUSH):g} for 0.1 s (grey)"
    )
    axes[2].legend(fontsize=7, loc="upper right")
    axes[2].text(
        0.98,
        0.6,
        "max Mahalanobis distance to GMR, pushed (unpushed):\n"
        + ", ".join(
            f"{h} {s['mahalanobis']:.2f} ({s['mahalanobis_free']:.2f})"
            for h, s in stats.items()
        ),
        transform=axes[2].transAxes,
        ha="right",
        fontsize=8,
        bbox=BOX,
    )
    fig.suptitle("Finite vs infinite horizon (report Fig. 5)")
    fig.tight_layout()
    return fig, stats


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

    t, y, demos = make_demonstrations(
        n_demos=6, n_steps=N_STEPS, duration=DURATION, random_state=0
    )
    t_demo = t[:N_STEPS]
    dt = t_demo[1] - t_demo[0]
    print(f"data: {len(demos)} demonstrations x {N_STEPS} steps, dt={dt:.4f}")
    pipe, mean, cov, gains = fit_controllers(t, y, dt)
    print(f"pipeline: {' -> '.join(pipe.named_steps)}")
    for horizon, g in gains.items():
        eig = np.linalg.eigvalsh(0.5 * (g.stiffness + g.stiffness.mT))
        asym = np.abs(g.stiffness - g.stiffness.mT).max() / np.abs(g.stiffness).max()
        print(
            f"{horizon:8s} stiffness eigenvalues {eig.min():.0f} .. {eig.max():.0f}; "
            f"at the end {eig[-1].max():.0f}; asymmetry {asym:.1e}"
        )
    kp, kv, _ = gains["infinite"]
    gap = np.abs(kv - np.array([_sqrtm(2 * k) for k in kp])).max()
    print(f"infinite horizon: max |Kv - (2 Kp)^(1/2)| = {gap:.1e} (eq. 5.2.10)")

    fig4, stats4, dist = figure4(t_demo, demos, mean, cov, gains, dt)
    print("Fig. 4, started in the demonstrated state (mean|a|, max|a|, mean|jerk|):")
    for name, s in stats4.items():
        print(f"  {name:13s} " + "  ".join(f"{v:7.2f}" for v in s.values()))
    print(f"  finite-horizon reproduction: max Mahalanobis distance {dist:.2f}")
    for horizon, g in gains.items():
        rest = simulate(mean, *g[:2], dt=dt, feedforward=g.feedforward).position
        s = motion_stats(rest, dt)
        print(
            f"  started at rest instead, LQR {horizon:8s} "
            + "  ".join(f"{v:7.2f}" for v in s.values())
        )
    steps, s = stepwise_centers(pipe[0], t_demo, dt, gains["infinite"].stiffness)
    print(
        "  another reading of (b), a stiff PD tracking the K centers in turn "
        f"({steps} switches): " + "  ".join(f"{v:7.2f}" for v in s.values())
    )
    fig5, stats5 = figure5(t_demo, demos, mean, cov, gains, dt)
    for horizon, s in stats5.items():
        print(
            f"Fig. 5 {horizon:8s} push response: peak {s['peak']:.3f} at "
            f"t={s['t_peak']:.2f}, back below 10% after {s['recovery']:.2f} s; "
            f"max Mahalanobis distance {s['mahalanobis']:.2f} "
            f"(unpushed {s['mahalanobis_free']:.2f})"
        )
    for name, fig in [
        ("fig4_minimal_intervention.png", fig4),
        ("fig5_finite_vs_infinite.png", fig5),
    ]:
        path = args.out / name
        fig.savefig(path, dpi=110)
        print(f"saved {path}")


def stepwise_centers(gmm, t_demo, dt, stiffness):
    """The K component centers in time order, tracked by a stiff PD controller.

    Component k is the target while its input weight h_k(t) (eq. 3.0.8, from
    the marginal in t) is the largest; the PD has the largest infinite-horizon
    stiffness, critically damped. Printed only, as the other reading of (b).
    """
    var_t = gmm.covariances_[:, 0, 0]
    log_h = np.log(gmm.weights_) - 0.5 * (
        (t_demo[:, None] - gmm.means_[:, 0]) ** 2 / var_t + np.log(var_t)
    )
    active = np.argmax(log_h, axis=1)
    kp = np.linalg.eigvalsh(stiffness).max()
    target = gmm.means_[active, 1:]
    run = simulate(target, kp, 2.0 * np.sqrt(kp), dt=dt)
    return int((np.diff(active) != 0).sum()), motion_stats(run.position, dt)


def _sqrtm(mat):
    eigval, eigvec = np.linalg.eigh(mat)
    return (eigvec * np.sqrt(eigval)) @ eigvec.T


if __name__ == "__main__":
    main()
