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

from collections.abc import Iterator

import numpy as np

from .. import _gauss
from .._numeric import BLOCK_ELEMENTS, exp_normalize_columns
from ._stats import FrameData

__all__ = ["e_step", "log_likelihood", "log_prob_blocks", "weighted_log_prob"]


def log_prob_blocks(
    data: FrameData,
    weights: np.ndarray,
    means: np.ndarray,
    precisions_cholesky: np.ndarray,
) -> Iterator[tuple[slice, np.ndarray]]:
    """Yield ``(columns, log pi_k + sum_j log N(z_j | mu_kj, Sigma_kj))``.

    Parameters
    ----------
    data : FrameData
        ``P`` frames of ``Dj`` columns.
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, P, Dj) (or (K, Dj) for one frame)
    precisions_cholesky : ndarray of shape (K, P, Dj, Dj) (or (K, Dj, Dj))
        ``U`` with ``U U^T`` the precision.

    Yields
    ------
    columns : slice
        The samples of the block.
    block : ndarray of shape (K, block)
        A fresh array, the caller may overwrite it.
    """
    aug = data.augmented
    p, d, n = data.n_frames, data.dim, data.n_samples
    k = len(weights)
    u = precisions_cholesky.reshape(k, p, d, d)
    centre = means.reshape(k, p, d) - data.shift
    # Rows U^T / sqrt(2) and a last column -U^T (mu - c) / sqrt(2), per frame,
    # so that the squares sum to half the Mahalanobis distances.
    u_aug = np.empty((p, k, d, d + 1))
    u_aug[..., :d] = np.swapaxes(u, -1, -2).transpose(1, 0, 2, 3)
    u_aug[..., d] = -np.einsum("kpd,kpde->pke", centre, u)
    u_aug *= np.sqrt(0.5)
    u_aug = u_aug.reshape(p, k * d, d + 1)
    log_det_prec = 2.0 * np.log(np.abs(np.diagonal(u, axis1=-2, axis2=-1))).sum(
        axis=(1, 2)
    )
    with np.errstate(divide="ignore"):
        log_w = np.log(weights)
    const = (log_w + 0.5 * (log_det_prec - p * d * _gauss.LOG_2PI))[:, None]
    step = max(256, BLOCK_ELEMENTS // (k * p * d))
    for start in range(0, n, step):
        cols = slice(start, start + step)
        if p == 1:
            proj = u_aug[0] @ aug[0, :, cols]
        else:
            proj = np.matmul(u_aug, aug[:, :, cols])
        np.square(proj, out=proj)
        half_maha = np.add.reduce(proj.reshape(p, k, d, -1), axis=2)
        half_maha = half_maha[0] if p == 1 else np.add.reduce(half_maha, axis=0)
        yield cols, np.subtract(const, half_maha, out=half_maha)


def weighted_log_prob(data: FrameData, *params: np.ndarray) -> np.ndarray:
    """``log pi_k + log p(z | k)`` (eq. 2.0.5, 6.0.1), (N, K).

    ``params`` are those of :func:`log_prob_blocks`. A Fortran-ordered view of
    (K, N) blocks, so that reductions over components run along contiguous
    memory.
    """
    out = np.empty((len(params[0]), data.n_samples))
    for cols, block in log_prob_blocks(data, *params):
        out[:, cols] = block
    return out.T


def log_likelihood(data: FrameData, *params: np.ndarray) -> np.ndarray:
    """``log p(z)`` per sample (eq. 2.0.2), (N,), normalized block by block."""
    out = np.empty(data.n_samples)
    for cols, block in log_prob_blocks(data, *params):
        total, peak = exp_normalize_columns(block)
        out[cols] = np.log(total) + peak
    return out


def e_step(data: FrameData, *params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Log-normalizer (N,) and responsibilities (N, K) (eq. 2.0.5), blocked.

    ``params`` are those of :func:`log_prob_blocks`; the responsibilities are
    the transposed view of a C-ordered (K, N) array.
    """
    log_norm = np.empty(data.n_samples)
    resp = np.empty((len(params[0]), data.n_samples))
    for cols, block in log_prob_blocks(data, *params):
        total, peak = exp_normalize_columns(block)
        log_norm[cols] = np.log(total) + peak
        np.divide(block, total, out=resp[:, cols])
    return log_norm, resp.T
