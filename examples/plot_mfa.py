"""
Mixture of factor analyzers on high-dimensional demonstrations (report §2.2)
============================================================================

A 40-joint arm is shown four demonstrations of 30 time steps each: 120 samples of
the 41-D joint variable ``[t, q]``. The joints move in synergy, driven by three
latent motion primitives whose amplitudes change from one demonstration to the
next, so the variability lives in a 3-D subspace of the joint space.

A full-covariance GMM with K=4 needs ``4 * 41 * 42 / 2 = 3444`` covariance
parameters for 120 samples: each component's covariance is singular (about 30
samples in 41 dimensions), held up only by ``reg_covar``, and a fifth, held-out
demonstration is wildly improbable under it. An MFA with d=3 factors per component
(``Sigma_k = Lambda_k Lambda_k^T + Psi_k``, eq. 2.2.4) needs ``4 * (41 * 3 - 3 +
41)`` = 644 and generalizes; its BIC picks the number of factors. GMR works on the
MFA unchanged, through its reconstructed full covariances: the per-joint GMR
means of the two models nearly coincide (the figure prints how far apart they
are and draws the full GMM dashed on top).

The held-out log-likelihood is not monotone in d, and the figure prints it next to
the training log-likelihood, which is: below the three synergies, a synergy left
out of the factors is modelled as independent joint noise ``Psi``, which fits the
training demonstrations but not a held-out one whose amplitudes differ (d = 2 can
then score below d = 1); above three, the extra factors fit the training noise
and the held-out score falls slowly.

The figures stay open after saving, so that sphinx-gallery shows them.

Run ``python examples/plot_mfa.py [--out DIR]``; the PNG goes to DIR (default
``examples/output/``).
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from sklearn.exceptions import ConvergenceWarning

from skpbd.mixture import GMM, MFA
from skpbd.plotting import plot_flow_tube

# sphinx-gallery runs the script from its folder without __file__.
HERE = Path(globals().get("__file__", "plot.py")).resolve().parent

N_JOINTS, N_SYNERGIES, N_DEMOS, N_STEPS = 40, 3, 5, 30
N_COMPONENTS = 4
FACTORS = range(1, 7)
N_STD = 2.0


def make_synergy_demos(rng):
    """Demonstrations ``q = W diag(a_n) s(t) + noise``, a 3-D latent motion."""
    t = np.linspace(0.0, 1.0, N_STEPS)
    primitives = np.stack(
        [np.sin(np.pi * t), np.sin(2 * np.pi * t), 1 - np.cos(np.pi * t)], axis=-1
    )
    mixing = rng.normal(size=(N_JOINTS, N_SYNERGIES)) / np.sqrt(N_SYNERGIES)
    demos = []
    for _ in range(N_DEMOS):
        amplitude = 1.0 + 0.25 * rng.normal(size=N_SYNERGIES)
        noise = 0.02 * rng.normal(size=(N_STEPS, N_JOINTS))
        demos.append((primitives * amplitude) @ mixing.T + noise)
    return t, demos


def fit_models(t, train):
    """Full GMM and MFAs with 1..6 factors on the stacked training demos."""
    t_all = np.tile(t, len(train))[:, None]
    q_all = np.vstack(train)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gmm = GMM(N_COMPONENTS, init_params="time").fit(t_all, q_all)
        mfas = {
            d: MFA(N_COMPONENTS, d, init_params="time").fit(t_all, q_all)
            for d in FACTORS
        }
    return t_all, q_all, gmm, mfas


def plot_joint(ax, t, train, test, models, joint):
    for demo in train:
        ax.plot(t, demo[:, joint], color="0.6", linewidth=0.8)
    ax.plot(t, test[:, joint], "k--", linewidth=1.2, label="held-out demo")
    t_query = np.linspace(0.0, 1.0, 200)
    means = {}
    # MFA first, the full GMM on top: its mean dashed, its tube as an outline.
    for name in reversed(list(models)):
        model = models[name]
        mean, cov = model.predict(t_query[:, None], return_cov=True)
        means[name] = mean[:, joint]
        if name == "full GMM":
            std = np.sqrt(cov[:, joint, joint])
            ax.plot(t_query, mean[:, joint], "--", color="C3", lw=1.5, label=name)
            for sign in (-1, 1):
                ax.plot(t_query, mean[:, joint] + sign * N_STD * std, ":", color="C3")
        else:
            plot_flow_tube(
                t_query,
                mean,
                cov,
                dim=joint,
                n_std=N_STD,
                ax=ax,
                color="C0",
                label=name,
            )
    gap = np.abs(np.subtract(*means.values())).max()
    ax.text(
        0.98,
        0.03,
        f"GMR means differ by at most {gap:.3f}",
        transform=ax.transAxes,
        ha="right",
        fontsize=8,
    )
    ax.set_xlabel("t")
    ax.set_ylabel(f"$q_{{{joint}}}$")
    ax.set_title(f"GMR of joint {joint}: mean $\\pm$ {N_STD:g} std")
    ax.legend(fontsize=8, loc="best")


def plot_spectra(ax, gmm, mfa, d):
    """Eigenvalues of the joint-space covariance of the middle component."""
    k = N_COMPONENTS // 2
    for model, name, color in ((gmm, "full GMM", "C3"), (mfa, f"MFA d={d}", "C0")):
        eig = np.linalg.eigvalsh(model.covariances_[k, 1:, 1:])[::-1]
        ax.semilogy(
            np.arange(1, eig.size + 1), eig, "o-", ms=3, color=color, label=name
        )
    n_k = int(round(gmm.weights_[k] * N_STEPS * (N_DEMOS - 1)))
    ax.annotate(
        f"GMM: {n_k} samples in {N_JOINTS + 1}-D,\nthe rest is reg_covar",
        xy=(N_JOINTS - 5, 1.3 * gmm.reg_covar),
        xytext=(18, 1e-5),
        fontsize=8,
        arrowprops={"arrowstyle": "->", "color": "C3"},
    )
    ax.set_xlabel("eigenvalue rank")
    ax.set_ylabel("covariance eigenvalue")
    ax.set_title(f"spectrum of component {k}'s joint covariance")
    ax.legend(fontsize=8)


def plot_scores(ax, gmm, mfas, t_test, test, best_d, t_all, q_all):
    held_out = [mfas[d].score(t_test, test) for d in FACTORS]
    train = [mfas[d].score(t_all, q_all) for d in FACTORS]
    ax.plot(list(FACTORS), held_out, "o-", color="C0", label="MFA, held-out")
    ax.plot(list(FACTORS), train, "s--", color="C2", ms=4, label="MFA, training")
    ax.text(
        0.98,
        0.3,
        "d  held-out  training\n"
        + "\n".join(
            f"{d}  {h:8.1f}  {tr:8.1f}"
            for d, h, tr in zip(FACTORS, held_out, train, strict=True)
        )
        + f"\nfewer factors than the {N_SYNERGIES} synergies:\n the rest goes"
        " to the diagonal Psi\nmore: the extra factors fit noise",
        transform=ax.transAxes,
        ha="right",
        va="bottom",
        family="monospace",
        fontsize=7,
        bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.9},
    )
    gmm_score = gmm.score(t_test, test)
    ax.axhline(gmm_score, color="C3", label=f"full GMM ({gmm_score:.0f})")
    ax.axvline(best_d, color="0.5", linestyle=":", label=f"BIC choice d={best_d}")
    ax.set_yscale("symlog", linthresh=100.0)
    ax.set_ylim(3.0 * min(gmm_score, -100.0), 3.0 * max(max(held_out), 100.0))
    ax.set_xlabel("number of factors d")
    ax.set_ylabel("held-out log-likelihood / sample")
    ax.set_title("log-likelihood per sample by the number of factors")
    ax.legend(fontsize=8)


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

    t, demos = make_synergy_demos(np.random.default_rng(0))
    train, test = demos[:-1], demos[-1]
    t_all, q_all, gmm, mfas = fit_models(t, train)
    t_test = t[:, None]
    bics = {d: m.bic(t_all, q_all) for d, m in mfas.items()}
    best_d = min(bics, key=bics.get)
    mfa = mfas[best_d]
    print(
        f"data: {len(train)} training demos x {N_STEPS} steps, [t, q] "
        f"{t_all.shape[0]} x {1 + N_JOINTS}; one held-out demo"
    )
    print(
        f"full GMM K={N_COMPONENTS}: held-out log-lik "
        f"{gmm.score(t_test, test):.1f} / sample, BIC {gmm.bic(t_all, q_all):.0f}"
    )
    for d, m in mfas.items():
        print(
            f"MFA K={N_COMPONENTS} d={d}: held-out log-lik "
            f"{m.score(t_test, test):7.1f} / sample (training "
            f"{m.score(t_all, q_all):5.1f}), BIC {bics[d]:8.0f}, "
            f"{m.n_iter_} EM iterations, converged={m.converged_}"
        )
    print(f"BIC picks d={best_d} (the data have {N_SYNERGIES} synergies)")

    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    models = {"full GMM": gmm, f"MFA d={best_d}": mfa}
    plot_joint(axes[0, 0], t, train, test, models, joint=0)
    plot_joint(axes[0, 1], t, train, test, models, joint=1)
    plot_spectra(axes[1, 0], gmm, mfa, best_d)
    plot_scores(axes[1, 1], gmm, mfas, t_test, test, best_d, t_all, q_all)
    fig.suptitle(
        f"{N_JOINTS}-joint demonstrations, {t_all.shape[0]} samples: "
        f"MFA vs full GMM (K={N_COMPONENTS})\nthe per-joint GMR means nearly "
        "coincide; the models differ in how the joints covary (bottom)"
    )
    fig.tight_layout()
    path = args.out / "mfa_high_dim.png"
    fig.savefig(path, dpi=110)
    print(f"saved {path}")


if __name__ == "__main__":
    main()
