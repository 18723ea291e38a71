"""Batched algebra of Gaussians with low-rank-plus-diagonal covariances.

Each of ``K`` components has the covariance of a factor analyzer (report eq. 2.2.4)

    Sigma_k = Lambda_k Lambda_k^T + Psi_k,

with ``Lambda_k`` of shape ``(D, d)`` (``d < D``) and ``Psi_k`` diagonal and
positive. Nothing here forms a ``D x D`` matrix except ``reconstruct_covariances``
and the one-off initialization ``init_from_resp``: the log-density uses Woodbury's
identity and the matrix determinant lemma, and the EM update is written on
``d``-dimensional projections of the data, so evaluating or updating costs
``O(N K D d)``.

Notation used in the comments (for one component, the index ``k`` dropped):

* ``W = Psi^{-1/2} Lambda``, ``M = I_d + W^T W = I_d + Lambda^T Psi^{-1} Lambda``;
* Woodbury: ``Sigma^{-1} = Psi^{-1} - Psi^{-1} Lambda M^{-1} Lambda^T Psi^{-1}``;
* determinant lemma: ``log|Sigma| = log|Psi| + log|M|``;
* ``beta = Lambda^T Sigma^{-1} = M^{-1} Lambda^T Psi^{-1}``, so the factors given
  an observation are ``x | y ~ N(beta (y - mu), M^{-1})`` (``I - beta Lambda =
  M^{-1}``).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eigh

from skpbd._gauss import LOG_2PI, inv_cholesky, log_det_from_cholesky
from skpbd._numeric import TINY_COUNT

__all__ = [
    "init_from_resp",
    "log_pdf",
    "m_step",
    "n_free_parameters",
    "reconstruct_covariances",
]


def _inner_factor(
    loadings: np.ndarray, noise_var: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``M = I + Lambda^T Psi^{-1} Lambda`` and the inverse of its Cholesky factor.

    Returns
    -------
    inv_chol : ndarray of shape (K, d, d)
        ``L^{-1}`` with ``M = L L^T``.
    log_det : ndarray of shape (K,)
        ``log|M|``.
    """
    d = loadings.shape[-1]
    w = loadings / np.sqrt(noise_var)[..., None]
    inner = np.eye(d) + np.swapaxes(w, -1, -2) @ w
    # M >= I, so its Cholesky factor always exists.
    chol = np.linalg.cholesky(inner)
    return inv_cholesky(chol), log_det_from_cholesky(chol)


def log_pdf(
    x: np.ndarray, means: np.ndarray, loadings: np.ndarray, noise_var: np.ndarray
) -> np.ndarray:
    """``log N(x_n | mu_k, Lambda_k Lambda_k^T + Psi_k)`` for all samples, components.

    Parameters
    ----------
    x : ndarray of shape (N, D)
    means : ndarray of shape (K, D)
    loadings : ndarray of shape (K, D, d)
        Factor loading matrices ``Lambda_k``.
    noise_var : ndarray of shape (K, D)
        Diagonals of ``Psi_k``, positive.

    Returns
    -------
    ndarray of shape (N, K)
    """
    n_features = x.shape[1]
    inv_chol, log_det_inner = _inner_factor(loadings, noise_var)
    prec = 1.0 / noise_var
    diff = x[None, :, :] - means[:, None, :]  # (K, N, D)
    # Woodbury: r^T Sigma^{-1} r = r^T Psi^{-1} r - |L^{-1} Lambda^T Psi^{-1} r|^2.
    proj = (diff @ (loadings * prec[..., None])) @ np.swapaxes(inv_chol, -1, -2)
    maha = np.einsum("knd,knd,kd->kn", diff, diff, prec) - np.einsum(
        "knj,knj->kn", proj, proj
    )
    # Matrix determinant lemma: log|Sigma| = log|Psi| + log|M|.
    log_det = np.log(noise_var).sum(axis=-1) + log_det_inner
    return (-0.5 * (maha + log_det[:, None] + n_features * LOG_2PI)).T


def reconstruct_covariances(loadings: np.ndarray, noise_var: np.ndarray) -> np.ndarray:
    """Full covariances ``Lambda_k Lambda_k^T + Psi_k`` (eq. 2.2.4), shape (K, D, D)."""
    cov = loadings @ np.swapaxes(loadings, -1, -2)
    d = cov.shape[-1]
    cov[..., np.arange(d), np.arange(d)] += noise_var
    return cov


