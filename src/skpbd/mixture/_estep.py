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

_SQRT_HALF = float(np.sqrt(0.5))
_TINY = float(np.finfo(float).tiny)


def log_prob_blocks(
    data: FrameData,
    weights: np.ndarray,
    means: np.ndarray,
    precisions_cholesky: np.ndarray,
    out: np.ndarray,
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
    out : ndarray of shape (K, N)
        C-contiguous; receives the log-probabilities.

    Yields
    ------
    columns : slice
        The samples of the block.
    block : ndarray of shape (K, block)
        ``out[:, columns]``, which the caller may overwrite (normalize in place).
    """
    aug = data.augmented
    p, d, n = data.n_frames, data.dim, data.n_samples
    k = len(weights)
    u = precisions_cholesky.reshape(k, p, d, d)
    centre = means.reshape(k, p, d) - data.shift
    # Rows U_kj^T / sqrt(2), in frame j's block of columns, and -U_kj^T (mu_kj -
    # c_j) / sqrt(2) in that frame's column of ones, so that the squares of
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
    u_aug = u_aug.reshape(k * p * d, p * (d + 1))
    z_aug = aug.reshape(p * (d + 1), n)
    log_det_prec = 2.0 * np.log(np.diagonal(u, axis1=-2, axis2=-1)).sum(axis=(1, 2))
    # Zero weights (weights_init may hold them) give -708 instead of -inf: the
    # same responsibilities, as the normalization clips at EXP_FLOOR anyway.
    log_w = np.log(np.maximum(weights, _TINY))
    const = (log_w + 0.5 * (log_det_prec - p * d * _gauss.LOG_2PI))[:, None]
    step = max(256, BLOCK_ELEMENTS // (k * p * d))
    proj_all = data.work("projection", (k * p * d, min(step, n)))
    for start in range(0, n, step):
        cols = slice(start, start + step)
        z_block = z_aug[:, cols]
        proj = np.matmul(u_aug, z_block, out=proj_all[:, : z_block.shape[1]])
        np.square(proj, out=proj)
        block = out[:, cols]
        np.add.reduce(proj.reshape(k, p * d, -1), axis=1, out=block)
        yield cols, np.subtract(const, block, out=block)


def weighted_log_prob(data: FrameData, *params: np.ndarray) -> np.ndarray:
    """``log pi_k + log p(z | k)`` (eq. 2.0.5, 6.0.1), (N, K).

    ``params`` are ``(weights, means, precisions_cholesky)`` of
    :func:`log_prob_blocks`. A Fortran-ordered view of a fresh (K, N) array,
    so that reductions over components run along contiguous memory.
    """
    out = np.empty((len(params[0]), data.n_samples))
    for _ in log_prob_blocks(data, *params, out):
        pass
    return out.T


def log_likelihood(data: FrameData, *params: np.ndarray) -> np.ndarray:
    """``log p(z)`` per sample (eq. 2.0.2), (N,), normalized block by block."""
    out = np.empty(data.n_samples)
    work = data.work("responsibilities", (len(params[0]), data.n_samples))
    for cols, block in log_prob_blocks(data, *params, work):
        total, peak = exp_normalize_columns(block)
        out[cols] = np.log(total) + peak
    return out


def e_step(data: FrameData, *params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Log-normalizer (N,) and responsibilities (N, K) (eq. 2.0.5), blocked.

    ``params`` are ``(weights, means, precisions_cholesky)``. The
    responsibilities are the transposed view of a (K, N) work array of
    ``data``, kept between EM iterations (fresh pages cost more than the
    normalization): valid until the next E-step on the same data.
    """
    log_norm = np.empty(data.n_samples)
    resp = data.work("responsibilities", (len(params[0]), data.n_samples))
    for cols, block in log_prob_blocks(data, *params, resp):
        total, peak = exp_normalize_columns(block)
        log_norm[cols] = np.log(total) + peak
        block /= total
    return log_norm, resp.T
