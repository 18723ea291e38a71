"""Wrapped Gaussian mixture regression (report eq. 3.2.1): a term builder.

The lattice images of every component are the components of the conditional
mixture: this module builds their log-weights and means (nearest-image input
deviations, every offset at once) and hands them to the conditioning kernel
(:mod:`skpbd._gmr`: normalization, law of total covariance). What is truly
wrapped stays here: the images, and periodic outputs averaged on the circle
with their deviations taken in the local chart (see :func:`gmr_moments`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import _gmr
from .._numeric import exp_normalize, exp_normalize_columns
from ._wrapped_density import (
    circular_mean,
    inverse_period,
    lattice,
    lattice_maha,
    lattice_parts,
    periodic_columns,
    wrap_signed,
)


class WrappedGMRTerms(NamedTuple):
    """What wrapped GMR needs about one fitted mixture and one column split.

    Attributes
    ----------
    gmr : skpbd._gmr.GMRTerms
        The per-component regressions (eq. 3.1.17-3.1.18) and input marginals.
    mean_out : ndarray of shape (K, D_out)
        ``mu_i^O``.
    period_in : ndarray of shape (D_in,)
    period_out : ndarray of shape (D_out,)
    inv_period_in : ndarray of shape (D_in,)
        ``1 / r`` on periodic inputs, 0 elsewhere (:func:`inverse_period`).
    periodic_in : bool
        Whether any input is periodic (else the input lattice is ``[0]``).
    periodic_out : ndarray of int
        Indices of the periodic outputs.
    circular_columns : tuple of three ndarrays of shape (P_out, 1)
        Their :func:`periodic_columns`, for :func:`circular_mean`.
    out_columns : tuple of two ndarrays of shape (D_out, 1)
        ``period_out`` and its :func:`inverse_period` as columns, for deviations in
        the kernel's (..., D_out, N) layout.
    offsets_in : ndarray of shape (M_in, D_in)
        The lattice restricted to the input columns.
    log_const : ndarray of shape (K,)
        ``log pi_i - log|Sigma_i^I| / 2 - D_in log(2 pi) / 2``.
    whitened_offsets : ndarray of shape (K, M_in, D_in)
        ``(L_i^I)^{-1} v_m``.
    offset_parts : tuple of two ndarrays
        Their :func:`lattice_parts`, for :func:`lattice_maha`.
    image_offsets : ndarray of shape (K, M_in, D_out, 1)
        ``mu_i^O - A_i v_m``: the image means are ``A_i d + image_offsets``
        (eq. 3.2.1), in the kernel's queries-last layout.
    whiten_t : ndarray of shape (K, D_in, D_in)
        ``(L_i^I)^{-T}``, so that ``d @ whiten_t`` whitens row deviations.
    query_bound : float
        A ``|xi^I|_inf`` below which no lattice distance can overflow (see
        :func:`_query_bound`): such a query needs neither the overflow guard nor
        the finiteness check of :func:`_input_log_weights`.
    """

    gmr: _gmr.GMRTerms
    mean_out: np.ndarray
    period_in: np.ndarray
    period_out: np.ndarray
    inv_period_in: np.ndarray
    periodic_in: bool
    periodic_out: np.ndarray
    circular_columns: tuple[np.ndarray, np.ndarray, np.ndarray]
    out_columns: tuple[np.ndarray, np.ndarray]
    offsets_in: np.ndarray
    log_const: np.ndarray
    whitened_offsets: np.ndarray
    offset_parts: tuple[np.ndarray, np.ndarray]
    image_offsets: np.ndarray
    whiten_t: np.ndarray
    query_bound: float


def _query_bound(mean_in, whiten_t, whitened_offsets) -> float:
    """A ``|x|_inf`` below which every lattice distance of ``x`` is finite.

    The nearest-image deviation is no longer than the plain one, so
    ``|d|_inf <= |x|_inf + max |mu_i^I|``; its whitened entries are at most
    ``D_in max |W| |d|_inf``. Below the bound they are under 1e150, and with
    whitened offsets under 1e150 too every squared distance of
    :func:`lattice_maha` is finite (with margin for the sums over ``D_in``).
    """
    d_in = mean_in.shape[1]
    scale = d_in * float(np.abs(whiten_t).max())
    if not (scale > 0 and np.abs(whitened_offsets).max(initial=0.0) < 1e150):
        return 0.0
    return max(1e150 / scale - float(np.abs(mean_in).max()), 0.0)


def gmr_terms(
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    period: np.ndarray,
    n_tiles: int,
    in_idx,
    out_idx,
) -> WrappedGMRTerms:
    """Precompute wrapped GMR for the split ``in_idx -> out_idx``.

    Parameters
    ----------
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
    covariances : ndarray of shape (K, D, D)
    period : ndarray of shape (D,)
    n_tiles : int
    in_idx, out_idx : sequence of int

    Returns
    -------
    WrappedGMRTerms
    """
    in_idx = np.asarray(in_idx, dtype=np.intp)
    out_idx = np.asarray(out_idx, dtype=np.intp)
    g = _gmr.precompute(weights, means, covariances, in_idx, out_idx)
    offsets = lattice(period[in_idx], n_tiles)
    whiten_t = np.ascontiguousarray(np.swapaxes(g.inv_chol_in, -1, -2))
    whitened_offsets = offsets @ np.swapaxes(g.inv_chol_in, -1, -2)
    periodic_out = np.flatnonzero(period[out_idx] > 0)
    return WrappedGMRTerms(
        gmr=g,
        mean_out=np.ascontiguousarray(means[:, out_idx]),
        period_in=period[in_idx],
        period_out=period[out_idx],
        inv_period_in=inverse_period(period[in_idx]),
        periodic_in=bool((period[in_idx] > 0).any()),
        periodic_out=periodic_out,
        circular_columns=periodic_columns(period[out_idx], periodic_out),
        out_columns=(
            period[out_idx][:, None],
            inverse_period(period[out_idx])[:, None],
        ),
        offsets_in=offsets,
        log_const=g.log_const,
        whitened_offsets=whitened_offsets,
        offset_parts=lattice_parts(whitened_offsets),
        image_offsets=(
            means[:, None, out_idx] - offsets @ np.swapaxes(g.slope, -1, -2)
        )[..., None],
        whiten_t=whiten_t,
        query_bound=_query_bound(g.mean_in, whiten_t, whitened_offsets),
    )


def _input_log_weights(
    terms: WrappedGMRTerms, x_in: np.ndarray, with_marginal: bool = True
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Weights of eq. 3.2.1, the input log-marginal and the input deviations.

    Returns
    -------
    h : ndarray of shape (K * M_in, N)
        Normalized over components and offsets together (component-major),
        queries last as the kernel takes them.
    log_marginal : ndarray of shape (N,) or None
        ``log P(xi^I)`` under the wrapped input marginal (None unless
        ``with_marginal``).
    diff : ndarray of shape (K, N, D_in)
        Nearest-image deviations ``wrap(xi^I - mu_i^I)``.

    Raises
    ------
    ValueError
        If a query is so far from every component on its non-periodic inputs
        that its distances overflow.
    """
    g = terms.gmr
    k = g.mean_in.shape[0]
    n, m = x_in.shape[0], terms.offsets_in.shape[0]
    diff = x_in[None, :, :] - g.mean_in[:, None, :]
    if terms.periodic_in:  # nearest images (nearest_images, inverse kept)
        diff = wrap_signed(diff, terms.period_in, terms.inv_period_in)
    # One query within the bound cannot overflow: no guard and no check (their
    # cost is a tenth of a control tick); the values are the same either way.
    values = x_in[0].tolist() if n == 1 else [np.inf]
    if -terms.query_bound < min(values) <= max(values) < terms.query_bound:
        log_p = _log_joint(terms, diff)
        if not with_marginal:  # one query, finite: the one-row normalizer
            v = log_p.reshape(-1)
            return exp_normalize(v, max(v.tolist()))[:, None], None, diff
    else:
        with np.errstate(over="ignore", invalid="ignore"):  # refused just below
            log_p = _log_joint(terms, diff)
        if not np.isfinite(log_p.max(axis=0)).all():
            raise ValueError(
                "A query is too far from every component on its non-periodic "
                "inputs for wrapped GMR (its squared distances overflow float64)."
            )
    log_p = np.swapaxes(log_p, 1, 2).reshape(k * m, n)
    if with_marginal:
        h, log_marginal = _gmr.normalize(log_p)
        return h, log_marginal, diff
    total, _ = exp_normalize_columns(log_p)
    log_p /= total
    return log_p, None, diff


