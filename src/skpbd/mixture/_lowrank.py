"""Batched algebra of Gaussians with low-rank-plus-diagonal covariances.

Each of ``K`` components has the covariance of a factor analyzer (report eq. 2.2.4)

    Sigma_k = Lambda_k Lambda_k^T + Psi_k,

with ``Lambda_k`` of shape ``(D, d)`` (``d < D``) and ``Psi_k`` diagonal and
positive. The log-density uses Woodbury's identity and the matrix determinant
lemma (``O(N K D d)``). The M-step has two paths: ``m_step_from_moments``, the
ECME step from the weighted moments (``D x D`` scatters, factor analysis of each
advanced to near its optimum), and ``em_step``, one EM step on the factors
written on ``d``-dimensional projections of the data (``O(N K D d)``, no ``D x
D`` matrix), used when D is large; ``m_step`` chooses.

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
from scipy.optimize import minimize

from skpbd._gauss import LOG_2PI, inv_cholesky, log_det_from_cholesky
from skpbd._numeric import EPS, TINY_COUNT
from skpbd._parallel import single_threaded_blas
from skpbd.mixture._stats import FrameData, MomentStats, accumulate

__all__ = [
    "em_step",
    "init_from_resp",
    "log_pdf",
    "m_step",
    "m_step_from_moments",
    "n_free_parameters",
    "reconstruct_covariances",
    "moments_of",
    "weighted_moments",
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


def weighted_moments(
    x: np.ndarray, resp: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Soft counts, weighted means and centred weighted scatters per component.

    The shared statistics of :func:`skpbd.mixture._stats.accumulate` (centred,
    with its cancellation guard), in the layout of this module.

    Parameters
    ----------
    x : ndarray of shape (N, D)
    resp : ndarray of shape (N, K)

    Returns
    -------
    nk : ndarray of shape (K,)
        ``sum_n r_nk`` (plus ``TINY_COUNT``, so an empty component stays finite).
    means : ndarray of shape (K, D)
        ``sum_n r_nk x_n / nk``.
    scatter : ndarray of shape (K, D, D)
        ``S_k = sum_n r_nk (x_n - mu_k)(x_n - mu_k)^T / nk``.
    """
    return moments_of(accumulate(FrameData(x), resp))


def moments_of(stats: MomentStats) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(nk, means, scatter)`` of a one-frame statistic (fit, partial_fit, Dask)."""
    k = stats.count.shape[0]
    means = np.ascontiguousarray(stats.location.reshape(k, -1))
    d = means.shape[1]
    return stats.count + TINY_COUNT, means, stats.cov.reshape(k, d, d)


def _centred(
    x: np.ndarray, resp: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Soft counts (K,), weighted means (K, D), residuals ``x_n - mu_k`` (K, N, D)."""
    nk = resp.sum(axis=0) + TINY_COUNT
    means = (resp.T @ x) / nk[:, None]
    return nk, means, x[None, :, :] - means[:, None, :]


def _round_off(means: np.ndarray, diag_s: np.ndarray) -> np.ndarray:
    """Variance at the round-off level of each feature of each component, (K, D).

    A feature that is constant (``c``) within a component leaves residuals of
    about ``10 eps |c|``, hence a scatter of ``(10 eps)^2 (c^2 + S_jj)``; written
    as a sum of squares of scaled values so that it never overflows for finite
    data (``c`` up to 1e300).
    """
    return (TINY_COUNT * means) ** 2 + TINY_COUNT**2 * diag_s


def _check_noise(
    noise_var: np.ndarray, means: np.ndarray, diag_s: np.ndarray, reg_covar: float
) -> np.ndarray:
    """Refuse a singular component; clip the round-off of the noise variances.

    A feature whose scatter within a component is at its round-off level is
    constant there: without regularization its noise variance is zero and the
    density singular. ``diag_s`` is the unregularized scatter's diagonal.
    """
    constant = diag_s <= _round_off(means, diag_s)
    if reg_covar == 0.0 and constant.any():
        k, j = np.argwhere(constant)[0]
        raise ValueError(
            f"The noise variance of component {k} collapsed to zero: feature {j} "
            "is constant within the component (its scatter is at the round-off "
            "level of its values); set reg_covar > 0."
        )
    return np.maximum(noise_var, 0.0)


