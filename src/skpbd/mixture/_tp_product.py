"""The mixture of a TP-GMM in one situation: transform, multiply (report §6).

A task-parameterized model keeps, per component ``k`` and frame ``j``, a Gaussian
``N(mu_kj, Sigma_kj)`` over the frame's local joint variable ``[x, y^(j)]``. In a
new situation with frames ``y -> A_j y + b_j`` a prediction is three calls:

1. **transform** (:func:`frame_gaussians`): every frame's Gaussian is pushed to
   global coordinates by the augmented map ``blkdiag(I, A_j)``, ``[0, b_j]``
   (eq. 6.0.5; the inputs ``x`` pass unchanged), with :func:`skpbd._gauss.affine`;
2. **multiply** (:func:`situation`): the ``P`` transformed Gaussians of each
   component are multiplied, :func:`skpbd._gauss.product` (eq. 6.0.6), giving an
   ordinary mixture over ``[x, y]``;
3. **regress** (:func:`regress`): that mixture's GMR terms,
   :func:`skpbd._gmr.precompute`, and the conditioning kernel,
   :func:`skpbd._gmr.moments`.

The product is translation-equivariant: moving every frame by ``s`` moves the
product's output mean by ``s`` and leaves every covariance unchanged. It is
therefore computed about a reference point of the situation, the origin ``b_1``
of the first frame (the offsets ``b_j - b_1`` are exact when the frames are
close to each other, whatever ``s``), and the reference is added back to the
output means only at the end (:class:`Situation`). Without it the offsets enter
the information vectors ``Lambda_j b_j`` and cancel in the mean: a covariance
error of 16% at ``s = 1e12``.

Memory is ``O(P K Dj^2)`` per situation (``Dj = n_in + D``), times the number of
queries for per-query (moving) frames.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import _gauss, _gmr
from .._numeric import logsumexp_rows

__all__ = [
    "Situation",
    "frame_gaussians",
    "input_log_likelihood",
    "regress",
    "situation",
    "situation_terms",
]


class Situation(NamedTuple):
    """The mixture over ``[x, y]`` of one situation, or one per query.

    Attributes
    ----------
    weights : ndarray of shape (K,)
    means : ndarray of shape (..., K, Dj)
        Product means (eq. 6.0.6); their output columns are relative to
        ``reference``.
    covariances : ndarray of shape (..., K, Dj, Dj)
        Product covariances (eq. 6.0.6).
    reference : ndarray of shape (..., D)
        The point of global output coordinates the means are expressed from.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    reference: np.ndarray

    def global_means(self) -> np.ndarray:
        """``means`` with the reference added to the output columns, (..., K, Dj)."""
        d = self.reference.shape[-1]
        means = self.means.copy()
        means[..., -d:] += self.reference[..., None, :]
        return means


def frame_gaussians(
    means: np.ndarray, covariances: np.ndarray, frames: np.ndarray, reference
) -> tuple[np.ndarray, np.ndarray]:
    """Every component's frame Gaussians in global coordinates (eq. 6.0.5).

    Parameters
    ----------
    means : ndarray of shape (K, P, Dj)
        ``mu_kj`` over frame j's ``[x, y^(j)]``, the ``D`` outputs last.
    covariances : ndarray of shape (K, P, Dj, Dj)
    frames : ndarray of shape (..., P, D+1, D+1)
        Validated homogeneous frames ``[[A_j, b_j], [0, 1]]``; ``...`` is the
        query axis of per-query frames.
    reference : ndarray of shape (..., D)
        Subtracted from every ``b_j``: the Gaussians are returned relative to it.

    Returns
    -------
    means : ndarray of shape (..., K, P, Dj)
    covariances : ndarray of shape (..., K, P, Dj, Dj)
    """
    dj = means.shape[-1]
    d = frames.shape[-1] - 1
    q = dj - d
    lead = frames.shape[:-3]
    p = frames.shape[-3]
    # The augmented maps blkdiag(I_q, A_j) and offsets [0, b_j - r], with an axis
    # of length one where the components go.
    maps = np.zeros(lead + (1, p, dj, dj))
    maps[..., range(q), range(q)] = 1.0
    maps[..., q:, q:] = frames[..., None, :, :d, :d]
    offsets = np.zeros(lead + (1, p, dj))
    offsets[..., q:] = frames[..., None, :, :d, d] - reference[..., None, None, :]
    return _gauss.affine(means, covariances, maps, offsets)


