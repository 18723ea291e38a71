"""Batched Gaussian algebra on stacked arrays.

Every function works on arrays with arbitrary leading (batch) axes: vectors are
``(..., D)`` and matrices ``(..., D, D)``. This module is the single source of the
Gaussian formulas used by the mixtures, GMR, the task-parameterized model and the
controllers; nothing here knows about estimators.

Numerical conventions (see DESIGN.md):

* Covariances are factorized with Cholesky, never inverted or ``det``-ed directly.
* ``inv_cholesky`` returns ``L^{-1}`` for ``Sigma = L L^T``. It is computed with a
  batched LU solve against the identity because numpy has no batched triangular
  solve and scipy's batched ``solve_triangular`` loops in Python (about 15x slower
  for ten 3x3 factors); LU with partial pivoting on a triangular matrix is backward
  stable, so nothing is lost.
* ``log|Sigma| = 2 sum(log(diag(L)))``.
"""

from __future__ import annotations

import math

import numpy as np

LOG_2PI = float(np.log(2.0 * np.pi))

__all__ = [
    "cholesky",
    "cholesky_with_inverse",
    "eigenvalue_floor",
    "information_factor",
    "inv_cholesky",
    "log_det_from_cholesky",
    "log_pdf",
    "log_pdf_from_inv_cholesky",
    "PIVOT_GUARD",
    "regression",
    "symmetrize",
    "tikhonov",
    "whitening_map",
]


def symmetrize(mat: np.ndarray) -> np.ndarray:
    """Return ``(M + M^T) / 2`` over the last two axes."""
    return 0.5 * (mat + np.swapaxes(mat, -1, -2))


def tikhonov(cov: np.ndarray, rho: float) -> np.ndarray:
    """Tikhonov regularization ``Sigma + rho I`` (report eq. 2.1.2).

    Parameters
    ----------
    cov : ndarray of shape (..., D, D)
    rho : float
        Non-negative value added to every diagonal entry.

    Returns
    -------
    ndarray of shape (..., D, D)
        A new array; ``cov`` is not modified.
    """
    out = np.array(cov, dtype=float, copy=True, order="C")
    if rho:
        d = out.shape[-1]
        out.reshape(out.shape[:-2] + (d * d,))[..., :: d + 1] += rho  # a view
    return out


def eigenvalue_floor(cov: np.ndarray, min_eigval: float) -> np.ndarray:
    """Raise every eigenvalue of ``cov`` to at least ``min_eigval`` (eq. 2.1.1).

    The report writes the floored matrix as ``V diag(max(lambda_i, lambda_min)^2)
    V^T``, which is consistent only when ``lambda_i`` denotes the square roots of
    the eigenvalues (standard deviations along the principal axes). Here the floor
    is stated directly on the eigenvalues (variances): ``Sigma <- V max(Lambda,
    min_eigval) V^T``.

    Parameters
    ----------
    cov : ndarray of shape (..., D, D)
        Symmetric matrices.
    min_eigval : float
        Smallest admissible eigenvalue, in the units of ``cov``.

    Returns
    -------
    ndarray of shape (..., D, D)
    """
    eigval, eigvec = np.linalg.eigh(symmetrize(np.asarray(cov, dtype=float)))
    eigval = np.maximum(eigval, min_eigval)
    return symmetrize((eigvec * eigval[..., None, :]) @ np.swapaxes(eigvec, -1, -2))


