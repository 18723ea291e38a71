"""WrappedGMM: the lattice as an axis of the batched computation vs a Python loop.

Data: D = 3 with 2 periodic columns (period 2 pi) and one non-periodic column,
K = 5 components, N = 200 / 2,000 / 20,000 samples; lattices of
M = 9 (``n_tiles=1``) and M = 25 (``n_tiles=2``) offsets. Printed, with medians
over interleaved repeats (see ``_timing.py``) and ratios to the loop:

1. E-step, the (N, M, K) weighted log-likelihoods of eq. 2.3.3-2.3.5:
   ``skpbd.mixture._wrapped_density.wrapped_log_prob`` (one whitening of the
   nearest-image deviations, the lattice in one matrix product per component)
   against a loop over the M offsets, each offset batched over samples and
   components through ``skpbd._gauss.log_pdf_from_inv_cholesky``; also against
   the straightforward broadcast of an (K, N, M, D) array of images, the
   vectorization one writes first. Then the sample blocking of
   ``wrapped_log_prob`` (blocks of ``BLOCK_ELEMENTS`` elements of the
   (K, rows, M) temporaries) against one block, for N = 100,000.
2. M-step, eq. 2.3.6-2.3.8: ``m_step`` (responsibility sums and matrix
   products, no array of images) against a loop over the offsets that
   accumulates the weighted moments of each offset's images.
3. Context: one EM iteration of ``WrappedGMM`` (E + M through the engine hooks)
   against one of ``GMM`` on the same data, and one-row ``predict`` latency.

Every candidate is checked against its baseline before timing.
Run from the repository root: ``python benchmarks/bench_wrapped.py [--repeat R]``.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from _timing import blas_line, interleaved, median, spread
from sklearn.exceptions import ConvergenceWarning

from skpbd import _gauss
from skpbd.mixture import GMM, WrappedGMM
from skpbd.mixture import _wrapped_density as _wrapped
from skpbd.mixture._wrapped_density import (
    lattice,
    m_step,
    wrap,
    wrap_signed,
    wrapped_log_prob,
)

TWO_PI = 2.0 * np.pi
PERIOD = np.array([TWO_PI, TWO_PI, 0.0])
N_COMPONENTS = 5


def make_problem(n: int, n_tiles: int, seed: int = 0):
    """Data, a random mixture with its Cholesky terms, the lattice, responsibilities."""
    rng = np.random.default_rng(seed)
    k, d = N_COMPONENTS, len(PERIOD)
    centres = np.c_[rng.uniform(0, TWO_PI, (k, 2)), rng.normal(size=k)]
    labels = rng.integers(k, size=n)
    data = wrap(centres[labels] + 0.6 * rng.normal(size=(n, d)), PERIOD)
    a = rng.normal(size=(k, d, d))
    covs = 0.1 * a @ np.swapaxes(a, 1, 2) + 0.3 * np.eye(d)
    chol = _gauss.cholesky(covs)
    inv_chol = _gauss.inv_cholesky(chol)
    log_det = _gauss.log_det_from_cholesky(chol)
    weights = np.full(k, 1.0 / k)
    offsets = lattice(PERIOD, n_tiles)
    wlp = wrapped_log_prob(data, weights, centres, inv_chol, log_det, PERIOD, offsets)
    flat = wlp.reshape(n, -1)
    resp = np.exp(flat - flat.max(1, keepdims=True))
    resp = (resp / resp.sum(1, keepdims=True)).reshape(wlp.shape)
    return data, weights, centres, inv_chol, log_det, offsets, resp


def e_step_loop(data, weights, means, inv_chol, log_det, offsets):
    """Baseline: one batched (K, N) log-density per lattice offset."""
    n, (k, d), m = len(data), means.shape, len(offsets)
    diff = wrap_signed(data[None] - means[:, None], PERIOD)  # (K, N, D)
    out = np.empty((n, m, k))
    zero = np.zeros((k, d))
    for j in range(m):
        out[:, j, :] = _gauss.log_pdf_from_inv_cholesky(
            diff - offsets[j], zero, inv_chol, log_det
        ).T
    return out + np.log(weights)


def e_step_broadcast(data, weights, means, inv_chol, log_det, offsets):
    """First-draft vectorization: an explicit (K, N, M, D) array of images."""
    n, (k, d), m = len(data), means.shape, len(offsets)
    diff = wrap_signed(data[None] - means[:, None], PERIOD)
    images = (diff[:, :, None, :] - offsets).reshape(k, n * m, d)
    log_pdf = _gauss.log_pdf_from_inv_cholesky(
        images, np.zeros((k, d)), inv_chol, log_det
    )
    return np.moveaxis(log_pdf.reshape(k, n, m), 0, -1) + np.log(weights)


def m_step_loop(data, resp, ref, offsets, reg_covar=1e-6):
    """Baseline: weighted moments accumulated offset by offset (two passes)."""
    k, d = ref.shape
    centre = np.where(PERIOD > 0, ref, 0.0)
    base = wrap_signed(data[None] - centre[:, None], PERIOD) + centre[:, None]
    nk = resp.sum(axis=(0, 1)) + 10 * np.finfo(float).eps
    first = np.zeros((k, d))
    for j in range(len(offsets)):
        first += np.einsum("nk,knd->kd", resp[:, j, :], base - offsets[j])
    means = first / nk[:, None]
    scatter = np.zeros((k, d, d))
    for j in range(len(offsets)):
        dev = base - offsets[j] - means[:, None]
        scatter += np.swapaxes(dev * resp[:, j, :].T[:, :, None], 1, 2) @ dev
    cov = _gauss.tikhonov(scatter / nk[:, None, None], reg_covar)
    return nk / nk.sum(), wrap(means, PERIOD), cov


def bench_e_step(repeat: int) -> None:
    print("\n1. E-step, (N, M, K) weighted log-likelihoods (D=3, 2 periodic, K=5)")
    header = f"{'N':>6} {'M':>3}  {'loop over M':>24}  {'broadcast':>24}  {'skpbd':>24}"
    print(header + "  loop/skpbd  broadcast/skpbd")
    for n in (200, 2000, 20000):
        for n_tiles in (1, 2):
            data, w, mu, inv_chol, log_det, offsets, _ = make_problem(n, n_tiles)
            args = (data, w, mu, inv_chol, log_det, offsets)
            ref = e_step_loop(*args)
            for fn in (
                e_step_broadcast,
                lambda *a: wrapped_log_prob(*a[:5], PERIOD, a[5]),
            ):
                np.testing.assert_allclose(fn(*args), ref, rtol=1e-10, atol=1e-9)
            number = max(1, 20000 // n)
            t = interleaved(
                {
                    "loop": lambda a=args: e_step_loop(*a),
                    "broadcast": lambda a=args: e_step_broadcast(*a),
                    "skpbd": lambda a=args: wrapped_log_prob(*a[:5], PERIOD, a[5]),
                },
                repeat=repeat,
                number=number,
            )
            skpbd = median(t["skpbd"])
            loop, broadcast = median(t["loop"]) / skpbd, median(t["broadcast"]) / skpbd
            print(
                f"{n:>6} {len(offsets):>3}  {spread(t['loop']):>24}  "
                f"{spread(t['broadcast']):>24}  {spread(t['skpbd']):>24}  "
                f"{loop:>10.2f}  {broadcast:>15.2f}"
            )


def bench_blocking(repeat: int) -> None:
    n = 100_000
    print(f"\n   blocking, N={n}, M=9: blocks of {_wrapped.BLOCK_ELEMENTS} elements")
    data, w, mu, inv_chol, log_det, offsets, _ = make_problem(n, 1)
    args = (data, w, mu, inv_chol, log_det, PERIOD, offsets)
    default = _wrapped.BLOCK_ELEMENTS

    def one_block():
        _wrapped.BLOCK_ELEMENTS = 2**62
        try:
            return wrapped_log_prob(*args)
        finally:
            _wrapped.BLOCK_ELEMENTS = default

    np.testing.assert_array_equal(one_block(), wrapped_log_prob(*args))
    t = interleaved(
        {"one": one_block, "blocks": lambda: wrapped_log_prob(*args)}, repeat=repeat
    )
    ratio = median(t["one"]) / median(t["blocks"])
    print(
        f"   one block {spread(t['one'])}, blocks {spread(t['blocks'])}, "
        f"one/blocks {ratio:.2f}"
    )


def bench_m_step(repeat: int) -> None:
    print("\n2. M-step, eq. 2.3.6-2.3.8 (D=3, 2 periodic, K=5)")
    print(f"{'N':>6} {'M':>3}  {'loop over M':>24}  {'skpbd':>24}  loop/skpbd")
    for n in (200, 2000, 20000):
        for n_tiles in (1, 2):
            data, _, mu, _, _, offsets, resp = make_problem(n, n_tiles)
            got = m_step(data, resp, mu, PERIOD, offsets, 1e-6)
            for a, b in zip(got, m_step_loop(data, resp, mu, offsets), strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
            number = max(1, 20000 // n)
            t = interleaved(
                {
                    "loop": lambda a=(data, resp, mu, offsets): m_step_loop(*a),
                    "skpbd": lambda a=(data, resp, mu, PERIOD, offsets): m_step(
                        *a, 1e-6
                    ),
                },
                repeat=repeat,
                number=number,
            )
            ratio = median(t["loop"]) / median(t["skpbd"])
            print(
                f"{n:>6} {len(offsets):>3}  {spread(t['loop']):>24}  "
                f"{spread(t['skpbd']):>24}  {ratio:>10.2f}"
            )


def bench_context(repeat: int) -> None:
    print("\n3. Context: one EM iteration (E + M via the hooks) and one-row predict")
    rng = np.random.default_rng(1)
    n = 2000
    data = make_problem(n, 1)[0]
    wrapped = WrappedGMM(N_COMPONENTS, period=list(PERIOD), max_iter=5, random_state=0)
    plain = GMM(N_COMPONENTS, max_iter=5, random_state=0)
    with warnings.catch_warnings():  # five iterations on purpose
        warnings.simplefilter("ignore", ConvergenceWarning)
        wrapped.fit(data)
        plain.fit(data)

    def iteration(model, z):
        _, resp = model._e_step(z)
        model._m_step(z, resp)

    zw, zp = wrapped._em_data(data), plain._em_data(data)
    t = interleaved(
        {
            "wrapped": lambda: iteration(wrapped, zw),
            "gmm": lambda: iteration(plain, zp),
        },
        repeat=repeat,
        number=5,
    )
    ratio = median(t["wrapped"]) / median(t["gmm"])
    print(
        f"N={n}, K={N_COMPONENTS}, M=9: WrappedGMM {spread(t['wrapped'])}, "
        f"GMM {spread(t['gmm'])}, WrappedGMM/GMM {ratio:.2f}"
    )
    phase = rng.uniform(0, TWO_PI, 500)[:, None]
    y = np.c_[np.sin(phase[:, 0]), np.cos(2 * phase[:, 0])]
    wrapped = WrappedGMM(8, period=[TWO_PI, None, None], random_state=0).fit(phase, y)
    angles = WrappedGMM(8, period=TWO_PI, random_state=0).fit(phase, np.mod(y, TWO_PI))
    plain = GMM(8, random_state=0).fit(phase, y)
    x = np.array([[1.0]])
    t = interleaved(
        {
            "wrapped": lambda: wrapped.predict(x, return_cov=True),
            "angles": lambda: angles.predict(x, return_cov=True),
            "gmm": lambda: plain.predict(x, return_cov=True),
        },
        repeat=repeat,
        number=500,
    )
    print(
        "one-row predict(return_cov=True), K=8, M=3: "
        f"periodic input {spread(t['wrapped'], 1e6, 'us')}, "
        f"periodic input and outputs {spread(t['angles'], 1e6, 'us')}, "
        f"GMM {spread(t['gmm'], 1e6, 'us')}"
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args(argv)
    print(blas_line())
    bench_e_step(args.repeat)
    bench_blocking(args.repeat)
    bench_m_step(args.repeat)
    bench_context(args.repeat)


if __name__ == "__main__":
    main()
