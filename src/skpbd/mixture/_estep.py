"""The blocked E-step of Gaussian mixtures, shared by GMM and TPGMM.

Per-component log-densities come from the Cholesky factors of the precisions:
with ``U_kj U_kj^T = Lambda_kj`` the squared norm of ``[U_kj^T, -U_kj^T (mu_kj -
c_j)] [z_j - c_j; 1]`` is the Mahalanobis distance of eq. 2.0.3 (no expanded
quadratic form, so no cancellation), one matrix product per frame and block of
samples on the centred data of :class:`~skpbd.mixture._stats.FrameData`. A
TPGMM sums the distances of its frames (the product of eq. 6.0.1); a GMM is its
one-frame case. The sample axis is last: each block is (K, block), small enough
to stay in cache while it is normalized (log-sum-exp over the components), and
the peak memory stays O(N K).
"""

from __future__ import annotations

import threading

import numpy as np

from .. import _gauss
from .._numeric import BLOCK_ELEMENTS, exp_normalize_columns
from .._parallel import map_blocks, runs_serially
from ._stats import FrameData

__all__ = ["BlockedLogProb", "e_step", "log_likelihood", "weighted_log_prob"]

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
        p, d, n = data.n_frames, data.dim, data.n_samples
        k = len(weights)
        u = precisions_cholesky.reshape(k, p, d, d)
        centre = means.reshape(k, p, d) - data.shift
        # Rows U_kj^T / sqrt(2), in frame j's block of columns, and -U_kj^T (mu_kj
        # - c_j) / sqrt(2) in that frame's column of ones, so that the squares of
        # the rows of one component sum to half its Mahalanobis distance summed
        # over the frames. One (K P Dj, P (Dj + 1)) matrix, zero off the frame
        # blocks: a single GEMM per block of samples (for P = 1, GMM's product).
        u_t = np.swapaxes(u, -1, -2)
        offset = -np.einsum("kpd,kpde->kpe", centre, u)  # -U^T (mu - c)
        if p == 1:
            u_aug = np.empty((k, d, d + 1))
            u_aug[..., :d] = u_t[:, 0]
            u_aug[..., d] = offset[:, 0]
        else:
            u_aug = np.zeros((k, p, d, p, d + 1))
            for j in range(p):  # frames, not samples
                u_aug[:, j, :, j, :d] = u_t[:, j]
                u_aug[:, j, :, j, d] = offset[:, j]
        u_aug *= _SQRT_HALF
        self._u_aug = u_aug.reshape(k * p * d, p * (d + 1))
        self._z_aug = data.augmented.reshape(p * (d + 1), n)
        log_det_prec = 2.0 * np.log(np.diagonal(u, axis1=-2, axis2=-1)).sum(axis=(1, 2))
        # Zero weights (weights_init may hold them) give -708 instead of -inf: the
        # same responsibilities, as the normalization clips at EXP_FLOOR anyway.
        log_w = np.log(np.maximum(weights, _TINY))
        self._const = (log_w + 0.5 * (log_det_prec - p * d * _gauss.LOG_2PI))[:, None]
        self._data = data
        self.n_components = k
        self._rows = k * p * d
        self.step = max(256, BLOCK_ELEMENTS // self._rows)

    def into(self, cols: slice, out: np.ndarray, scratch: np.ndarray | None) -> None:
        """Write the (K, block) log-probabilities of the samples ``cols`` to ``out``.

        ``scratch`` is a (K P Dj, >= block) work array, or None for a fresh one
        (threads each need their own).
        """
        z_block = self._z_aug[:, cols]
        if scratch is not None:
            scratch = scratch[:, : z_block.shape[1]]
        proj = np.matmul(self._u_aug, z_block, out=scratch)
        np.square(proj, out=proj)
        np.add.reduce(
            proj.reshape(self.n_components, -1, z_block.shape[1]), axis=1, out=out
        )
        np.subtract(self._const, out, out=out)

    def run(self, fn, out: np.ndarray, threads: int) -> None:
        """``into`` every block of ``out`` (K, N), then ``fn(cols, block)``."""
        n = self._data.n_samples
        shape = (self._rows, min(self.step, n))
        if runs_serially(n, self.step, threads):
            shared = self._data.work("projection", shape)
            buffers = None
        else:
            # One projection buffer per thread, kept across its blocks: a fresh
            # 1 MiB array per block costs page faults on this kind of VM.
            buffers = threading.local()

        def one(cols):
            if buffers is None:
                scratch = shared
            else:
                scratch = getattr(buffers, "projection", None)
                if scratch is None:
                    scratch = buffers.projection = np.empty(shape)
            block = out[:, cols]
            self.into(cols, block, scratch)
            fn(cols, block)

        map_blocks(one, n, self.step, threads)


def weighted_log_prob(data: FrameData, *params: np.ndarray, threads: int = 1):
    """``log pi_k + log p(z | k)`` (eq. 2.0.5, 6.0.1), (N, K).

    ``params`` are ``(weights, means, precisions_cholesky)`` of
    :class:`BlockedLogProb`. A Fortran-ordered view of a fresh (K, N) array, so
    that reductions over components run along contiguous memory.
    """
    blocks = BlockedLogProb(data, *params)
    out = np.empty((blocks.n_components, data.n_samples))
    blocks.run(lambda cols, block: None, out, threads)
    return out.T


def log_likelihood(data: FrameData, *params: np.ndarray, threads: int = 1):
    """``log p(z)`` per sample (eq. 2.0.2), (N,), normalized block by block."""
    blocks = BlockedLogProb(data, *params)
    out = np.empty(data.n_samples)
    work = data.work("responsibilities", (blocks.n_components, data.n_samples))

    def normalize(cols, block):
        total, peak = exp_normalize_columns(block)
        out[cols] = np.log(total) + peak

    blocks.run(normalize, work, threads)
    return out


def e_step(
    data: FrameData, *params: np.ndarray, threads: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Log-normalizer (N,) and responsibilities (N, K) (eq. 2.0.5), blocked.

    ``params`` are ``(weights, means, precisions_cholesky)``. The
    responsibilities are the transposed view of a (K, N) work array of
    ``data``, kept between EM iterations (fresh pages cost more than the
    normalization): valid until the next E-step on the same data. ``threads``
    blocks run at once (:func:`skpbd._parallel.map_blocks`); the result does not
    depend on it.
    """
    blocks = BlockedLogProb(data, *params)
    log_norm = np.empty(data.n_samples)
    resp = data.work("responsibilities", (blocks.n_components, data.n_samples))

    def normalize(cols, block):
        total, peak = exp_normalize_columns(block)
        log_norm[cols] = np.log(total) + peak
        block /= total

    blocks.run(normalize, resp, threads)
    return log_norm, resp.T