def _weighted_stats(
    x: np.ndarray, resp: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Soft counts, weighted means and centred data per component.

    Returns
    -------
    nk : ndarray of shape (K,)
    means : ndarray of shape (K, D)
    diff : ndarray of shape (K, N, D)
        ``x_n - mu_k``.
    """
    # The tiny offset keeps an empty component finite (its mean is then 0).
    nk = resp.sum(axis=0) + TINY_COUNT
    means = (resp.T @ x) / nk[:, None]
    return nk, means, x[None, :, :] - means[:, None, :]


def _finish_noise(
    noise_var: np.ndarray, isotropic: bool, reg_covar: float, x: np.ndarray
) -> np.ndarray:
    """Average for isotropic noise, then add ``reg_covar`` (eq. 2.1.2) once.

    The regularization is added to the noise the M-step just computed from the
    data, never to the noise carried over from the previous iteration, so it does
    not compound over iterations. A noise variance at the round-off level of the
    centred data, ``(10 eps)^2 max_j mean(x_j^2)`` (a constant feature ``c``
    leaves residuals ``~ eps c``, so variances ``~ (eps c)^2``), means a singular
    component; without regularization it is refused.
    """
    if isotropic:
        noise_var = np.repeat(
            noise_var.mean(axis=-1, keepdims=True), noise_var.shape[-1], axis=-1
        )
    # diag(S - Lambda beta S) is >= 0 in exact arithmetic; clip round-off.
    noise_var = np.maximum(noise_var, 0.0) + reg_covar
    round_off = (TINY_COUNT) ** 2 * np.einsum("nd,nd->d", x, x).max()
    round_off /= len(x)
    if not (noise_var > round_off).all():
        raise ValueError(
            "The noise variance of a component collapsed to zero (a feature is "
            "constant within the component); set reg_covar > 0."
        )
    return noise_var


def m_step(
    x: np.ndarray,
    resp: np.ndarray,
    loadings: np.ndarray,
    noise_var: np.ndarray,
    *,
    isotropic: bool = False,
    reg_covar: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One EM update of every factor analyzer given responsibilities.

    With the responsibilities fixed, the means are the weighted means (the exact
    maximizer for any covariance), then ``(Lambda, Psi)`` take one EM step on the
    factors for the weighted scatter ``S_k`` about the new means:

        Lambda' = S beta^T (M^{-1} + beta S beta^T)^{-1},
        Psi'    = diag(S - Lambda' beta S)          (diagonal noise),
        sigma'^2 = tr(S - Lambda' beta S) / D       (isotropic noise, PPCA),

    where ``beta = M^{-1} Lambda^T Psi^{-1}`` and ``M^{-1}`` (the posterior
    covariance of the factors) use the current ``(Lambda, Psi)``. Both steps raise
    the responsibility-weighted log-likelihood, so the mixture EM stays monotone.
    ``S`` is never formed: ``S beta^T``, ``beta S beta^T`` and ``diag S`` are
    accumulated from the posterior factor means ``beta (y_n - mu)``.

    Parameters
    ----------
    x : ndarray of shape (N, D)
    resp : ndarray of shape (N, K)
        Responsibilities (non-negative; rows need not sum to one).
    loadings : ndarray of shape (K, D, d)
        Current ``Lambda_k``.
    noise_var : ndarray of shape (K, D)
        Current diagonals of ``Psi_k``.
    isotropic : bool, default=False
        Constrain ``Psi_k = sigma_k^2 I`` (mixture of probabilistic PCA).
    reg_covar : float, default=0.0
        Added to the updated noise variances (eq. 2.1.2).

    Returns
    -------
    nk : ndarray of shape (K,)
        Soft counts.
    means : ndarray of shape (K, D)
    loadings : ndarray of shape (K, D, d)
    noise_var : ndarray of shape (K, D)
    """
    nk, means, diff = _weighted_stats(x, resp)
    inv_chol, _ = _inner_factor(loadings, noise_var)
    post_cov = np.swapaxes(inv_chol, -1, -2) @ inv_chol  # M^{-1}, (K, d, d)
    beta = post_cov @ np.swapaxes(loadings / noise_var[..., None], -1, -2)
    factors = diff @ np.swapaxes(beta, -1, -2)  # E[x | y_n], (K, N, d)
    weighted = factors * resp.T[:, :, None]
    s_beta = np.swapaxes(diff, -1, -2) @ weighted / nk[:, None, None]  # S beta^T
    b_s_b = np.swapaxes(factors, -1, -2) @ weighted / nk[:, None, None]
    # Lambda' = S beta^T A^{-1} with A = M^{-1} + beta S beta^T symmetric.
    new_loadings = np.swapaxes(
        np.linalg.solve(post_cov + b_s_b, np.swapaxes(s_beta, -1, -2)), -1, -2
    )
    diag_s = np.einsum("nk,knd->kd", resp, diff * diff) / nk[:, None]
    # diag(Lambda' beta S)_j = sum_i Lambda'_{ji} (S beta^T)_{ji}.
    residual = diag_s - np.einsum("kdi,kdi->kd", new_loadings, s_beta)
    return nk, means, new_loadings, _finish_noise(residual, isotropic, reg_covar, x)


def init_from_resp(
    x: np.ndarray,
    resp: np.ndarray,
    n_factors: int,
    *,
    isotropic: bool = False,
    reg_covar: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Parameters from responsibilities alone, for the first iteration.

    Each component gets the maximum-likelihood probabilistic PCA of its weighted
    scatter ``S = U diag(l) U^T`` (Tipping & Bishop): ``sigma^2`` is the mean of the
    ``D - d`` smallest eigenvalues and ``Lambda = U_d diag(l_d - sigma^2)^{1/2}``.
    Diagonal noise then starts from ``diag(S - Lambda Lambda^T)``, which is
    ``>= sigma^2 diag(U_d U_d^T) >= 0``. This forms the ``D x D`` scatters once,
    ``O(N K D^2)``, and extracts their ``d`` leading eigenpairs.

    Parameters
    ----------
    x : ndarray of shape (N, D)
    resp : ndarray of shape (N, K)
    n_factors : int
        ``d``, with ``1 <= d < D``.
    isotropic : bool, default=False
    reg_covar : float, default=0.0

    Returns
    -------
    nk, means, loadings, noise_var
        As in ``m_step``.
    """
    nk, means, diff = _weighted_stats(x, resp)
    weighted = diff * resp.T[:, :, None]
    scatter = np.swapaxes(weighted, -1, -2) @ diff / nk[:, None, None]
    n_features = x.shape[1]
    top = [n_features - n_factors, n_features - 1]
    # Only the d leading eigenpairs are needed. scipy's subset solver, one
    # component at a time, measured 0.6 ms for five 50 x 50 scatters where the
    # batched numpy.linalg.eigh took 12-80 ms (2 cores, OpenBLAS).
    pairs = [eigh(s, subset_by_index=top) for s in scatter]
    top_val = np.maximum(np.stack([val for val, _ in pairs]), 0.0)  # (K, d)
    top_vec = np.stack([vec for _, vec in pairs])  # (K, D, d)
    diag_s = np.diagonal(scatter, axis1=-2, axis2=-1)
    # Mean of the D - d smallest eigenvalues, from the trace.
    sigma2 = np.maximum(diag_s.sum(-1) - top_val.sum(-1), 0.0) / (
        n_features - n_factors
    )
    loadings = top_vec * np.sqrt(np.maximum(top_val - sigma2[:, None], 0.0))[:, None, :]
    if isotropic:
        residual = np.repeat(sigma2[:, None], n_features, axis=-1)
    else:
        residual = diag_s - np.einsum("kdi,kdi->kd", loadings, loadings)
    return nk, means, loadings, _finish_noise(residual, isotropic, reg_covar, x)


def n_free_parameters(
    n_components: int, n_features: int, n_factors: int, *, isotropic: bool = False
) -> int:
    """Free parameters of a mixture of factor analyzers.

    Per component: ``Lambda`` has ``D d`` entries, but the density depends on it
    only through ``Lambda Lambda^T``, which is unchanged by ``Lambda -> Lambda R``
    for any orthogonal ``d x d`` ``R``; removing that ``d (d - 1) / 2``-dimensional
    rotation leaves ``D d - d (d - 1) / 2``. Add ``D`` noise variances (``1`` when
    isotropic) and ``D`` mean entries; the weights add ``K - 1``.
    """
    d = n_factors
    n_noise = 1 if isotropic else n_features
    per_component = n_features * d - d * (d - 1) // 2 + n_noise + n_features
    return n_components * per_component + n_components - 1
