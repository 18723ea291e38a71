"""
Learning while executing, more data than memory, EM on Dask blocks
==================================================================

Report §2 names online EM for "applications requiring to learn the task while
executing it". Three ways of fitting without holding everything in one fit:

(a) A robot receives demonstrations of a task-parameterized skill one at a time:
    ``TPGMM.partial_fit`` updates the model with each (stepwise EM on the
    sufficient statistics), against refitting a batch TPGMM on all demonstrations
    so far. The curves are the median reproduction error in 10 new situations.
(b) A stream of 60,000 samples read chunk by chunk from a memory-mapped file
    (``np.load(..., mmap_mode="r")``): the held-out log-likelihood after each
    ``GMM.partial_fit`` against batch EM with ``n_init=3`` on everything.
(c) ``skpbd.distributed.fit`` on a Dask array of 10 blocks (threaded scheduler;
    a ``dask.distributed.Client`` would run the same graph on a cluster): the
    lower bound per iteration against the in-memory fit from the same start.

Every panel prints the number its claim rests on.

Run ``python examples/plot_online_and_distributed.py [--out DIR]``; the PNG goes
to DIR (default ``examples/output/``).
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path

import dask.array as da
import matplotlib.pyplot as plt
import numpy as np
from sklearn.exceptions import ConvergenceWarning

from skpbd import GMM, TPGMM
from skpbd.datasets import make_tp_demonstrations
from skpbd.distributed import fit as distributed_fit
from skpbd.frames import project

# sphinx-gallery runs the script from its folder without __file__.
HERE = Path(globals().get("__file__", "plot.py")).resolve().parent


def demonstrations_one_at_a_time(ax):
    data = make_tp_demonstrations(n_demos=8, n_steps=100, random_state=0)
    local = project(data.y, data.frames)
    t = data.X[:100]
    situations = data.task.sample_frames(10, random_state=1)

    def error(model):
        return np.median(
            [
                np.linalg.norm(
                    model.predict(t, frames) - data.task.trajectory(t[:, 0], frames),
                    axis=1,
                ).mean()
                for frames in situations
            ]
        )

    online = TPGMM(5, random_state=0)
    curves = {"partial_fit, one demo per call": [], "batch fit on demos so far": []}
    for n in range(8):
        rows = slice(100 * n, 100 * (n + 1))
        online.partial_fit(data.X[rows], local[rows])
        batch = TPGMM(5, random_state=0).fit(data.X[: rows.stop], local[: rows.stop])
        curves["partial_fit, one demo per call"].append(error(online))
        curves["batch fit on demos so far"].append(error(batch))
    for (label, values), style in zip(curves.items(), ("o-", "s--"), strict=True):
        ax.plot(range(1, 9), values, style, label=label)
    ratio = (
        curves["partial_fit, one demo per call"][-1]
        / curves["batch fit on demos so far"][-1]
    )
    ax.set(
        xlabel="demonstrations seen",
        ylabel="median reproduction error (10 new situations)",
        title="(a) learning while executing (TPGMM)",
    )
    ax.legend()
    ax.text(
        0.98,
        0.6,
        f"after 8 demos: online / batch = {ratio:.2f}",
        transform=ax.transAxes,
        ha="right",
    )
    return ratio


def stream_from_disk(ax, folder: Path):
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 1.0], [0.0, 5.0, -2.0]])

    def draw(n):
        return centres[rng.integers(0, 3, n)] + rng.normal(size=(n, 3))

    path = folder / "stream.npy"
    np.save(path, draw(60_000))
    held_out = draw(10_000)
    stream = np.load(path, mmap_mode="r")
    batch = GMM(3, n_init=3, random_state=0).fit(np.asarray(stream))
    online, curve = GMM(3, random_state=0), []
    for start in range(0, len(stream), 1000):
        online.partial_fit(np.asarray(stream[start : start + 1000]))
        curve.append(online.score(held_out))
    ax.plot(np.arange(1, len(curve) + 1), curve, label="partial_fit, chunks of 1,000")
    ax.axhline(batch.score(held_out), color="k", ls="--", label="batch EM, n_init=3")
    gap = batch.score(held_out) - curve[-1]
    ax.set(
        xlabel="chunks read from the memory-mapped file",
        ylabel="held-out log-likelihood per sample",
        title="(b) more data than memory (GMM)",
        ylim=(min(curve) - 0.01, max(max(curve), batch.score(held_out)) + 0.005),
    )
    ax.legend(loc="lower right")
    ax.text(
        0.98,
        0.35,
        f"final gap {gap:.1e} nats/sample",
        transform=ax.transAxes,
        ha="right",
    )
    return gap


def em_on_blocks(ax):
    rng = np.random.default_rng(1)
    centres = np.array([[-3.0, 0.0], [3.0, 0.0], [0.0, 5.0]])
    X = centres[rng.integers(0, 3, 20_000)] + rng.normal(size=(20_000, 2))
    blocks = da.from_array(X, chunks=(2000, 2))
    est = GMM(3, random_state=0, tol=1e-8)
    dist = distributed_fit(est, blocks, init_size=2000)
    # The in-memory fit from the same start: the same sampled initialization, then
    # EM on everything from there.
    sample = np.sort(np.random.RandomState(0).choice(len(X), 2000, replace=False))
    ref = GMM(3, random_state=0, max_iter=0).fit(X[sample])
    ref.set_params(warm_start=True, max_iter=100, tol=1e-8).fit(X)
    ax.plot(ref.lower_bounds_, "k-", lw=3, alpha=0.4, label="in memory")
    ax.plot(dist.lower_bounds_, "o", ms=4, label="Dask, 10 blocks")
    diff = np.abs(dist.means_ - ref.means_).max() / np.abs(ref.means_).max()
    ax.set(
        xlabel="EM iteration",
        ylabel="lower bound (mean log-likelihood)",
        title="(c) EM on Dask blocks",
    )
    ax.legend(loc="lower right")
    ax.text(
        0.98,
        0.35,
        f"max relative difference of the means {diff:.1e}",
        transform=ax.transAxes,
        ha="right",
    )
    return diff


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
    warnings.simplefilter("ignore", ConvergenceWarning)
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    ratio = demonstrations_one_at_a_time(axes[0])
    with tempfile.TemporaryDirectory() as tmp:
        gap = stream_from_disk(axes[1], Path(tmp))
    diff = em_on_blocks(axes[2])
    fig.tight_layout()
    path = args.out / "online_and_distributed.png"
    fig.savefig(path, dpi=100)
    print(f"(a) online / batch reproduction error after 8 demos: {ratio:.3f}")
    print(f"(b) held-out gap to batch EM: {gap:.2e} nats/sample")
    print(f"(c) distributed vs in-memory means: {diff:.1e} relative")
    print(f"saved {path}")


if __name__ == "__main__":
    main()