def situation(
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    frames: np.ndarray,
) -> Situation:
    """The mixture over ``[x, y]`` of a situation: transform, then multiply.

    Parameters
    ----------
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, P, Dj)
    covariances : ndarray of shape (K, P, Dj, Dj)
    frames : ndarray of shape (P, D+1, D+1) or (N, P, D+1, D+1)
        Validated frames, shared or one set per query.

    Returns
    -------
    Situation

    Raises
    ------
    ValueError
        If the transformed Gaussians or their product cannot be represented in
        floating point (frames of extreme scale).
    """
    reference = frames[..., 0, :-1, -1].copy()  # origin of the first frame
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        frame_means, frame_covs = frame_gaussians(means, covariances, frames, reference)
    try:
        mean, cov = _gauss.product(frame_means, frame_covs, axis=-3)
    except ValueError as err:
        raise ValueError(_unrepresentable(frames, frame_covs, err)) from None
    return Situation(weights, mean, cov, reference)


def _unrepresentable(frames, frame_covs, err: ValueError) -> str:
    """Why the product of :func:`situation` failed, for its error message."""
    diagonal = np.diagonal(frame_covs, axis1=-2, axis2=-1)
    if not np.isfinite(frame_covs).all() or diagonal.min() < np.finfo(float).tiny:
        scale = np.abs(frames[..., :-1, :-1]).max()
        return (
            "frames: the transformed frame Gaussians (eq. 6.0.5) are not "
            "representable in floating point; the frames' A (largest entry "
            f"{scale:.3g}) scale the fitted covariances beyond the float range."
        )
    return f"the product of the transformed frame Gaussians is degenerate: {err}"


def situation_terms(sit: Situation, n_in: int) -> _gmr.GMRTerms:
    """GMR terms of a situation's mixture for the split inputs ``x`` -> outputs ``y``.

    Parameters
    ----------
    sit : Situation
    n_in : int
        Number of inputs, the leading columns of ``[x, y]``.

    Returns
    -------
    GMRTerms
        With a leading query axis when ``sit`` has one.
    """
    dj = sit.means.shape[-1]
    weights = np.broadcast_to(sit.weights, sit.means.shape[:-1])
    return _gmr.precompute(
        weights, sit.means, sit.covariances, np.arange(n_in), np.arange(n_in, dj)
    )


def regress(
    terms: _gmr.GMRTerms, reference: np.ndarray, X: np.ndarray, return_cov: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """GMR mean (eq. 3.0.8) and covariance (eq. 3.0.14) in global coordinates.

    Parameters
    ----------
    terms : GMRTerms
        From :func:`situation_terms`.
    reference : ndarray of shape (D,) or (N, D)
        The situation's reference point (:class:`Situation`).
    X : ndarray of shape (N, n_in)
    return_cov : bool

    Returns
    -------
    mean : ndarray of shape (N, D)
    cov : ndarray of shape (N, D, D) or None
    """
    mean, cov = _gmr.moments(terms, X, return_cov)
    mean += reference
    return mean, cov


def input_log_likelihood(
    log_weights: np.ndarray, means: np.ndarray, covariances: np.ndarray, X: np.ndarray
) -> np.ndarray:
    """``log sum_k pi_k prod_j N(x | mu_kj^I, Sigma_kj^II)``, shape (N,): the
    log-sum-exp of :func:`input_log_joint` over the components."""
    return logsumexp_rows(input_log_joint(log_weights, means, covariances, X))


def input_log_joint(
    log_weights: np.ndarray, means: np.ndarray, covariances: np.ndarray, X: np.ndarray
) -> np.ndarray:
    """``log pi_k + sum_j log N(x | mu_kj^I, Sigma_kj^II)`` (eq. 6.0.1, outputs
    integrated out in every frame), shape (N, K).

    The inputs are not transformed by the frames, so this does not depend on the
    situation.

    Parameters
    ----------
    log_weights : ndarray of shape (K,)
    means : ndarray of shape (K, P, Dj)
    covariances : ndarray of shape (K, P, Dj, Dj)
    X : ndarray of shape (N, n_in)
        The inputs, the leading ``n_in`` columns of ``[x, y^(j)]``.
    """
    q = X.shape[1]
    log_n = _gauss.log_pdf(X, means[..., :q], covariances[..., :q, :q])  # (K, P, N)
    return log_weights + log_n.sum(axis=1).T