def cholesky(
    cov: np.ndarray, *, reg: float = 0.0, name: str = "covariance"
) -> np.ndarray:
    """Lower Cholesky factor of stacked SPD matrices, with an optional floor.

    Parameters
    ----------
    cov : ndarray of shape (..., D, D)
        Symmetric positive definite matrices.
    reg : float, default=0.0
        Tikhonov term added to the diagonal before factorizing (eq. 2.1.2).
    name : str, default="covariance"
        Name used in the error message.

    Returns
    -------
    L : ndarray of shape (..., D, D)
        Lower triangular with ``L @ L^T == cov + reg I``.

    Raises
    ------
    ValueError
        If any matrix is not finite or not positive definite.
    """
    cov = np.asarray(cov, dtype=float)
    if cov.ndim < 2 or cov.shape[-1] != cov.shape[-2]:
        raise ValueError(
            f"{name} must have shape (..., D, D) with square last axes; "
            f"got shape {cov.shape}."
        )
    if not np.isfinite(cov).all():
        raise ValueError(f"{name} contains NaN or infinite values.")
    if reg:
        cov = tikhonov(cov, reg)
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ValueError(
            f"{name} is not symmetric positive definite; increase the "
            "regularization (reg_covar) or check the data for degenerate columns."
        ) from None
    if (
        not np.isfinite(chol).all()
        or (np.diagonal(chol, axis1=-2, axis2=-1) <= 0).any()
    ):
        raise ValueError(f"{name} is not symmetric positive definite.")
    return chol


def inv_cholesky(chol: np.ndarray) -> np.ndarray:
    """Inverse ``L^{-1}`` of stacked lower-triangular Cholesky factors.

    Parameters
    ----------
    chol : ndarray of shape (..., D, D)

    Returns
    -------
    ndarray of shape (..., D, D)
        Lower triangular; ``Sigma^{-1} = L^{-T} L^{-1}``.
    """
    d = chol.shape[-1]
    eye = np.broadcast_to(np.eye(d), chol.shape)
    return np.tril(np.linalg.solve(chol, eye))


def log_det_from_cholesky(chol: np.ndarray) -> np.ndarray:
    """``log|Sigma|`` from its Cholesky factor, shape ``(...)``."""
    return 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(axis=-1)


def log_pdf_from_inv_cholesky(
    x: np.ndarray, mean: np.ndarray, inv_chol: np.ndarray, log_det: np.ndarray
) -> np.ndarray:
    """Gaussian log-density from a precomputed inverse Cholesky factor (eq. 2.0.3).

    Parameters
    ----------
    x : ndarray of shape (..., N, D)
        Points; the leading axes broadcast with those of ``mean``.
    mean : ndarray of shape (..., D)
    inv_chol : ndarray of shape (..., D, D)
        ``L^{-1}`` where ``Sigma = L L^T``.
    log_det : ndarray of shape (...)
        ``log|Sigma|``.

    Returns
    -------
    ndarray of shape (..., N)
    """
    d = x.shape[-1]
    diff = x - mean[..., None, :]
    z = diff @ np.swapaxes(inv_chol, -1, -2)
    maha = np.einsum("...ni,...ni->...n", z, z)
    return -0.5 * (maha + log_det[..., None] + d * LOG_2PI)


