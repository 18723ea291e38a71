"""The blocked E-step of Gaussian mixtures, shared by GMM and TPGMM.

Per-component log-densities come from the Cholesky factors of the precisions:
with ``U_kj U_kj^T = Lambda_kj`` the squared norm of ``[U_kj^T, -U_kj^T (mu_kj -
c_j)] [z_j - c_j; 1]`` is the Mahalanobis distance of eq. 2.0.3 (no expanded
quadratic form, so no cancellation), one matrix product per frame and block of
samples on the centred data of :class:`~skpbd.mixture._stats.FrameData`. A
TPGMM sums the distances of its frames (the product of eq. 6.0.1); a GMM is its
one-frame case. The sample axis is last: each block is (K, block), small enough
to stay in cache while it is normalized (log-sum-exp over the components), and
the peak memory stays O(N K). In EM, :func:`e_step_stats` also takes the
M-step's sums of each block while its responsibilities are in cache, so that one
iteration is one threaded pass over the data.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _gauss
from .._numeric import BLOCK_ELEMENTS, exp_normalize_columns
from .._parallel import map_blocks, thread_buffer
from ._stats import FrameData, MomentStats, from_sums, moment_sums

__all__ = [
    "BlockedLogProb",
    "e_step",
    "e_step_stats",
    "log_likelihood",
    "weighted_log_prob",
]

_SQRT_HALF = float(np.sqrt(0.5))
_TINY = float(np.finfo(float).tiny)


class BlockedLogProb:
    """``log pi_k + sum_j log N(z_j | mu_kj, Sigma_kj)`` block by block.

    Parameters
    ----------
    data : FrameData
        ``P`` frames of ``Dj`` columns.
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, P, Dj) (or (K, Dj) for one frame)
    precisions_cholesky : ndarray of shape (K, P, Dj, Dj) (or (K, Dj, Dj))
        ``U`` with ``U U^T`` the precision.

    Attributes
    ----------
    step : int
        Samples per block (cache-sized; independent of the thread count).
    """

    def __init__(
        self,
        data: FrameData,
        weights: np.ndarray,
        means: np.ndarray,
        precisions_cholesky: np.ndarray,
    ):
        p, d = data.n_frames, data.dim
        k = len(weights)
        u = precisions_cholesky.reshape(k, p, d, d)
        centre = means.reshape(k, p, d) - data.shift
        # Per frame j, rows (e, k): U_kj^T[e] / sqrt(2) in the columns of z_j - c_j
        # and -(U_kj^T (mu_kj - c_j))[e] / sqrt(2) in the column of ones, so that
        # the squares of the rows of component k, over every frame and e, sum to
        # half its Mahalanobis distance summed over the frames. One (Dj K, Dj + 1)
        # matrix per frame: a batch of P GEMMs per block of samples (for P = 1,
        # GMM's product), and the sum over frames and e runs over the leading
        # axis of the product, along contiguous rows.
        u_aug = np.empty((p, d, k, d + 1))
        np.multiply(np.transpose(u, (1, 3, 0, 2)), _SQRT_HALF, out=u_aug[..., :d])
        # [j, e, k, a] = U_kj[a, e] / sqrt(2); the last column -(mu-c)^T U / sqrt(2)
        offset = np.matmul(centre[:, :, None, :], u)[:, :, 0, :]  # (K, P, Dj)
        np.multiply(np.transpose(offset, (1, 2, 0)), -_SQRT_HALF, out=u_aug[..., d])
        self._u_aug = u_aug.reshape(p, d * k, d + 1)
        self._z_aug = data.augmented
        diag = u.reshape(k, p, d * d)[..., :: d + 1]
        log_det_prec = 2.0 * np.add.reduce(np.log(diag).reshape(k, p * d), axis=1)
        # Zero weights (weights_init may hold them) give -708 instead of -inf: the
        # same responsibilities, as the normalization clips at EXP_FLOOR anyway.
        log_w = np.log(np.maximum(weights, _TINY))
        self._const = (log_w + 0.5 * (log_det_prec - p * d * _gauss.LOG_2PI))[:, None]
        self._data = data
        self.n_components = k
        self._rows = k * p * d
        self._shape = (p, d * k)
        self.step = max(256, BLOCK_ELEMENTS // self._rows)

    def into(self, cols: slice, out: np.ndarray, scratch: np.ndarray | None) -> None:
        """Write the (K, block) log-probabilities of the samples ``cols`` to ``out``.

        ``scratch`` is a (P, Dj K, >= block) work array, or None for a fresh one
        (threads each need their own).
        """
        z_block = self._z_aug[:, :, cols]
        width = z_block.shape[2]
        if scratch is not None:
            scratch = scratch[:, :, :width]
        proj = np.matmul(self._u_aug, z_block, out=scratch)
        # Sum of the squares over frames and dimensions, row after row.
        rows = proj.reshape(-1, self.n_components, width)
        np.einsum("rkn,rkn->kn", rows, rows, out=out)
        np.subtract(self._const, out, out=out)

    def run(self, fn, out: np.ndarray | None, n_jobs) -> None:
        """``into`` every block, then ``fn(cols, block)``, on ``n_jobs`` threads
        (:func:`skpbd._parallel.map_blocks`). ``block`` is ``out[:, cols]`` of
        ``out`` (K, N), or with ``out=None`` a (K, block) buffer of its thread
        (scoring keeps no (K, N) array: its memory stays O(K block)).
        """
        n = self._data.n_samples
        shape = (*self._shape, min(self.step, n))
        k = self.n_components

        def one(cols):
            if out is None:
                block = _scratch("block", (k, cols.stop - cols.start))
            else:
                block = out[:, cols]
            self.into(cols, block, _scratch("projection", shape))
            fn(cols, block)

        map_blocks(one, n, self.step, n_jobs)


def _scratch(name: str, shape: tuple[int, ...]) -> np.ndarray:
    """A work array of ``shape`` kept by the calling thread between blocks and
    EM iterations (:func:`skpbd._parallel.thread_buffer`), up to ``2 *
    BLOCK_ELEMENTS`` elements."""
    flat = thread_buffer(f"estep.{name}", math.prod(shape), high=2 * BLOCK_ELEMENTS)
    return flat.reshape(shape)


def weighted_log_prob(data: FrameData, *params: np.ndarray, n_jobs=1):
    """``log pi_k + log p(z | k)`` (eq. 2.0.5, 6.0.1), (N, K).

    ``params`` are ``(weights, means, precisions_cholesky)`` of
    :class:`BlockedLogProb`. A Fortran-ordered view of a fresh (K, N) array, so
    that reductions over components run along contiguous memory.
    """
    blocks = BlockedLogProb(data, *params)
    out = np.empty((blocks.n_components, data.n_samples))
    blocks.run(lambda cols, block: None, out, n_jobs)
    return out.T


def log_likelihood(data: FrameData, *params: np.ndarray, n_jobs=1):
    """``log p(z)`` per sample (eq. 2.0.2), (N,), normalized block by block."""
    blocks = BlockedLogProb(data, *params)
    out = np.empty(data.n_samples)

    def normalize(cols, block):
        total, peak = exp_normalize_columns(block)
        out[cols] = np.log(total) + peak

    blocks.run(normalize, None, n_jobs)  # only the log-normalizer is kept
    return out


def e_step(
    data: FrameData, *params: np.ndarray, n_jobs=1
) -> tuple[np.ndarray, np.ndarray]:
    """Log-normalizer (N,) and responsibilities (N, K) (eq. 2.0.5), blocked.

    ``params`` are ``(weights, means, precisions_cholesky)``. The
    responsibilities are the transposed view of a (K, N) work array of
    ``data``, kept between EM iterations (fresh pages cost more than the
    normalization): valid until the next E-step on the same data. ``n_jobs``
    blocks run at once (:func:`skpbd._parallel.map_blocks`); the result does not
    depend on it.
    """
    blocks = BlockedLogProb(data, *params)
    log_norm = np.empty(data.n_samples)
    resp = data.work("responsibilities", (blocks.n_components, data.n_samples))

    def normalize(cols, block):
        total, peak = exp_normalize_columns(block)
        block /= total
        log_norm[cols] = np.log(total) + peak

    blocks.run(normalize, resp, n_jobs)
    return log_norm, resp.T


def e_step_stats(
    data: FrameData, *params: np.ndarray, n_jobs=1, diagonal: bool = False
) -> tuple[float, MomentStats]:
    """One EM pass over the data: the E-step and the statistic the M-step needs.

    Each block of samples is normalized (eq. 2.0.5) and, while its
    responsibilities are in cache, multiplied into its sums
    (:func:`~skpbd.mixture._stats.moment_sums`): the whole iteration runs on
    ``n_jobs`` cores and reads the data once. The blocks' sums are added in
    block order, so the result does not depend on the thread count.

    Parameters
    ----------
    data : FrameData
    *params : ndarray
        ``(weights, means, precisions_cholesky)`` of :class:`BlockedLogProb`.
    n_jobs : int or None, default=1
        Threads (:func:`skpbd._parallel.n_threads`).
    diagonal : bool, default=False
        Variances only (:func:`~skpbd.mixture._stats.accumulate`).

    Returns
    -------
    mean_log_likelihood : float
        ``mean_n log p(z_n)`` (eq. 2.0.2), the E-step's bound.
    stats : MomentStats
        As ``accumulate(data, resp, diagonal)`` of the responsibilities (which
        are left in ``data``'s work array, as :func:`e_step` leaves them).
    """
    features = data.moment_features(diagonal)  # built here, not in the threads
    blocks = BlockedLogProb(data, *params)
    k, n, step = blocks.n_components, data.n_samples, blocks.step
    resp = data.work("responsibilities", (k, n))
    sums = np.empty((-(-n // step), k, features.shape[0]))
    counts = np.empty((len(sums), k))
    log_sums = np.empty(len(sums))

    def normalize(cols, block):
        i = cols.start // step
        total, peak = exp_normalize_columns(block)
        block /= total
        total = np.log(total, out=total)
        log_sums[i] = np.add.reduce(total) + np.add.reduce(peak)
        moment_sums(data, block, cols, diagonal, out=sums[i])
        np.add.reduce(block, axis=1, out=counts[i])

    blocks.run(normalize, resp, n_jobs)
    stats = from_sums(data, _total(sums), _total(counts), resp, diagonal)
    return float(_total(log_sums)) / n, stats


def _total(parts: np.ndarray) -> np.ndarray:
    """The sum of the blocks' parts (first axis), in block order."""
    return parts[0] if len(parts) == 1 else np.add.reduce(parts, axis=0)
