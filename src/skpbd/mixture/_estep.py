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

import numpy as np

from .. import _gauss
from .._numeric import BLOCK_ELEMENTS, exp_normalize_columns
from .._parallel import map_blocks
from ._stats import FrameData

__all__ = ["BlockedLogProb", "e_step", "log_likelihood", "weighted_log_prob"]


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
        # Rows U^T / sqrt(2) and a last column -U^T (mu - c) / sqrt(2), per frame,
        # so that the squares sum to half the Mahalanobis distances.
        u_aug = np.empty((p, k, d, d + 1))
        u_aug[..., :d] = np.swapaxes(u, -1, -2).transpose(1, 0, 2, 3)
        u_aug[..., d] = -np.einsum("kpd,kpde->pke", centre, u)
        u_aug *= np.sqrt(0.5)
        self._u_aug = u_aug.reshape(p, k * d, d + 1)
        log_det_prec = 2.0 * np.log(np.abs(np.diagonal(u, axis1=-2, axis2=-1))).sum(
            axis=(1, 2)
        )
        with np.errstate(divide="ignore"):
            log_w = np.log(weights)
        self._const = (log_w + 0.5 * (log_det_prec - p * d * _gauss.LOG_2PI))[:, None]
        self._data = data
        self.n_components = k
        self.step = max(256, BLOCK_ELEMENTS // (k * p * d))

    def __call__(self, cols: slice) -> np.ndarray:
        """The (K, block) log-probabilities of the samples ``cols`` (a fresh array)."""
        data = self._data
        p, d = data.n_frames, data.dim
        aug = data.augmented
        if p == 1:
            proj = self._u_aug[0] @ aug[0, :, cols]
        else:
            proj = np.matmul(self._u_aug, aug[:, :, cols])
        np.square(proj, out=proj)
        half_maha = np.add.reduce(proj.reshape(p, self.n_components, d, -1), axis=2)
        half_maha = half_maha[0] if p == 1 else np.add.reduce(half_maha, axis=0)
        return np.subtract(self._const, half_maha, out=half_maha)


def weighted_log_prob(data: FrameData, *params: np.ndarray, threads: int = 1):
    """``log pi_k + log p(z | k)`` (eq. 2.0.5, 6.0.1), (N, K).

    ``params`` are those of :class:`BlockedLogProb`. A Fortran-ordered view of
    (K, N) blocks, so that reductions over components run along contiguous
    memory.
    """
    blocks = BlockedLogProb(data, *params)
    out = np.empty((blocks.n_components, data.n_samples))

    def one(cols):
        out[:, cols] = blocks(cols)

    map_blocks(one, data.n_samples, blocks.step, threads)
    return out.T


def log_likelihood(data: FrameData, *params: np.ndarray, threads: int = 1):
    """``log p(z)`` per sample (eq. 2.0.2), (N,), normalized block by block."""
    blocks = BlockedLogProb(data, *params)
    out = np.empty(data.n_samples)

    def one(cols):
        total, peak = exp_normalize_columns(blocks(cols))
        out[cols] = np.log(total) + peak

    map_blocks(one, data.n_samples, blocks.step, threads)
    return out


def e_step(
    data: FrameData, *params: np.ndarray, threads: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Log-normalizer (N,) and responsibilities (N, K) (eq. 2.0.5), blocked.

    ``params`` are those of :class:`BlockedLogProb`; the responsibilities are
    the transposed view of a C-ordered (K, N) array. ``threads`` blocks run at
    once (:func:`skpbd._parallel.map_blocks`); the result does not depend on it.
    """
    blocks = BlockedLogProb(data, *params)
    log_norm = np.empty(data.n_samples)
    resp = np.empty((blocks.n_components, data.n_samples))

    def one(cols):
        block = blocks(cols)
        total, peak = exp_normalize_columns(block)
        log_norm[cols] = np.log(total) + peak
        np.divide(block, total, out=resp[:, cols])

    map_blocks(one, data.n_samples, blocks.step, threads)
    return log_norm, resp.T
