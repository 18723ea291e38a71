"""Gaussian mixture regression: conditioning a mixture on any set of columns.

The per-component regressions (eq. 3.1.1-3.1.3) are computed once per model and
split by :func:`precompute`; queries then only cost the input weights and a few
batched products:

* log-domain input weights ``log h_i(x)`` (eq. 3.0.5), normalized with a
  log-sum-exp so that a query far from every component still gets finite weights;
* component means ``mu_i^O(x) = A_i x + b_i`` (eq. 3.0.3) and covariances
  ``Sigma_i^O`` (eq. 3.0.4);
* the moment-matched mean (eq. 3.0.8) and covariance (eq. 3.0.14), the latter in
  the centred form of the law of total covariance,
  ``sum_i h_i Sigma_i^O + sum_i h_i (mu_i^O - mu)(mu_i^O - mu)^T``, which equals
  eq. 3.0.14 algebraically but does not subtract two large numbers.

Terms may carry a leading query axis ``(N, K, ...)`` (one mixture per query, as in
the task-parameterized model with moving frames); queries are then matched to the
mixtures row by row.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import _gauss

__all__ = [
    "GMRTerms",
    "conditional_mixture",
    "log_input_weights",
    "moments",
    "precompute",
]


class GMRTerms(NamedTuple):
    """Everything GMR needs about one mixture and one input/output split.

    Shapes are given without the optional leading query axis ``N``.

    Attributes
    ----------
    log_weights : ndarray of shape (K,)
    mean_in : ndarray of shape (K, D_in)
    inv_chol_in : ndarray of shape (K, D_in, D_in)
        Inverse Cholesky factor of the input marginals ``Sigma_i^I``.
    log_det_in : ndarray of shape (K,)
    slope : ndarray of shape (K, D_out, D_in)
        ``A_i = Sigma_i^OI (Sigma_i^I)^{-1}`` (eq. 3.1.17).
    offset : ndarray of shape (K, D_out)
        ``b_i = mu_i^O - A_i mu_i^I`` (eq. 3.1.18).
    cond_cov : ndarray of shape (K, D_out, D_out)
        Schur complements (eq. 3.0.4).
    """

    log_weights: np.ndarray
    mean_in: np.ndarray
    inv_chol_in: np.ndarray
    log_det_in: np.ndarray
    slope: np.ndarray
    offset: np.ndarray
    cond_cov: np.ndarray


def precompute(
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    in_idx,
    out_idx,
) -> GMRTerms:
    """Precompute the GMR terms of a mixture for one input/output split.

    Parameters
    ----------
    weights : ndarray of shape (..., K)
    means : ndarray of shape (..., K, D)
    covariances : ndarray of shape (..., K, D, D)
    in_idx, out_idx : sequence of int
        Disjoint column indices of the inputs and outputs.

    Returns
    -------
    GMRTerms
    """
    in_idx = np.asarray(in_idx, dtype=np.intp)
    out_idx = np.asarray(out_idx, dtype=np.intp)
    slope, offset, cond_cov, chol_in = _gauss.regression(
        means, covariances, in_idx, out_idx
    )
    with np.errstate(divide="ignore"):
        log_weights = np.log(weights)
    return GMRTerms(
        log_weights=log_weights,
        mean_in=np.ascontiguousarray(means[..., in_idx]),
        inv_chol_in=_gauss.inv_cholesky(chol_in),
        log_det_in=_gauss.log_det_from_cholesky(chol_in),
        slope=slope,
        offset=offset,
        cond_cov=cond_cov,
    )


def _per_query(terms: GMRTerms) -> bool:
    return terms.mean_in.ndim == 3


def _log_joint_t(terms: GMRTerms, x_in: np.ndarray) -> np.ndarray:
    """``log pi_i + log N(x | mu_i^I, Sigma_i^I)`` with the query axis last, (K, N).

    One matrix product gives every component's whitened input,
    ``L_i^{-1} x - L_i^{-1} mu_i^I``.
    """
    n, d_in = x_in.shape
    inv_l = terms.inv_chol_in
    if _per_query(terms):
        diff = x_in[:, None, :] - terms.mean_in  # (N, K, D_in)
        z = np.einsum("nkij,nkj->nki", inv_l, diff)
        maha = np.einsum("nki,nki->kn", z, z)
        log_det = terms.log_det_in.T
        log_w = terms.log_weights.T
    else:
        k = inv_l.shape[0]
        proj = inv_l.reshape(k * d_in, d_in) @ x_in.T  # (K * D_in, N)
        proj -= np.einsum("kij,kj->ki", inv_l, terms.mean_in).reshape(-1, 1)
        np.square(proj, out=proj)
        maha = np.add.reduce(proj.reshape(k, d_in, n), axis=1)
        log_det = terms.log_det_in[:, None]
        log_w = terms.log_weights[:, None]
    return log_w - 0.5 * (maha + log_det + d_in * _gauss.LOG_2PI)


def _normalize_t(log_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalize (K, N) log-weights over components, in the log domain."""
    peak = log_p.max(axis=0)
    # A query far from every component still has a finite peak; all -inf only
    # happens for zero-weight mixtures, which the estimators never produce.
    peak = np.where(np.isfinite(peak), peak, 0.0)
    total = np.log(np.exp(log_p - peak).sum(axis=0)) + peak
    return log_p - total, total


