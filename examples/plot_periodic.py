"""
Wrapped GMM and wrapped GMR on a phase-driven gait (report §2.3 and 3.2)
========================================================================

Six demonstrations of a walking cycle, each recorded from a different starting
phase: the gait phase ``phi`` (periodic, 2 pi) drives a hip and a knee angle, and
the foot's orientation ``theta`` turns once per cycle, so it wraps at 2 pi too.
``WrappedGMM`` learns ``P(phi, hip, knee, theta)`` with ``phi`` and ``theta``
periodic; wrapped GMR (eq. 3.2.1) then retrieves ``P(hip, knee, theta | phi)``.

Figure: the hip and knee flow tubes over one and a half cycles, continuous where
the phase wraps, against a plain GMM whose regression jumps there (the insets
zoom on the wrap and print both jumps); the foot
orientation, averaged on the circle (a plain GMM averages the two sides of the
wrap to the middle of the period); and the hip-knee cycle, which the wrapped
model closes.

The figures stay open after saving, so that sphinx-gallery shows them.

Run ``python examples/plot_periodic.py [--out DIR]``; the PNG goes to DIR
(default ``examples/output/``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from skpbd.mixture import GMM, WrappedGMM
from skpbd.plotting import plot_flow_tube

# sphinx-gallery runs the script from its folder without __file__.
HERE = Path(globals().get("__file__", "plot.py")).resolve().parent

TWO_PI = 2.0 * np.pi
N_COMPONENTS = 8
N_STD = 2.0


def gait(phase, amplitude=1.0):
    """Hip, knee (rad) and foot orientation (rad, wrapped) along the gait phase."""
    hip = amplitude * (0.45 * np.sin(phase) + 0.1 * np.sin(2 * phase))
    knee = amplitude * 0.6 * np.exp(2.0 * (np.cos(phase - 2.4) - 1.0))
    foot = np.mod(phase + 0.6 * np.sin(phase) + 2.0, TWO_PI)
    return np.column_stack([hip, knee, foot])


def demonstrations(n_demos=6, n_steps=150, seed=0):
    """Phase-indexed cycles from random starting phases, with amplitude and noise."""
    rng = np.random.default_rng(seed)
    phases, outputs = [], []
    for _ in range(n_demos):
        start = rng.uniform(0, TWO_PI)
        phase = np.mod(start + np.linspace(0, TWO_PI, n_steps, endpoint=False), TWO_PI)
        y = gait(phase, amplitude=rng.uniform(0.85, 1.15))
        y[:, :2] += 0.02 * rng.standard_normal((n_steps, 2))
        y[:, 2] = np.mod(y[:, 2] + 0.04 * rng.standard_normal(n_steps), TWO_PI)
        phases.append(phase)
        outputs.append(y)
    return np.concatenate(phases)[:, None], np.vstack(outputs)


def _wrapped_line(ax, x, y, **kwargs):
    """Plot an angle in [0, 2 pi) without drawing the vertical jumps at the wrap."""
    y = np.asarray(y, dtype=float).copy()
    y[1:][np.abs(np.diff(y)) > np.pi] = np.nan
    return ax.plot(x, y, **kwargs)


def _wrap_inset(ax, X, y, wrapped, plain, j, jump_w, jump_p, half=0.25):
    """Zoom on phi = 2 pi: the plain GMR jumps there, the wrapped one does not."""
    inset = ax.inset_axes([0.05, 0.56, 0.33, 0.36])
    left = np.linspace(TWO_PI - half, TWO_PI, 50, endpoint=False)
    right = np.linspace(TWO_PI, TWO_PI + half, 50)
    near = np.abs(np.mod(X[:, 0] + np.pi, TWO_PI) - np.pi) < half
    phase = np.where(X[near, 0] > np.pi, X[near, 0], X[near, 0] + TWO_PI)
    inset.plot(phase, y[near, j], ".", ms=2, color="0.6")
    both = np.r_[left, right]
    inset.plot(both, wrapped.predict(both[:, None])[:, j], color="C0", lw=2)
    for side in (left, right):
        inset.plot(
            side, plain.predict(np.mod(side, TWO_PI)[:, None])[:, j], "--", color="C3"
        )
    inset.axvline(TWO_PI, color="k", lw=0.6, ls=":")
    inset.set_title(
        f"at $\\varphi = 2\\pi$: plain jumps {jump_p:.3f},\nwrapped {jump_w:.0e} rad",
        fontsize=7,
    )
    inset.tick_params(labelsize=6)
    inset.set_xticks([TWO_PI - half, TWO_PI, TWO_PI + half], ["", "2$\\pi$", ""])


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=(__doc__ or "").strip().partition("\n")[0]
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=HERE / "output",
        help="directory for the PNG file (default: examples/output/)",
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    X, y = demonstrations()
    print(f"data: {len(X)} samples (6 cycles), outputs [hip, knee, foot] {y.shape}")
    wrapped = WrappedGMM(
        N_COMPONENTS, period=[TWO_PI, None, None, TWO_PI], random_state=0
    ).fit(X, y)
    plain = GMM(N_COMPONENTS, random_state=0).fit(X, y)
    print(
        f"WrappedGMM: {wrapped.n_iter_} EM iterations, converged={wrapped.converged_},"
        f" lattice of {len(wrapped.lattice_)} offsets, mean log-likelihood "
        f"{wrapped.score(X, y):.3f} (plain GMM {plain.score(X, y):.3f})"
    )

    # Queries over one and a half cycles: phases beyond 2 pi are the same phases.
    query = np.linspace(-np.pi / 2, TWO_PI + np.pi / 2, 600)
    mean_w, cov_w = wrapped.predict(query[:, None], return_cov=True)
    mean_p = plain.predict(np.mod(query, TWO_PI)[:, None])
    truth = gait(query)

    eps = 1e-9
    ends_w = wrapped.predict(np.array([[TWO_PI - eps], [eps]]))
    ends_p = plain.predict(np.array([[TWO_PI - eps], [eps]]))
    jump_w = np.abs(ends_w[0, :2] - ends_w[1, :2])
    jump_p = np.abs(ends_p[0, :2] - ends_p[1, :2])
    print(
        f"jump at the wrap (hip, knee): wrapped {jump_w.max():.1e} rad, plain GMM "
        f"{jump_p.max():.3f} rad"
    )
    err = np.abs((mean_w[:, 2] - truth[:, 2] + np.pi) % TWO_PI - np.pi)
    print(
        f"foot orientation: max circular error {err.max():.3f} rad, largest GMR "
        f"std {np.sqrt(cov_w[:, 2, 2].max()):.3f} rad"
    )

    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    names = ("hip angle", "knee angle")
    for j, ax in enumerate(axes[0]):
        for shift, grey in [(-TWO_PI, "0.8"), (0.0, "0.6"), (TWO_PI, "0.8")]:
            phase = X[:, 0] + shift  # the same data, one period over
            keep = (phase >= query[0]) & (phase <= query[-1])
            ax.plot(phase[keep], y[keep, j], ".", ms=2, color=grey)
        plot_flow_tube(
            query,
            mean_w,
            cov_w,
            dim=j,
            n_std=N_STD,
            ax=ax,
            color="C0",
            label="wrapped GMR",
        )
        ax.plot(
            query,
            mean_p[:, j],
            "--",
            color="C3",
            label="plain GMR (on phase mod 2$\\pi$)",
        )
        for x in (0.0, TWO_PI):
            ax.axvline(x, color="k", lw=0.6, ls=":")
        ax.set_xlabel("gait phase $\\varphi$ (rad)")
        ax.set_ylabel(f"{names[j]} (rad)")
        ax.set_title(f"E[{names[j]} | $\\varphi$] $\\pm$ {N_STD:g} std")
        ax.legend(loc="upper right", fontsize=8)
        _wrap_inset(ax, X, y, wrapped, plain, j, jump_w[j], jump_p[j])

    ax = axes[1, 0]
    ax.plot(X[:, 0], y[:, 2], ".", ms=2, color="0.6")
    one = np.linspace(0, TWO_PI, 400, endpoint=False)
    _wrapped_line(
        ax,
        one,
        wrapped.predict(one[:, None])[:, 2],
        color="C0",
        lw=2,
        label="wrapped GMR (circular mean)",
    )
    _wrapped_line(
        ax,
        one,
        plain.predict(one[:, None])[:, 2],
        color="C3",
        ls="--",
        label="plain GMR (linear mean)",
    )
    ax.set_xlabel("gait phase $\\varphi$ (rad)")
    ax.set_ylabel("foot orientation $\\theta$ (rad, mod 2$\\pi$)")
    ax.set_title("A periodic output: averaged on the circle")
    ax.legend(loc="upper left", fontsize=8)

    ax = axes[1, 1]
    ax.plot(y[:, 0], y[:, 1], ".", ms=2, color="0.7")
    cycle = np.linspace(0, TWO_PI, 400)
    loop_w = wrapped.predict(cycle[:, None])
    loop_p = plain.predict(cycle[:, None])
    ax.plot(loop_w[:, 0], loop_w[:, 1], color="C0", lw=2, label="wrapped GMR")
    ax.plot(loop_p[:, 0], loop_p[:, 1], "--", color="C3", label="plain GMR")
    ax.plot(
        *loop_p[[0, -1], :2].T, "o", color="C3", ms=5, label="plain: ends at the wrap"
    )
    ax.set_xlabel("hip angle (rad)")
    ax.set_ylabel("knee angle (rad)")
    ax.set_title("The hip-knee cycle over one period")
    ax.legend(loc="upper left", fontsize=8)
    fig.suptitle("Wrapped GMM / GMR of a gait cycle (report §2.3, §3.2)")
    fig.tight_layout()

    path = args.out / "periodic_gait.png"
    fig.savefig(path, dpi=110)
    print(f"saved {path}")


if __name__ == "__main__":
    main()
