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
from ._numeric import CANCELLATION_LIMIT, EXP_FLOOR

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
    if not return_cov:
        return np.einsum("kn,kon->no", h, mu), None
    within = np.einsum("kn,nkq->qn", h, terms.cond_cov.reshape(n, k, d_out * d_out))
    mean, cov = _centred_moments(h, mu, within)
    return mean.T, cov


def _centred_moments(
    h: np.ndarray, mu: np.ndarray, within: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 3.0.8 and eq. 3.0.14 in the centred form (law of total covariance).

    ``sum_i h_i S_i + sum_i h_i d_i d_i^T`` with ``d_i = mu_i - mean``, which does
    not subtract two large numbers.

    Parameters
    ----------
    h : ndarray of shape (K, B)
        Normalized weights.
    mu : ndarray of shape (K, D_out, B)
        Component means.
    within : ndarray of shape (D_out * D_out, B)
        ``sum_i h_i S_i`` per query, flattened.

    Returns
    -------
    mean : ndarray of shape (D_out, B)
    cov : ndarray of shape (B, D_out, D_out)
    """
    d_out = mu.shape[1]
    mean = np.einsum("kb,kob->ob", h, mu)
    dev = mu - mean
    cov = np.einsum("kib,kjb->bij", dev * h[:, None, :], dev)
    cov += within.T.reshape(-1, d_out, d_out)
    return mean, _gauss.symmetrize(cov)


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
    batch : BatchTerms or None
        The polynomial form used by :func:`moments_batch` (built on demand when
        None).
    """

    stacked: np.ndarray
    stacked_offset: np.ndarray
    log_const: np.ndarray
    cond_cov: np.ndarray
    n_whitened: int
    batch: BatchTerms | None = None


class BatchTerms(NamedTuple):
    """GMR of a batch as polynomials in the query (see :func:`moments_batch`).

    With ``u = x - input_reference`` and the monomials ``phi(u) = [1, u_p,
    u_p u_q (p <= q)]`` (F of them):

    Attributes
    ----------
    input_reference : ndarray of shape (D_in,)
        Average component input mean.
    output_reference : ndarray of shape (D_out,)
        Average component output mean.
    log_weights : ndarray of shape (K, F)
        ``log pi_i + log N(x | mu_i^I, Sigma_i^I) = log_weights @ phi(u)``.
    moments_t : ndarray of shape (F * E, K)
        With ``E = D_out + D_out (D_out + 1) / 2``: per monomial, the
        coefficients of ``mu_i(x) - c`` and of the upper triangle of
        ``S_i + (mu_i(x) - c)(mu_i(x) - c)^T`` (``c = output_reference``).
    pairs_in, pairs_out : tuple of ndarray
        Upper-triangle index pairs of the inputs (monomials) and outputs.
    diagonal : ndarray
        Rows of the variances among the ``E`` moments.
    """

    input_reference: np.ndarray
    output_reference: np.ndarray
    log_weights: np.ndarray
    moments_t: np.ndarray
    pairs_in: tuple[np.ndarray, np.ndarray]
    pairs_out: tuple[np.ndarray, np.ndarray]
    diagonal: np.ndarray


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
    half = np.sqrt(0.5)
    return RowTerms(
        stacked=np.vstack([whiten * half, slope]),
        stacked_offset=np.concatenate([-half * whitened_mean, offset]),
        log_const=log_const,
        cond_cov=cond_cov,
        n_whitened=whiten.shape[0],
    )


def row_terms(terms: GMRTerms) -> RowTerms:
    """Stack mixture-level GMR terms for :func:`moments_batch` / :func:`moments_row`."""
    k, d_out, d_in = terms.slope.shape
    rt = pack_row_terms(
        whiten=terms.inv_chol_in.reshape(k * d_in, d_in),
        whitened_mean=np.einsum("kij,kj->ki", terms.inv_chol_in, terms.mean_in).ravel(),
        log_const=terms.log_weights - 0.5 * (terms.log_det_in + d_in * _gauss.LOG_2PI),
        slope=terms.slope.reshape(k * d_out, d_in),
        offset=terms.offset.ravel(),
        cond_cov=terms.cond_cov.reshape(k, d_out * d_out),
    )
    return rt._replace(batch=batch_terms(rt))


def batch_terms(rt: RowTerms) -> BatchTerms:
    """The polynomial form of the GMR terms (see :class:`BatchTerms`).

    In ``u = x - x_ref``: the whitened input is ``W_i u - w_i`` with
    ``w_i = W_i (mu_i^I - x_ref)``, so ``-|W_i u - w_i|^2 / 2`` has the constant
    ``-|w_i|^2 / 2``, the linear terms ``(W_i^T w_i)_p`` and the quadratic terms
    ``-(W_i^T W_i)_pq / 2`` (doubled off the diagonal); the component mean is
    ``A_i u + b'_i`` with ``b'_i = b_i + A_i x_ref - c``, whose products are the
    second moments (eq. 3.0.13).
    """
    k = rt.log_const.shape[0]
    nw, d_in = rt.n_whitened, rt.stacked.shape[1]
    d_out = (rt.stacked.shape[0] - nw) // k
    half_w = rt.stacked[:nw].reshape(k, d_in, d_in)  # W_i / sqrt(2)
    half_wm = -rt.stacked_offset[:nw].reshape(k, d_in)  # W_i mu_i / sqrt(2)
    mean_in = np.linalg.solve(half_w, half_wm[..., None])[..., 0]
    x_ref = mean_in.mean(axis=0)
    a = rt.stacked[nw:].reshape(k, d_out, d_in)
    b = rt.stacked_offset[nw:].reshape(k, d_out) + a @ x_ref
    c = (np.einsum("koi,ki->ko", a, mean_in - x_ref) + b).mean(axis=0)
    b = b - c
    p, q = np.triu_indices(d_in)
    # Log-weights (eq. 3.0.5 numerators): W / sqrt(2) already halves the squares.
    w = half_w @ (mean_in - x_ref)[..., None]  # (K, D_in, 1)
    gram = np.swapaxes(half_w, 1, 2) @ half_w  # (K, D_in, D_in)
    quad = -gram[:, p, q] * np.where(p == q, 1.0, 2.0)
    lin = 2.0 * (np.swapaxes(half_w, 1, 2) @ w)[..., 0]
    log_w = np.hstack([(rt.log_const - (w[..., 0] ** 2).sum(1))[:, None], lin, quad])
    # Moments (eq. 3.0.8 and 3.0.13 about c), upper triangle of the second.
    i, j = np.triu_indices(d_out)
    cov = rt.cond_cov.reshape(k, d_out, d_out)
    e = d_out + len(i)
    mom = np.zeros((k, 1 + d_in + len(p), e))
    mom[:, 0, :d_out] = b
    mom[:, 0, d_out:] = cov[:, i, j] + b[:, i] * b[:, j]
    for f in range(d_in):
        col = a[:, :, f]
        mom[:, 1 + f, :d_out] = col
        mom[:, 1 + f, d_out:] = col[:, i] * b[:, j] + b[:, i] * col[:, j]
    for f, (fp, fq) in enumerate(zip(p, q, strict=True)):
        ap, aq = a[:, :, fp], a[:, :, fq]
        pair = ap[:, i] * aq[:, j]
        if fp != fq:
            pair = pair + aq[:, i] * ap[:, j]
        mom[:, 1 + d_in + f, d_out:] = pair
    return BatchTerms(
        input_reference=x_ref,
        output_reference=c,
        log_weights=log_w,
        moments_t=np.ascontiguousarray(mom.reshape(k, -1).T),
        pairs_in=(p, q),
        pairs_out=(i, j),
        diagonal=np.flatnonzero(i == j) + d_out,
    )


# Queries per block: temporaries of a block stay in cache.
_BLOCK = 1024


def moments_batch(
    rt: RowTerms, x_in: np.ndarray, return_cov: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`moments` for a batch of queries, as polynomials in the query.

    Every component's log-weight (eq. 3.0.5 before normalization) is a
    quadratic in the query and its mean (eq. 3.0.3) is affine, so the sums
    ``sum_i h_i (mu_i - c)`` and ``sum_i h_i (S_i + (mu_i - c)(mu_i - c)^T)`` are
    polynomials whose coefficients are weighted by ``h`` (:class:`BatchTerms`).
    Per block of queries: one product gives the log-weights from the monomials
    of the query, a log-domain normalization gives ``h``, one product of ``h``
    with the moment coefficients and a contraction with the monomials give the
    mean (eq. 3.0.8) and the covariance (eq. 3.0.14, about ``c``). Where the
    covariance is small against the squared distance of the mean from ``c``
    (cancellation), the query is recomputed in the centred form
    ``sum_i h_i (S_i + d_i d_i^T)``, ``d_i = mu_i - mean``.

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
    bt = rt.batch if rt.batch is not None else batch_terms(rt)
    n, d_in = x_in.shape
    d_out = bt.output_reference.shape[0]
    i, j, p, q = bt.pairs_out + bt.pairs_in
    e = d_out + len(i)
    mean_out = np.empty((n, d_out))
    cov_out = np.empty((n, d_out, d_out)) if return_cov else None
    mono_buffer = np.empty((1 + d_in + len(p), min(n, _BLOCK)))
    mono_buffer[0] = 1.0
    for start in range(0, n, _BLOCK):
        cols = slice(start, start + _BLOCK)
        # Monomials [1, u_p, u_p u_q] of u = x - x_ref, (F, B); queries are the
        # last axis of every temporary (contiguous rows).
        mono = mono_buffer[:, : len(x_in[cols])]
        u = mono[1 : 1 + d_in]
        np.subtract(x_in[cols].T, bt.input_reference[:, None], out=u)
        np.multiply(u[p], u[q], out=mono[1 + d_in :])
        h = bt.log_weights @ mono  # (K, B)
        peak = h.max(axis=0)
        h -= peak
        np.maximum(h, EXP_FLOOR, out=h)
        np.exp(h, out=h)
        h /= h.sum(axis=0)
        weighted = bt.moments_t @ h  # (F * E, B)
        if d_in == 1:  # Horner: c0 + u (c1 + u c2), in place
            acc = weighted[2 * e :]
            acc *= u
            acc += weighted[e : 2 * e]
            acc *= u
            acc += weighted[:e]
        else:
            acc = weighted[:e]
            for f in range(1, mono.shape[0]):
                acc += mono[f] * weighted[f * e : (f + 1) * e]
        d = acc[:d_out]
        np.add(d.T, bt.output_reference, out=mean_out[cols])
        if not return_cov:
            continue
        upper = acc[d_out:]
        upper -= d[i] * d[j]
        block = cov_out[cols]
        block[:, i, j] = upper.T
        block[:, j, i] = upper.T
        # Entry (o, o) cancels by about eps * d_o^2: compare each output's.
        ok = (d * d < CANCELLATION_LIMIT * acc[bt.diagonal]).all(axis=0)
        if not ok.all():
            bad = np.flatnonzero(~ok)
            block[bad] = _centred_cov(rt, x_in[cols][bad])
    return mean_out, cov_out


def _centred_cov(rt: RowTerms, x: np.ndarray) -> np.ndarray:
    """Eq. 3.0.14 as ``sum_i h_i (S_i + d_i d_i^T)``, ``d_i = mu_i - mean``.

    The exact (centred) form for the queries ``x`` (B, D_in) where the
    polynomial form would cancel; returns (B, D_out, D_out).
    """
    k, nw = rt.log_const.shape[0], rt.n_whitened
    v = rt.stacked @ x.T + rt.stacked_offset[:, None]
    z = v[:nw].reshape(k, -1, x.shape[0])
    log_p = rt.log_const[:, None] - (z * z).sum(axis=1)
    h = np.exp(log_p - log_p.max(axis=0))
    h /= h.sum(axis=0)
    mu = v[nw:].reshape(k, -1, x.shape[0])  # (K, D_out, B)
    return _centred_moments(h, mu, rt.cond_cov.T @ h)[1]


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