# numpy's full eigendecomposition (one LAPACK call, little Python around it)
# beats scipy's subset solver for small matrices; for larger ones computing only
# the d leading pairs wins. One BLAS thread, measured: 10 x 10: 17 against 48
# us, 20 x 20: 43 against 121 us, 50 x 50: 363 against 188 us.
FULL_EIGH_MAX_DIM = 32


def _top_eigenpairs(sym: np.ndarray, n_factors: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``d`` largest eigenvalues (..., d), ascending, and their eigenvectors
    (..., D, d) of symmetric matrices (..., D, D)."""
    dim = sym.shape[-1]
    if dim <= FULL_EIGH_MAX_DIM:
        val, vec = np.linalg.eigh(sym)
        return val[..., dim - n_factors :], vec[..., dim - n_factors :]
    top = [dim - n_factors, dim - 1]
    if sym.ndim == 2:
        return eigh(sym, subset_by_index=top)
    pairs = [eigh(s, subset_by_index=top) for s in sym]
    return np.stack([val for val, _ in pairs]), np.stack([vec for _, vec in pairs])


def _ppca(scatter: np.ndarray, n_factors: int) -> tuple[np.ndarray, np.ndarray]:
    """Maximum-likelihood probabilistic PCA of each scatter (Tipping & Bishop).

    With ``S = U diag(l) U^T``, ``sigma^2`` is the mean of the ``D - d`` smallest
    eigenvalues and ``Lambda = U_d diag(l_d - sigma^2)^{1/2}``: the global
    maximizer of ``-log|Sigma| - tr(Sigma^{-1} S)`` over isotropic factor models.

    Returns
    -------
    loadings : ndarray of shape (K, D, d)
    sigma2 : ndarray of shape (K,)
    """
    dim = scatter.shape[-1]
    # One scalar per component brings the scatter to unit mean variance, so the
    # eigensolver sees the same matrix at any scale of the data.
    scale = np.trace(scatter, axis1=-2, axis2=-1) / dim
    scale = np.where(scale > 0.0, scale, 1.0)
    top_val, top_vec = _top_eigenpairs(scatter / scale[:, None, None], n_factors)
    top_val = np.maximum(top_val, 0.0)
    # Mean of the D - d smallest eigenvalues, from the trace (dim after scaling).
    sigma2 = np.maximum(dim - top_val.sum(-1), 0.0) / (dim - n_factors)
    root = np.sqrt(np.maximum(top_val - sigma2[:, None], 0.0) * scale[:, None])
    return top_vec * root[:, None, :], sigma2 * scale


# Heywood cases (a feature explained entirely by the factors) put the maximum
# likelihood on the boundary psi_j = 0. The uniqueness psi_j / S_jj is kept above
# 1e-6: the likelihood lost to the bound is at most O(1e-6) nats per sample and
# Heywood feature, while the Woodbury Mahalanobis distance of ``log_pdf``, which
# subtracts terms of size S_jj / psi_j, keeps O(eps / 1e-6) ~ 2e-10 absolute
# accuracy, so the EM lower bound stays monotone to that level.
UNIQUENESS_FLOOR = 1e-6

# L-BFGS-B iterations on one component's profile likelihood per M-step. Measured
# on the benchmark's mixture (D=50, K=5, d=4): caps of 1, 3, 10 and 100 took 13, 6,
# 5 and 5 EM iterations to the same log-likelihood; 10 spends the least in total.
# 15 keeps the maximum-likelihood equations of the Heywood case in tests/test_mfa.py
# within 5e-5 at tol=1e-10 (10 left 5.7e-5), and on 5000 x 12, K = 4, d = 3 fits
# in 0.16 s against 0.25-0.37 s with 30 (8 and 9 EM iterations, the same
# log-likelihood to 2e-5 per sample).
INNER_MAX_ITER = 15


def _profile(
    log_u: np.ndarray, corr: np.ndarray, n_factors: int
) -> tuple[float, np.ndarray, np.ndarray]:
    """Factor-analysis deviance with the loadings maximized out (Joreskog 1967).

    For the standardized scatter ``R`` and uniquenesses ``Psi = diag(u)``, let
    ``l_1 >= ... >= l_D`` be the eigenvalues of ``C = Psi^{-1/2} R Psi^{-1/2}``
    with eigenvectors ``V``. The loadings that maximize the likelihood for this
    ``Psi`` are ``Lambda = Psi^{1/2} V_d diag(max(l_d - 1, 0))^{1/2}``, and then

        log|Sigma| + tr(Sigma^{-1} R)
            = sum_j log u_j + sum_{i<=d} (log m_i + l_i / m_i) + sum_{i>d} l_i,

    ``m_i = max(l_i, 1)``. By the envelope theorem its gradient in ``log u_j`` is
    that of the deviance at fixed ``Lambda``, ``u_j diag(Sigma^{-1} - Sigma^{-1}
    R Sigma^{-1})_j``, which at these loadings reduces to
    ``1 + ((Lambda Lambda^T)_jj - R_jj) / u_j`` (zero exactly where the EM fixed
    point ``Psi = diag(R - Lambda Lambda^T)`` holds).

    Returns
    -------
    deviance : float
    gradient : ndarray of shape (D,)
        In ``log u``.
    loadings : ndarray of shape (D, d)
        The maximizing ``Lambda`` (standardized units).
    """
    u = np.exp(log_u)
    root = np.sqrt(u)
    inv_root = 1.0 / root
    c = corr * inv_root[:, None] * inv_root[None, :]
    val, vec = _top_eigenpairs(c, n_factors)
    m = np.maximum(val, 1.0)
    deviance = log_u.sum() + (np.log(m) + val / m).sum() + np.trace(c) - val.sum()
    loadings = root[:, None] * vec * np.sqrt(m - 1.0)
    grad = 1.0 + (np.einsum("ji,ji->j", loadings, loadings) - np.diagonal(corr)) / u
    return float(deviance), grad, loadings


def _factor_analysis(
    corr: np.ndarray, u0: np.ndarray, n_factors: int, max_iter: int
) -> tuple[np.ndarray, np.ndarray]:
    """Raise one standardized factor analysis' likelihood from ``u0`` (ECME step).

    Bounded L-BFGS-B on the profile deviance in ``log u`` (``u`` in
    ``[UNIQUENESS_FLOOR, 1]``), from the carried uniquenesses. Every evaluated
    point is a conditional maximum in the loadings; the best one is returned, so
    the deviance never exceeds that of ``(Lambda_opt(u0), u0)``, hence of the
    parameters carried over: a generalized M-step, and EM stays monotone.

    Returns
    -------
    loadings : ndarray of shape (D, d)
    u : ndarray of shape (D,)
    """
    best = [np.inf, None, None]

    def objective(log_u):
        dev, grad, loadings = _profile(log_u, corr, n_factors)
        if dev < best[0]:
            best[:] = [dev, np.exp(log_u), loadings]
        return dev, grad

    low = np.log(UNIQUENESS_FLOOR)
    start = np.clip(np.log(u0), low, 0.0)
    # D-sized vectors and matrices: on BLAS's own threads, L-BFGS-B's small
    # LAPACK calls took 1.7 ms each once another process held a core.
    with single_threaded_blas():
        minimize(
            objective,
            start,
            jac=True,
            method="L-BFGS-B",
            bounds=[(low, 0.0)] * len(start),
            options={"maxiter": max_iter, "ftol": 1e3 * EPS, "gtol": 1e-10},
        )
    return best[2], best[1]


def m_step_from_moments(
    means: np.ndarray,
    scatter: np.ndarray,
    loadings: np.ndarray,
    noise_var: np.ndarray,
    *,
    isotropic: bool = False,
    reg_covar: float = 0.0,
    max_iter: int = INNER_MAX_ITER,
) -> tuple[np.ndarray, np.ndarray]:
    """Loadings and noise of every factor analyzer from its weighted moments.

    The M-step of EM for a mixture of factor analyzers maximizes, per component,
    ``-nk/2 (log|Sigma_k| + tr(Sigma_k^{-1} S_k))`` over ``Sigma_k = Lambda_k
    Lambda_k^T + Psi_k``: a factor analysis of the weighted scatter ``S_k``
    (responsibilities fixed, means the weighted means). Instead of one EM step on
    the latent factors, as in Ghahramani & Hinton, each component's factor
    analysis is advanced by conditional maximization (ECME, Liu & Rubin 1998;
    Zhao & Yu 2008 for mixtures):

    * isotropic noise: the closed-form maximum (probabilistic PCA, Tipping &
      Bishop), so the M-step is exact;
    * diagonal noise: the scatter is standardized, ``R = D_s^{-1/2} S D_s^{-1/2}``
      with ``D_s = diag(S)`` (factor analysis is equivariant under feature
      scaling, so the fit is the same at any scale of any feature), and up to
      ``max_iter`` L-BFGS-B steps on the profile likelihood of the uniquenesses
      (the loadings are maximized out by an eigendecomposition) start from the
      carried noise; see ``_profile``.

    ``reg_covar`` is added to the diagonal of each scatter before its factor
    analysis (Tikhonov, eq. 2.1.2): to what this M-step computed from the data,
    never to the noise carried over (which is only where the search starts), so
    it cannot compound. The statistics are all the M-step needs from the data,
    so accumulated or streamed statistics fit the same way.

    Parameters
    ----------
    means : ndarray of shape (K, D)
        Weighted means (to detect constant features at their round-off level).
    scatter : ndarray of shape (K, D, D)
        Centred weighted scatters ``S_k``.
    loadings : ndarray of shape (K, D, d)
        Current ``Lambda_k`` (sets ``d``).
    noise_var : ndarray of shape (K, D)
        Current diagonals of ``Psi_k``: the start of the diagonal-noise search.
    isotropic : bool, default=False
    reg_covar : float, default=0.0
    max_iter : int, default=INNER_MAX_ITER
        L-BFGS-B iterations per component (diagonal noise).

    Returns
    -------
    loadings : ndarray of shape (K, D, d)
    noise_var : ndarray of shape (K, D)
    """
    n_features, n_factors = loadings.shape[-2:]
    diag_s = np.diagonal(scatter, axis1=-2, axis2=-1)
    regularized = scatter + reg_covar * np.eye(n_features)
    if isotropic:
        new_loadings, sigma2 = _ppca(regularized, n_factors)
        noise = np.repeat(sigma2[:, None], n_features, axis=-1)
        return new_loadings, _check_noise(noise, means, diag_s, reg_covar)
    # Standardize; a constant feature keeps a positive round-off scale (its row
    # of R is then ~0 and its uniqueness goes to the floor).
    scale = np.maximum(
        np.maximum(diag_s + reg_covar, _round_off(means, diag_s)),
        np.finfo(float).tiny,
    )
    inv_root = 1.0 / np.sqrt(scale)
    corr = regularized * inv_root[:, :, None] * inv_root[:, None, :]
    fits = [
        _factor_analysis(r, psi / s, n_factors, max_iter)
        for r, psi, s in zip(corr, noise_var, scale, strict=True)
    ]
    new_loadings = np.stack([lam for lam, _ in fits]) * np.sqrt(scale)[..., None]
    noise = np.stack([u for _, u in fits]) * scale
    return new_loadings, _check_noise(noise, means, diag_s, reg_covar)


def em_step(
    x: np.ndarray,
    resp: np.ndarray,
    loadings: np.ndarray,
    noise_var: np.ndarray,
    *,
    isotropic: bool = False,
    reg_covar: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One EM update of every factor analyzer from the data, in ``O(N K D d)``.

    The path for many features, where the ``D x D`` scatters of
    ``m_step_from_moments`` cost more than they save. With the responsibilities
    fixed, the means are the weighted means (the exact maximizer for any
    covariance), then ``(Lambda, Psi)`` take one EM step on the factors for the
    weighted scatter ``S_k`` about the new means (Ghahramani & Hinton):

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
        Added to the diagonal of the weighted scatter (eq. 2.1.2).

    Returns
    -------
    nk : ndarray of shape (K,)
        Soft counts.
    means : ndarray of shape (K, D)
    loadings : ndarray of shape (K, D, d)
    noise_var : ndarray of shape (K, D)
    """
    nk, means, diff = _centred(x, resp)
    inv_chol, _ = _inner_factor(loadings, noise_var)
    post_cov = np.swapaxes(inv_chol, -1, -2) @ inv_chol  # M^{-1}, (K, d, d)
    beta = post_cov @ np.swapaxes(loadings / noise_var[..., None], -1, -2)
    factors = diff @ np.swapaxes(beta, -1, -2)  # E[x | y_n], (K, N, d)
    weighted = factors * resp.T[:, :, None]
    # S + reg I (eq. 2.1.2, on the scatter this step computed, as in
    # m_step_from_moments): S beta^T gains reg beta^T, beta S beta^T reg beta beta^T.
    beta_t = np.swapaxes(beta, -1, -2)
    s_beta = np.swapaxes(diff, -1, -2) @ weighted / nk[:, None, None]
    s_beta += reg_covar * beta_t
    b_s_b = np.swapaxes(factors, -1, -2) @ weighted / nk[:, None, None]
    b_s_b += reg_covar * (beta @ beta_t)
    # Lambda' = S beta^T A^{-1} with A = M^{-1} + beta S beta^T symmetric.
    new_loadings = np.swapaxes(
        np.linalg.solve(post_cov + b_s_b, np.swapaxes(s_beta, -1, -2)), -1, -2
    )
    diag_s = np.einsum("nk,knd->kd", resp, diff * diff) / nk[:, None]
    # diag(Lambda' beta S)_j = sum_i Lambda'_{ji} (S beta^T)_{ji}.
    residual = diag_s + reg_covar - np.einsum("kdi,kdi->kd", new_loadings, s_beta)
    if isotropic:
        residual = np.repeat(
            residual.mean(axis=-1, keepdims=True), residual.shape[-1], axis=-1
        )
    return nk, means, new_loadings, _check_noise(residual, means, diag_s, reg_covar)


# Up to this many features the M-step works on the D x D scatters
# (m_step_from_moments); above it, on the data (em_step). Measured with K=5, d=4,
# N=1000 (benchmarks/bench_mfa.py, section 6): whole fits from the scatters took
# 0.75x (D=100) and 0.47x (D=200) the time of the data path, in 5 and 3 EM
# iterations against 95 and 100, to higher log-likelihoods. Larger D is untested:
# there the O(N K D^2) scatters and O(D^3) eigensolves per search step may cost
# more than the data path's extra iterations.
SCATTER_MAX_FEATURES = 200


def m_step(
    x: np.ndarray,
    resp: np.ndarray,
    loadings: np.ndarray,
    noise_var: np.ndarray,
    *,
    isotropic: bool = False,
    reg_covar: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The M-step of MFA: from the weighted moments, or from the data when D is large.

    Parameters
    ----------
    x : ndarray of shape (N, D)
    resp : ndarray of shape (N, K)
    loadings : ndarray of shape (K, D, d)
    noise_var : ndarray of shape (K, D)
    isotropic : bool, default=False
    reg_covar : float, default=0.0

    Returns
    -------
    nk, means, loadings, noise_var
        As in ``em_step``.
    """
    if x.shape[1] > SCATTER_MAX_FEATURES:
        return em_step(
            x, resp, loadings, noise_var, isotropic=isotropic, reg_covar=reg_covar
        )
    nk, means, scatter = weighted_moments(x, resp)
    return (
        nk,
        means,
        *m_step_from_moments(
            means,
            scatter,
            loadings,
            noise_var,
            isotropic=isotropic,
            reg_covar=reg_covar,
        ),
    )


def init_from_resp(
    x: np.ndarray,
    resp: np.ndarray,
    n_factors: int,
    *,
    isotropic: bool = False,
    reg_covar: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Parameters from responsibilities alone, for the first iteration.

    Each component gets the maximum-likelihood probabilistic PCA (``_ppca``) of
    its weighted scatter, or, for diagonal noise, of its standardized scatter
    ``R = D_s^{-1/2} S D_s^{-1/2}`` mapped back (so the start, like the fit, is
    the same at any scale of any feature), with the noise
    ``diag(S - Lambda Lambda^T)``, which is ``>= sigma^2 diag(U_d U_d^T) >= 0``.
    This forms the ``D x D`` scatters once, ``O(N K D^2)``, and extracts their
    ``d`` leading eigenpairs.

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
    nk, means, scatter = weighted_moments(x, resp)
    diag_s = np.diagonal(scatter, axis1=-2, axis2=-1)
    regularized = scatter + reg_covar * np.eye(x.shape[1])
    if isotropic:
        loadings, sigma2 = _ppca(regularized, n_factors)
        noise = np.repeat(sigma2[:, None], x.shape[1], axis=-1)
    else:
        reg_diag = diag_s + reg_covar
        root = np.sqrt(np.maximum(reg_diag, np.finfo(float).tiny))
        corr = regularized / root[:, :, None] / root[:, None, :]
        loadings = _ppca(corr, n_factors)[0] * root[..., None]
        noise = reg_diag - np.einsum("kdi,kdi->kd", loadings, loadings)
    return nk, means, loadings, _check_noise(noise, means, diag_s, reg_covar)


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