def _log_joint(terms: WrappedGMRTerms, diff: np.ndarray) -> np.ndarray:
    """``log pi_i + log N(d - v_m | 0, Sigma_i^I)``, (K, N, M), of deviations d."""
    a = diff @ terms.whiten_t
    maha = lattice_maha(a, terms.whitened_offsets, terms.offset_parts)
    maha *= -0.5
    maha += terms.log_const[:, None, None]
    return maha


def gmr_log_marginal(terms: WrappedGMRTerms, x_in: np.ndarray) -> np.ndarray:
    """``log P(xi^I)`` under the wrapped input marginal, shape (N,)."""
    return _input_log_weights(terms, x_in)[1]


def _images(terms: WrappedGMRTerms, x_in: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weights (K * M_in, N) and means (K * M_in, D_out, N) of eq. 3.2.1.

    The GMR kernel's layout (components first, queries last); means in the
    unwrapped chart of each component.
    """
    h, _, diff = _input_log_weights(terms, x_in, with_marginal=False)
    k, n, _ = diff.shape
    # eq. 3.2.1: mu_i^O + A_i (d_ni - v_m), d the nearest-image input deviation.
    base = terms.gmr.slope @ np.swapaxes(diff, 1, 2)  # (K, D_out, N)
    means = base[:, None] + terms.image_offsets  # (K, M, D_out, N)
    return h, means.reshape(h.shape[0], -1, n)


def gmr_conditional(
    terms: WrappedGMRTerms, x_in: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Conditional mixture of wrapped GMR over components and input offsets.

    Weights ``h_{t,m,i}`` and means
    ``mu_i^O + Sigma_i^OI (Sigma_i^I)^{-1} (xi^I - v_m - mu_i^I)`` of eq. 3.2.1, the
    images taken around each component's input mean. The weights are normalized
    over ``m`` and ``i`` together (as printed, over ``i`` only, they would sum to
    ``M`` over the lattice; DESIGN.md erratum).

    Parameters
    ----------
    terms : WrappedGMRTerms
    x_in : ndarray of shape (N, D_in)

    Returns
    -------
    weights : ndarray of shape (N, K * M_in)
        Component-major: column ``i * M_in + m``. Rows sum to one.
    means : ndarray of shape (N, K * M_in, D_out)
        In the unwrapped chart of each component: periodic outputs are not
        reduced to one period.
    """
    h, means = _images(terms, x_in)
    return np.ascontiguousarray(h.T), np.ascontiguousarray(np.moveaxis(means, -1, 0))


def gmr_moments(
    terms: WrappedGMRTerms, x_in: np.ndarray, return_cov: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """Moment-matched wrapped GMR (eq. 3.2.1 and its covariance).

    Non-periodic outputs get the weighted mean of eq. 3.2.1. Periodic outputs get
    the weighted *circular* mean of the component predictions (see
    :func:`circular_mean`), inside one period: two predictions just above 0 and
    just below ``r`` average to about 0, not ``r / 2``.

    The covariance is the law of total covariance taken in the local chart around
    the returned mean: ``sum h Sigma_i^O + sum h d d^T`` with the deviations
    ``d = wrap(mu_{m,i}^O - mean)`` reduced to ``[-r/2, r/2]`` on periodic outputs.
    It is the covariance of the unwrapped (tangent) displacement from the mean,
    meaningful while its standard deviations are small compared with the period;
    it is not a circular variance and does not saturate at the uniform
    distribution.

    Parameters
    ----------
    terms : WrappedGMRTerms
    x_in : ndarray of shape (N, D_in)
    return_cov : bool, default=True

    Returns
    -------
    mean : ndarray of shape (N, D_out)
    cov : ndarray of shape (N, D_out, D_out) or None
    """
    h, mu = _images(terms, x_in)  # (K M, N), (K M, D_out, N)
    mean = circular_mean(  # (D_out, N)
        mu, h, terms.period_out, terms.periodic_out, terms.circular_columns
    )
    if not return_cov:
        return np.ascontiguousarray(mean.T), None
    k = terms.mean_out.shape[0]
    # Each component's images share its Schur complement S_i.
    h_k = h if h.shape[0] == k else h.reshape(k, -1, h.shape[1]).sum(axis=1)
    within = terms.gmr.cond_flat.T @ h_k
    mu -= mean  # the deviations, in place (mu is this call's own array)
    if len(terms.periodic_out):
        mu = wrap_signed(mu, *terms.out_columns)
    return np.ascontiguousarray(mean.T), _gmr.total_covariance(h, mu, within)