def log_input_weights(
    terms: GMRTerms, x_in: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Normalized log input weights ``log h_i(x)`` (eq. 3.0.5).

    Parameters
    ----------
    terms : GMRTerms
    x_in : ndarray of shape (N, D_in)

    Returns
    -------
    log_h : ndarray of shape (N, K)
        Rows sum to one in the linear domain.
    log_marginal : ndarray of shape (N,)
        ``log p(x_in)`` under the input marginal of the mixture.
    """
    log_h, total = _normalize_t(_log_joint_t(terms, x_in))
    return log_h.T, total


def _component_means_t(terms: GMRTerms, x_in: np.ndarray) -> np.ndarray:
    """``mu_i^O(x) = A_i x + b_i`` (eq. 3.0.3), query axis last: (K, D_out, N)."""
    if _per_query(terms):
        mu = np.einsum("nkoi,ni->nko", terms.slope, x_in) + terms.offset
        return np.moveaxis(mu, 0, -1)
    k, d_out, d_in = terms.slope.shape
    mu = terms.slope.reshape(k * d_out, d_in) @ x_in.T
    mu += terms.offset.reshape(-1, 1)
    return mu.reshape(k, d_out, -1)


def conditional_mixture(
    terms: GMRTerms, x_in: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The full conditional mixture ``p(x_O | x_I)`` (eq. 3.0.7).

    Returns
    -------
    weights : ndarray of shape (N, K)
    means : ndarray of shape (N, K, D_out)
    covariances : ndarray of shape (K, D_out, D_out) or (N, K, D_out, D_out)
        The Schur complements; they do not depend on the query unless the terms
        carry a query axis.
    """
    log_h, _ = _normalize_t(_log_joint_t(terms, x_in))
    means = np.moveaxis(_component_means_t(terms, x_in), -1, 0)
    return np.exp(log_h).T, means, terms.cond_cov


def moments(
    terms: GMRTerms, x_in: np.ndarray, return_cov: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """Moment-matched GMR mean (eq. 3.0.8) and covariance (eq. 3.0.14).

    Parameters
    ----------
    terms : GMRTerms
    x_in : ndarray of shape (N, D_in)
    return_cov : bool, default=True

    Returns
    -------
    mean : ndarray of shape (N, D_out)
    cov : ndarray of shape (N, D_out, D_out) or None
    """
    if not _per_query(terms):
        return moments_batch(row_terms(terms), x_in, return_cov)
    log_h, _ = _normalize_t(_log_joint_t(terms, x_in))
    h = np.exp(log_h)  # (K, N)
    mu = _component_means_t(terms, x_in)  # (K, D_out, N)
    k, d_out, n = mu.shape
    mean = np.einsum("kn,kon->on", h, mu)
    if not return_cov:
        return mean.T, None
    within = np.einsum("kn,nkq->qn", h, terms.cond_cov.reshape(n, k, d_out * d_out))
    dev = mu - mean
    between = np.einsum("kin,kjn->ijn", dev * h[:, None, :], dev)
    cov = within.reshape(d_out, d_out, n) + between
    return mean.T, np.ascontiguousarray(_gauss.symmetrize(np.moveaxis(cov, -1, 0)))


class RowTerms(NamedTuple):
    """GMR terms stacked for one matrix product per query or block of queries.

    Attributes
    ----------
    stacked : ndarray of shape (K * D_in + K * D_out, D_in)
        ``L_i^{-1} / sqrt(2)`` for every component, then the slopes ``A_i``, so
        that one matrix-vector product gives the whitened inputs and the
        component means.
    stacked_offset : ndarray of shape (K * D_in + K * D_out,)
        ``-L_i^{-1} mu_i^I / sqrt(2)``, then the offsets ``b_i``.
    log_const : ndarray of shape (K,)
        ``log pi_i - (log|Sigma_i^I| + D_in log 2 pi) / 2``.
    cond_cov : ndarray of shape (K, D_out * D_out)
    n_whitened : int
        ``K * D_in``, where the means start in ``stacked``.
    reference : ndarray of shape (D_out,)
        A typical output (the average component mean), subtracted before the
        moments are accumulated so that they stay small.
    poly : ndarray of shape (K, F * (D_out + D_out**2))
        Coefficients of the first and second moments about ``reference`` as
        polynomials in the query (see :func:`moments_batch`), ``F = 1 + D_in +
        D_in (D_in + 1) / 2`` monomials.
    """

    stacked: np.ndarray
    stacked_offset: np.ndarray
    log_const: np.ndarray
    cond_cov: np.ndarray
    n_whitened: int
    reference: np.ndarray
    poly: np.ndarray


def _monomials(x: np.ndarray) -> np.ndarray:
    """``[1, x_i, x_i x_j (i <= j)]`` per query: (F, B) for x of shape (D_in, B)."""
    i, j = np.triu_indices(x.shape[0])
    return np.vstack([np.ones((1, x.shape[1])), x, x[i] * x[j]])


def _moment_polynomials(slope, offset, cond_cov) -> np.ndarray:
    """Coefficients of ``mu_i(x) - c`` and ``S_i + (mu_i(x) - c)(mu_i(x) - c)^T``.

    With ``mu_i(x) = A_i x + b'_i`` (eq. 3.0.3, ``b'_i = b_i - c``), both are
    polynomials in ``x`` of degree 1 and 2: the constant term is
    ``[b'_i, S_i + b'_i b'_i^T]``, the term in ``x_p`` is
    ``[a_p, a_p b'^T + b' a_p^T]`` (``a_p`` the p-th column of ``A_i``), and the
    term in ``x_p x_q`` is ``[0, a_p a_q^T + a_q a_p^T]`` (``a_p a_p^T`` when
    p = q).

    Returns
    -------
    ndarray of shape (K, F * (D_out + D_out**2))
    """
    k, d_out, d_in = slope.shape
    e = d_out + d_out * d_out
    p_idx, q_idx = np.triu_indices(d_in)
    coef = np.zeros((k, 1 + d_in + len(p_idx), e))
    outer = offset[:, :, None] * offset[:, None, :]
    coef[:, 0, :d_out] = offset
    coef[:, 0, d_out:] = (cond_cov.reshape(k, d_out, d_out) + outer).reshape(k, -1)
    for p in range(d_in):
        a = slope[:, :, p]
        cross = a[:, :, None] * offset[:, None, :]
        coef[:, 1 + p, :d_out] = a
        coef[:, 1 + p, d_out:] = (cross + np.swapaxes(cross, 1, 2)).reshape(k, -1)
    for f, (p, q) in enumerate(zip(p_idx, q_idx, strict=True)):
        ap, aq = slope[:, :, p], slope[:, :, q]
        pair = ap[:, :, None] * aq[:, None, :]
        if p != q:
            pair = pair + np.swapaxes(pair, 1, 2)
        coef[:, 1 + d_in + f, d_out:] = pair.reshape(k, -1)
    return coef.reshape(k, -1)


def pack_row_terms(
    *,
    whiten: np.ndarray,
    whitened_mean: np.ndarray,
    log_const: np.ndarray,
    slope: np.ndarray,
    offset: np.ndarray,
    cond_cov: np.ndarray,
) -> RowTerms:
    """Pack per-component pieces into :class:`RowTerms`.

    Parameters
    ----------
    whiten : ndarray of shape (K * D_in, D_in)
        Stacked ``W_i``, any invertible factor with ``W_i^T W_i`` the input
        precision (``L_i^{-1}`` for the Cholesky factor ``L_i``).
    whitened_mean : ndarray of shape (K * D_in,)
        Stacked ``W_i mu_i^I``.
    log_const : ndarray of shape (K,)
        ``log pi_i - (log|Sigma_i^I| + D_in log 2 pi) / 2``.
    slope : ndarray of shape (K * D_out, D_in)
    offset : ndarray of shape (K * D_out,)
    cond_cov : ndarray of shape (K, D_out * D_out)
    """
    k = log_const.shape[0]
    d_in = whiten.shape[1]
    d_out = slope.shape[0] // k
    a = slope.reshape(k, d_out, d_in)
    b = offset.reshape(k, d_out)
    mean_in = np.linalg.solve(
        whiten.reshape(k, d_in, d_in), whitened_mean.reshape(k, d_in, 1)
    )[..., 0]
    reference = (np.einsum("koi,ki->ko", a, mean_in) + b).mean(axis=0)
    half = np.sqrt(0.5)
    return RowTerms(
        stacked=np.vstack([whiten * half, slope]),
        stacked_offset=np.concatenate([-half * whitened_mean, offset]),
        log_const=log_const,
        cond_cov=cond_cov,
        n_whitened=whiten.shape[0],
        reference=reference,
        poly=_moment_polynomials(a, b - reference, cond_cov),
    )


def row_terms(terms: GMRTerms) -> RowTerms:
    """Stack mixture-level GMR terms for :func:`moments_batch` / :func:`moments_row`."""
    k, d_out, d_in = terms.slope.shape
    return pack_row_terms(
        whiten=terms.inv_chol_in.reshape(k * d_in, d_in),
        whitened_mean=np.einsum("kij,kj->ki", terms.inv_chol_in, terms.mean_in).ravel(),
        log_const=terms.log_weights - 0.5 * (terms.log_det_in + d_in * _gauss.LOG_2PI),
        slope=terms.slope.reshape(k * d_out, d_in),
        offset=terms.offset.ravel(),
        cond_cov=terms.cond_cov.reshape(k, d_out * d_out),
    )


# Elements of the (K * (D_in + D_out), block) arrays of one block of queries.
_BLOCK_ELEMENTS = 2**16
# Above this ratio of |mean - reference|^2 to the trace of the covariance, the
# moment polynomials could lose more than ~1e-10 relative accuracy to
# cancellation; such queries are recomputed in the centred form.
_CANCELLATION_LIMIT = 1e5


def moments_batch(
    rt: RowTerms, x_in: np.ndarray, return_cov: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`moments` for a batch of queries, in cache-sized blocks.

    Per block, one matrix product gives the whitened inputs and the component
    means (eq. 3.0.3), and the weights are normalized in the log domain
    (eq. 3.0.5). Because every component mean is affine in the query, the sums
    ``sum_i h_i (mu_i - c)`` and ``sum_i h_i (S_i + (mu_i - c)(mu_i - c)^T)``
    are polynomials in ``x`` whose coefficients are weighted by ``h``: one more
    matrix product (weights times :attr:`RowTerms.poly`) and a contraction with
    the monomials of ``x`` give the mean (eq. 3.0.8) and the covariance (eq.
    3.0.14, about the reference ``c``). Where the covariance is small against
    the squared distance of the mean from ``c`` (cancellation), the query is
    recomputed in the centred form ``sum_i h_i (S_i + d_i d_i^T)``,
    ``d_i = mu_i - mean``.

    Parameters
    ----------
    rt : RowTerms
    x_in : ndarray of shape (N, D_in)
    return_cov : bool, default=True

    Returns
    -------
    mean : ndarray of shape (N, D_out)
    cov : ndarray of shape (N, D_out, D_out) or None
    """
    n, d_in = x_in.shape
    k = rt.log_const.shape[0]
    nw = rt.n_whitened
    d_out = rt.reference.shape[0]
    coef = np.hstack([rt.stacked, rt.stacked_offset[:, None]])
    x_t = np.empty((d_in + 1, n))
    x_t[:d_in] = x_in.T
    x_t[d_in] = 1.0
    log_const = rt.log_const[:, None]
    mean_out = np.empty((n, d_out))
    cov_out = np.empty((n, d_out, d_out)) if return_cov else None
    n_mono = rt.poly.shape[1] // (d_out + d_out * d_out)
    step = max(64, _BLOCK_ELEMENTS // coef.shape[0])
    for start in range(0, n, step):
        cols = slice(start, start + step)
        v = coef @ x_t[:, cols]
        z = v[:nw]
        z *= z
        if nw == k:  # one input column
            log_p = np.subtract(log_const, z, out=z)
        else:
            log_p = log_const - z.reshape(k, d_in, -1).sum(axis=1)
        peak = log_p.max(axis=0)
        log_p -= peak
        np.maximum(log_p, -700.0, out=log_p)  # exp's subnormal path is slow
        h = np.exp(log_p, out=log_p)
        h /= h.sum(axis=0)
        weighted = (h.T @ rt.poly).reshape(-1, n_mono, d_out + d_out * d_out)
        moments = np.einsum("fb,bfe->be", _monomials(x_t[:d_in, cols]), weighted)
        d = moments[:, :d_out]
        mean_out[cols] = d + rt.reference
        if not return_cov:
            continue
        cov = moments[:, d_out:].reshape(-1, d_out, d_out)
        cov -= d[:, :, None] * d[:, None, :]
        cov += np.swapaxes(cov, 1, 2)
        cov *= 0.5
        spread = np.einsum("bii->b", cov)
        bad = np.flatnonzero(~((d * d).sum(axis=1) < _CANCELLATION_LIMIT * spread))
        if bad.size:
            cov[bad] = _centred_cov(
                h[:, bad], v[nw:].reshape(k, d_out, -1)[:, :, bad], rt
            )
        cov_out[cols] = cov
    return mean_out, cov_out


def _centred_cov(h: np.ndarray, mu: np.ndarray, rt: RowTerms) -> np.ndarray:
    """Eq. 3.0.14 as ``sum_i h_i (S_i + d_i d_i^T)``, ``d_i = mu_i - mean``.

    ``h`` (K, B) and ``mu`` (K, D_out, B); returns (B, D_out, D_out).
    """
    d_out = mu.shape[1]
    mean = np.einsum("kb,kob->ob", h, mu)
    dev = mu - mean
    cov = np.einsum("kib,kjb->bij", dev * h[:, None, :], dev)
    cov += (h.T @ rt.cond_cov).reshape(-1, d_out, d_out)
    return _gauss.symmetrize(cov)


def moments_row(rt: RowTerms, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GMR mean and covariance for one query, the same formulas as :func:`moments`.

    Written for the smallest number of numpy calls (about fifteen): a robot calls
    it once per control tick.

    Parameters
    ----------
    rt : RowTerms
    x : ndarray of shape (D_in,)

    Returns
    -------
    mean : ndarray of shape (D_out,)
    cov : ndarray of shape (D_out, D_out)
    """
    k = rt.log_const.shape[0]
    v = rt.stacked @ x
    v += rt.stacked_offset
    z = v[: rt.n_whitened]
    z *= z
    if rt.n_whitened == k:  # one input column
        log_p = rt.log_const - z
    else:
        log_p = rt.log_const - z.reshape(k, -1).sum(axis=1)
    h = np.exp(log_p - log_p.max())
    h /= h.sum()
    mu = v[rt.n_whitened :].reshape(k, -1)
    mean = h @ mu
    dev = mu - mean
    cov = (h @ rt.cond_cov).reshape(len(mean), -1) + (dev.T * h) @ dev
    return mean, cov