def log_pdf(x: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Gaussian log-density ``log N(x | mean, cov)`` (eq. 2.0.3).

    Parameters
    ----------
    x : ndarray of shape (..., N, D)
    mean : ndarray of shape (..., D)
    cov : ndarray of shape (..., D, D)

    Returns
    -------
    ndarray of shape (..., N)
    """
    chol = cholesky(cov)
    return log_pdf_from_inv_cholesky(
        np.asarray(x, dtype=float),
        np.asarray(mean, dtype=float),
        inv_cholesky(chol),
        log_det_from_cholesky(chol),
    )


def regression(
    mean: np.ndarray,
    cov: np.ndarray,
    in_idx: np.ndarray,
    out_idx: np.ndarray,
    *,
    reg: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Linear-Gaussian form of conditioning, eq. 3.1.1-3.1.3.

    ``p(x_O | x_I) = N(A x_I + b, S)`` with ``A = Sigma_OI Sigma_I^{-1}``,
    ``b = mu_O - A mu_I`` and the Schur complement
    ``S = Sigma_O - Sigma_OI Sigma_I^{-1} Sigma_IO``.

    Parameters
    ----------
    mean : ndarray of shape (..., D)
    cov : ndarray of shape (..., D, D)
    in_idx, out_idx : sequence of int
        Disjoint index sets of the conditioning and predicted coordinates.
    reg : float, default=0.0
        Tikhonov term added to ``Sigma_I`` before factorizing it.

    Returns
    -------
    A : ndarray of shape (..., D_out, D_in)
    b : ndarray of shape (..., D_out)
    cond_cov : ndarray of shape (..., D_out, D_out)
    chol_in : ndarray of shape (..., D_in, D_in)
        Cholesky factor of the (regularized) input marginal ``Sigma_I``.
    """
    in_idx = np.asarray(in_idx, dtype=np.intp)
    out_idx = np.asarray(out_idx, dtype=np.intp)
    s_ii = cov[..., in_idx[:, None], in_idx]
    s_oi = cov[..., out_idx[:, None], in_idx]
    s_oo = cov[..., out_idx[:, None], out_idx]
    chol_in = cholesky(s_ii, reg=reg, name="input marginal covariance")
    inv_l = inv_cholesky(chol_in)
    # W = Sigma_OI L^{-T}, so A = W L^{-1} and Sigma_OI Sigma_I^{-1} Sigma_IO = W W^T.
    w = s_oi @ np.swapaxes(inv_l, -1, -2)
    a = w @ inv_l
    b = mean[..., out_idx] - np.einsum("...oi,...i->...o", a, mean[..., in_idx])
    cond_cov = symmetrize(s_oo - w @ np.swapaxes(w, -1, -2))
    return a, b, cond_cov, chol_in


def whitening_map(mean: np.ndarray, inv_chol: np.ndarray) -> np.ndarray:
    """The affine map ``[L^{-1}, -L^{-1} mu]`` that whitens ``N(mu, L L^T)``.

    ``z = W [x; 1] = L^{-1} (x - mu)`` is standard normal: ``W`` is the Gaussian
    in square-root information form (precision ``W_x^T W_x``). Pushed through a
    homogeneous map ``[x; 1] -> G [x; 1]`` the Gaussian's whitening map is
    ``W G^{-1}`` (eq. 6.0.5), and the whitening maps of several Gaussians
    stacked along the rows are their product (eq. 6.0.6), factorized by
    :func:`information_factor`.

    Parameters
    ----------
    mean : ndarray of shape (..., D)
    inv_chol : ndarray of shape (..., D, D)
        ``L^{-1}`` where ``Sigma = L L^T`` (any ``R`` with ``R^T R =
        Sigma^{-1}`` will do).

    Returns
    -------
    ndarray of shape (..., D, D + 1)
    """
    d = mean.shape[-1]
    lead = np.broadcast_shapes(mean.shape[:-1], inv_chol.shape[:-2])
    out = np.empty(lead + (d, d + 1))
    out[..., :d] = inv_chol
    np.matmul(inv_chol, -mean[..., None], out=out[..., d:])
    return out


# Square-root factors up to this magnitude are representable: their squares,
# the precisions and covariances, stay below ~1e300.
_ROOT_LIMIT = 1e150
# Added to the squared norm rho of the whitened means (dimensionless) before the
# factorization, so that its pivot rho - |L^{-1} xi|^2 (a least-squares
# residual, zero for one frame) stays positive despite the rounding of rho. A
# square (1e8 ** 2), so that a row [0, ..., 0, 1e8] of the whitening maps adds
# it exactly.
PIVOT_GUARD = 1e16


def information_factor(
    rows: np.ndarray, *, guarded: bool = False, name: str = "product of Gaussians"
) -> np.ndarray:
    """Cholesky factor of the Gaussian whose whitening map is ``rows`` (eq. 6.0.6).

    ``rows`` are the stacked whitening maps of one or more Gaussians
    (:func:`whitening_map`): the exponent of their product is ``|B [g; 1]|^2 =
    [g; 1]^T B^T B [g; 1]``, and ``B^T B = [[Lambda, -xi], [-xi^T, rho]]``
    holds the summed precision ``Lambda`` and information ``xi = Lambda mu`` of
    the product. One LAPACK call factorizes it augmented by the rows ``-[I_D,
    0]`` (the comment above :func:`cholesky_with_inverse`, with ``J`` negated):
    the factor then holds ``L`` (``Lambda = L L^T``), the whitened mean ``L^T
    mu`` (negated, in its row ``D``: ``L s = -xi``) and ``-L^{-T}`` (its last
    ``D`` rows), one array whose consecutive rows serve GMR
    (:func:`skpbd._gmr.precompute_information`). ``rho`` is raised by a guard
    first, which keeps its pivot positive whatever the rounding (up to ``rho ~
    1e31``; beyond, the separate calls take over) and changes none of these.

    Parameters
    ----------
    rows : ndarray of shape (..., R, D + 1)
        ``R >= D`` stacked rows ``[B_x, b]``.
    guarded : bool, default=False
        The rows hold the guard already, as a row ``[0, ..., 0,
        sqrt(PIVOT_GUARD)]`` (one product fewer for a caller that builds the
        rows by one).
    name : str, default="product of Gaussians"
        Name used in error messages.

    Returns
    -------
    factor : ndarray of shape (..., 2 D + 1, D)
        Its first ``D`` rows the lower triangular ``L`` with ``L L^T =
        Lambda``; row ``D`` ``-w^T = -mu^T L``, ``mu`` the product's mean; the
        last ``D`` rows ``-L^{-T}`` (upper triangular): the product's
        covariance is ``L^{-T} L^{-1}``, its mean ``L^{-T} w``. A view.

    Raises
    ------
    ValueError
        If the product is not positive definite or its factors are not
        representable (entries beyond about 1e150, whose squares overflow).
    """
    d = rows.shape[-1] - 1
    template = _augmented_template(d + 1, d, sign=-1.0)
    aug = np.empty(rows.shape[:-2] + template.shape)
    aug[...] = template
    np.matmul(rows.swapaxes(-1, -2), rows, out=aug[..., : d + 1, : d + 1])
    if not guarded:
        aug[..., d, d] += PIVOT_GUARD
    try:
        full = np.linalg.cholesky(aug)
    except np.linalg.LinAlgError:
        full = None
    # L, the whitened mean and L^{-T}: representable if below _ROOT_LIMIT (NaN
    # fails both tests); the trailing block, below sqrt(_AUGMENT_SCALE), is
    # tested with them (a contiguous reduction is 5x faster than one of the
    # leading columns). Not a dot product: tiny entries (data at scales below
    # ~1e-50) would square to subnormals, 100x slower.
    if full is not None and full.max() < _ROOT_LIMIT > -full.min():
        return full[..., :d]
    # A failed or doubtful factorization: the precise error, or the same
    # factors from separate calls (the augmented rows fail for covariances
    # beyond _AUGMENT_SCALE).
    chol = cholesky(aug[..., :d, :d], name=name)
    inv_t = inv_cholesky(chol).swapaxes(-1, -2)
    # The row -w^T = -xi^T L^{-T}, and xi is minus the last column.
    factor = np.concatenate([chol, aug[..., None, d, :d] @ inv_t, -inv_t], axis=-2)
    if not np.abs(factor).max() < _ROOT_LIMIT:
        raise ValueError(
            f"{name}: its precision or covariance is not representable in "
            "floating point (square-root factors beyond 1e150)."
        )
    return factor


# ----------------------------------------------------------------------------
# Low-overhead factorizations for hot loops (EM iterations, control ticks).
#
# The Cholesky factorization of the augmented matrix
#     [[S, J^T], [J, c I_m]],  J = [I_m, 0] of shape (m, n),
# is [[L, 0], [J L^{-T}, Y]] with L L^T = S: its block below L holds the first m
# rows of L^{-T}, obtained by the forward substitution that the factorization
# performs anyway (as accurate as a triangular solve, and exactly zero below the
# diagonal), so one LAPACK call gives a factor and its inverse. ``c`` only has to
# keep the trailing block ``c I - J S^{-1} J^T`` positive definite; the columns of
# interest do not depend on it. numpy's linalg wrappers cost a few microseconds of
# argument handling per call, many times the LAPACK work on small matrices, which
# makes one call instead of two worth it.

_AUGMENT_SCALE = 1e200
_AUGMENTED: dict[tuple[int, int, float], np.ndarray] = {}


def _augmented_template(n: int, m: int, sign: float = 1.0) -> np.ndarray:
    """``[[0, J^T], [J, c I_m]]`` of shape (n + m, n + m), read-only and shared.

    Copy it, write an SPD ``S`` (n, n) into the leading block and factorize: see
    the comment above :func:`cholesky_with_inverse`. ``J = sign [I_m, 0]``; the
    block below the factor is then ``sign`` times the rows of ``L^{-T}``.
    """
    key = (n, m, sign)
    if key not in _AUGMENTED:
        template = np.zeros((n + m, n + m))
        template[n:, :m] = sign * np.eye(m)
        template[:m, n:] = sign * np.eye(m)
        template[n:, n:] = _AUGMENT_SCALE * np.eye(m)
        template.flags.writeable = False
        _AUGMENTED[key] = template
    return _AUGMENTED[key]


def cholesky_with_inverse(
    cov: np.ndarray, *, name: str = "covariance"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``L``, ``L^{-T}`` and ``log|Sigma|`` of stacked SPD matrices, one LAPACK call.

    The fast counterpart of :func:`cholesky` + :func:`inv_cholesky` +
    :func:`log_det_from_cholesky` for validated float arrays: one Cholesky
    factorization of the augmented matrix ``[[Sigma, I], [I, c I]]`` (see the
    comment above) and one finiteness test of the log-determinants. Anything
    suspicious (a failed factorization, a non-finite log-determinant) is
    re-examined by :func:`cholesky`, which raises the precise error.

    Parameters
    ----------
    cov : ndarray of shape (..., D, D)
        Symmetric positive definite matrices (float64); as in LAPACK, only the
        lower triangle is read.
    name : str, default="covariance"
        Name used in error messages.

    Returns
    -------
    chol : ndarray of shape (..., D, D)
        Lower triangular, ``chol @ chol^T == cov`` (a view).
    inv_chol_t : ndarray of shape (..., D, D)
        ``L^{-T}``, upper triangular (exact zeros below the diagonal; a view): the
        precision's factor, ``Sigma^{-1} = L^{-T} L^{-1}``.
    log_det : ndarray of shape (...)
        ``log|Sigma|``.

    Raises
    ------
    ValueError
        If a matrix is not finite or not positive definite.
    """
    d = cov.shape[-1]
    lead = cov.shape[:-2]
    template = _augmented_template(d, d)
    aug = np.empty(lead + template.shape)
    aug[...] = template
    aug[..., :d, :d] = cov
    try:
        factor = np.linalg.cholesky(aug)
    except np.linalg.LinAlgError:
        factor = None
    if factor is not None:
        # The pivots are positive after a successful factorization, so the
        # log-determinants are finite unless an entry overflowed or was infinite.
        step = 2 * d + 1  # the diagonal of the leading block, as a strided view
        pivots = factor.reshape(lead + (4 * d * d,))[..., : d * step : step]
        log_det = 2.0 * np.add.reduce(np.log(pivots), axis=-1)
        if math.isfinite(np.add.reduce(log_det, axis=None)):
            return factor[..., :d, :d], factor[..., d:, :d], log_det
    chol = cholesky(cov, name=name)  # raises with the precise message
    return chol, np.swapaxes(inv_cholesky(chol), -1, -2), log_det_from_cholesky(chol)
