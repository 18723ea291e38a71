"""The mixture of a TP-GMM in one situation: transform, multiply (report §6).

A task-parameterized model keeps, per component ``k`` and frame ``j``, a Gaussian
``N(mu_kj, Sigma_kj)`` over the frame's local joint variable ``[x, y^(j)]``. In a
new situation with frames ``y -> A_j y + b_j`` a prediction is three calls:

1. **transform** (:func:`situation`, eq. 6.0.5): every frame's Gaussian is
   pushed to global coordinates by the augmented map ``blkdiag(A_j, I)``,
   ``[b_j, 0]`` (the inputs ``x`` pass unchanged). Each Gaussian is held as its
   whitening map ``W_kj = [U_kj^T, -U_kj^T mu_kj]`` (square-root information,
   :func:`skpbd._gauss.whitening_map`; built once after fit,
   :func:`frame_model`), and the whitening map of its image is ``W_kj
   G_j^{-1}``, ``G_j`` the homogeneous augmented map (those of all components
   and frames, and of every query, in one matrix product);
2. **multiply** (eq. 6.0.6): the whitening maps of the ``P`` frames of a
   component stacked are the whitening map of their product, whose precision
   and information one Cholesky factorization gives,
   :func:`skpbd._gauss.information_factor`: an ordinary mixture over ``[y,
   x]``;
3. **regress** (:func:`situation_terms`, :func:`regress`): that mixture's GMR
   terms from the factors (:func:`skpbd._gmr.precompute_information`, nothing
   is inverted), and the conditioning kernel, :func:`skpbd._gmr.moments`.

The product is translation-equivariant: moving every frame by ``s`` moves the
product's output mean by ``s`` and leaves every covariance unchanged. It is
therefore computed about a reference point of the situation, the origin ``b_1``
of the first frame (the offsets ``b_j - b_1`` are exact when the frames are
close to each other, whatever ``s``; :func:`skpbd.frames.relative_inverse`
solves with them), and the reference is added back to the
output means only at the end (:class:`Situation`). Without it the offsets enter
the information vectors ``Lambda_j b_j`` and cancel in the mean: a covariance
error of 16% at ``s = 1e12``.

Memory is ``O(P K Dj^2)`` per situation (``Dj = n_in + D``), times the number of
queries for per-query (moving) frames, and ``O(P^2 K Dj^2)`` once per fit (the
block-diagonal whitening maps of :class:`FrameModel`).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from .. import _gauss, _gmr
from .._numeric import logsumexp_rows

__all__ = [
    "FrameModel",
    "Situation",
    "frame_model",
    "input_log_likelihood",
    "regress",
    "situation",
    "situation_terms",
]


class FrameModel(NamedTuple):
    """The frame Gaussians of a fitted TP-GMM as whitening maps (eq. 6.0.5).

    Attributes
    ----------
    log_weights : ndarray of shape (K,)
    whitening : ndarray of shape (K * (P * Dj + 1), P * (Dj + 1))
        The maps ``W_kj = [U_kj^T, -U_kj^T mu_kj]`` (``U_kj U_kj^T =
        Sigma_kj^{-1}``), their columns in the order ``[y, x, 1]`` (outputs
        first, as GMR takes them from the product's factor), stacked by
        component and frame along the rows and placed in the columns of their
        frame (block-diagonal over the frames), and per component a last row
        ``[0, ..., 0, sqrt(PIVOT_GUARD)]`` in the columns of the first frame
        (:func:`skpbd._gauss.information_factor`, ``guarded``; the last row of
        an inverse frame is ``[0, ..., 0, 1]``): one matrix product with the
        stacked inverse frames transforms all of them, for every query.
    n_in : int
    """

    log_weights: np.ndarray
    whitening: np.ndarray
    n_in: int


def frame_model(
    log_weights: np.ndarray,
    means: np.ndarray,
    precisions_cholesky: np.ndarray,
    n_in: int,
) -> FrameModel:
    """The :class:`FrameModel` of fitted parameters (once per fit).

    Parameters
    ----------
    log_weights : ndarray of shape (K,)
    means : ndarray of shape (K, P, Dj)
        ``mu_kj`` over frame j's ``[x, y^(j)]``, the outputs last.
    precisions_cholesky : ndarray of shape (K, P, Dj, Dj)
        ``U_kj`` with ``U_kj U_kj^T = Sigma_kj^{-1}``.
    n_in : int

    Returns
    -------
    FrameModel
    """
    k, p, dj = means.shape
    maps = _gauss.whitening_map(means, np.swapaxes(precisions_cholesky, -1, -2))
    order = np.r_[n_in:dj, :n_in, dj]  # [x, y, 1] -> [y, x, 1]
    whitening = np.zeros((k, p * dj + 1, p, dj + 1))
    for j in range(p):  # frames, not samples
        whitening[:, j * dj : (j + 1) * dj, j] = maps[:, j][..., order]
    whitening[:, -1, 0, dj] = np.sqrt(_gauss.PIVOT_GUARD)
    return FrameModel(log_weights, whitening.reshape(k * (p * dj + 1), -1), n_in)


class Situation(NamedTuple):
    """The mixture over ``[y, x]`` of one situation, or one per query, as the
    Cholesky factors of its precisions (:func:`skpbd._gauss.information_factor`).

    Attributes
    ----------
    log_weights : ndarray of shape (K,)
    factor : ndarray of shape (..., K, 2 Dj + 1, Dj)
        ``L`` with ``L L^T`` the product precision (eq. 6.0.6), outputs first;
        ``-mu^T L`` as its row ``Dj``, ``mu`` the product mean, whose outputs
        are relative to ``reference``; then ``-L^{-T}``.
    reference : ndarray of shape (..., D)
        The point of global output coordinates the means are expressed from.
    """

    log_weights: np.ndarray
    factor: np.ndarray
    reference: np.ndarray

    def _order(self) -> np.ndarray:
        d, dj = self.reference.shape[-1], self.factor.shape[-1]
        return np.r_[d:dj, :d]  # [y, x] -> [x, y]

    def global_means(self) -> np.ndarray:
        """The product means over ``[x, y]`` in global coordinates, (..., K, Dj)."""
        d, dj = self.reference.shape[-1], self.factor.shape[-1]
        # mu = L^{-T} w, from -L^{-T} and -w.
        means = (self.factor[..., dj + 1 :, :] @ self.factor[..., dj, :, None])[..., 0]
        means[..., :d] += self.reference[..., None, :]
        return means[..., self._order()]

    def covariances(self) -> np.ndarray:
        """The product covariances over ``[x, y]``, (..., K, Dj, Dj)."""
        dj = self.factor.shape[-1]
        inv_t = self.factor[..., dj + 1 :, :][..., self._order(), :]  # -L^{-T}
        return _gauss.symmetrize(inv_t @ inv_t.swapaxes(-1, -2))


def situation(model: FrameModel, reference: np.ndarray, maps: np.ndarray) -> Situation:
    """The mixture over ``[y, x]`` of a situation: transform, then multiply.

    Parameters
    ----------
    model : FrameModel
    reference : ndarray of shape (D,) or (N, D)
        The origin ``r`` of the first frame, shared or one per query.
    maps : ndarray of shape (P, D, D+1) or (N, P, D, D+1)
        ``[A_j^{-1}, A_j^{-1} (r - b_j)]`` of validated frames
        (:func:`skpbd.frames.relative_inverse`).

    Returns
    -------
    Situation

    Raises
    ------
    ValueError
        If the transformed Gaussians or their product cannot be represented in
        floating point (frames of extreme scale).
    """
    whitening = model.whitening
    d = maps.shape[-2]
    lead, p = maps.shape[:-3], maps.shape[-3]
    e = whitening.shape[1] // p  # Dj + 1
    dj, n = e - 1, math.prod(lead)
    rows = p * dj + 1
    k = whitening.shape[0] // rows
    # eq. 6.0.5, W_kj G_j^{-1} with G_j^{-1} = [[A_j^{-1}, 0, A_j^{-1} (r - b_j)],
    # [0, I, 0], [0, 0, 1]] in the columns [y, x, 1]: all frames' stacked along
    # the rows, the queries along the columns, (P (Dj + 1), N (Dj + 1)).
    inverse = np.empty((p, e, n, e))
    inverse[...] = _identity(e)[:, None, :]
    local = maps.reshape(n, p, d, d + 1).transpose(1, 2, 0, 3)
    inverse[:, :d, :, :d] = local[..., :d]
    inverse[:, :d, :, dj] = local[..., d]
    # Frames of extreme scale overflow here; the factorization refuses them.
    with np.errstate(over="ignore", invalid="ignore"):
        images = whitening @ inverse.reshape(p * e, n * e)  # (K rows, N (Dj + 1))
        # The stacked maps of the P frames of every component (eq. 6.0.6) and
        # the guard, a view: (..., K, P Dj + 1, Dj + 1).
        stacked = images.reshape(k, rows, n, e).transpose(2, 0, 1, 3)
        stacked = stacked.reshape(lead + stacked.shape[1:])
        try:
            factor = _gauss.information_factor(stacked, guarded=True)
        except ValueError as err:
            raise ValueError(_unrepresentable(maps, stacked, err)) from None
    return Situation(model.log_weights, factor, reference)


@functools.cache
def _identity(e: int) -> np.ndarray:
    """``I_e`` (read-only, shared)."""
    eye = np.eye(e)
    eye.flags.writeable = False
    return eye


def _unrepresentable(maps, rows, err: ValueError) -> str:
    """Why the product of :func:`situation` failed, for its error message."""
    precision = np.einsum("...ij,...ij->...j", rows, rows)[..., :-1]  # diagonals
    if not np.isfinite(precision).all() or precision.min() < np.finfo(float).tiny:
        d = maps.shape[-2]
        scale = np.abs(maps[..., :d]).max()
        return (
            "frames: the transformed frame Gaussians (eq. 6.0.5) are not "
            "representable in floating point; the frames' A (largest entry of "
            f"an inverse A^-1: {scale:.3g}) scale the fitted covariances beyond "
            "the float range."
        )
    return f"the product of the transformed frame Gaussians is degenerate: {err}"


def situation_terms(sit: Situation) -> _gmr.GMRTerms:
    """GMR terms of a situation's mixture for the split inputs ``x`` -> outputs ``y``.

    Parameters
    ----------
    sit : Situation

    Returns
    -------
    GMRTerms
        With a leading query axis when ``sit`` has one.
    """
    log_weights = sit.log_weights
    if sit.reference.ndim == 2:  # one mixture per query
        log_weights = np.broadcast_to(log_weights, sit.factor.shape[:-2])
    return _gmr.precompute_information(log_weights, sit.factor, sit.reference.shape[-1])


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
