"""Wrapped Gaussian mixture model for periodic variables (report §2.3 and §3.2).

A periodic coordinate (a phase, a joint angle) lives on a circle of length ``r``.
The wrapped normal replicates a Gaussian on the lattice of period offsets
(eq. 2.3.1-2.3.2) and sums the copies (eq. 2.3.4); a wrapped GMM mixes such
densities (eq. 2.3.3).

Numerical choices, each a deliberate departure from the letter of the report:

* **The lattice is centred on the nearest image.** Before the offsets
  ``v_m`` are applied, the difference ``xi - mu_k`` of every periodic coordinate is
  wrapped into ``[-r/2, r/2]``. With ``u`` tiles the sum then covers the ``2u + 1``
  images closest to the component mean, so the truncated density is an exact
  function on the torus (invariant to rotating data and means together) and the
  first neglected image is at least ``(u + 1/2) r`` away. Offsetting the raw data
  as printed (``xi - v_m`` with ``xi`` in ``[0, r)``) leaves images at distance
  ``r`` out when ``u = 1`` and is only approximately periodic.
* **Responsibilities normalize over offsets and components together**
  (DESIGN.md erratum on eq. 2.3.5 and on the weights of eq. 3.2.1): as printed, the
  sum runs over ``k`` only, so each point would carry ``M`` units of
  responsibility and the priors of eq. 2.3.6 would sum to ``M``.
* **The M-step (eq. 2.3.7-2.3.8) uses per-component images**
  ``mu_k + wrap(xi - mu_k) - v_m`` built around the current means; the updated
  means are then wrapped back into one period, which leaves the density unchanged
  because it is periodic in ``mu_k``. As the window of images is re-centred at
  every E-step, this is EM for the untruncated wrapped model up to the neglected
  images (the tests check that the log-likelihood never decreases).

The functions here are the model's batched kernels: the lattice is one axis of
every array, never a Python loop (the E-step only walks over blocks of samples,
to keep its temporaries in cache).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from sklearn.utils.validation import check_is_fitted

from .. import _gauss, _gmr
from .._validation import check_int
from ._em import ConditionalMixture
from ._gmm import GMM

__all__ = [
    "WrappedGMM",
    "WrappedGMRTerms",
    "check_period",
    "circular_mean",
    "gmr_conditional",
    "gmr_log_marginal",
    "gmr_moments",
    "gmr_moments_row",
    "gmr_terms",
    "lattice",
    "m_step",
    "wrap",
    "wrap_signed",
    "wrapped_log_prob",
]

_EPS_NK = 10.0 * np.finfo(float).eps
# Largest lattice accepted: (2 n_tiles + 1) ** n_periodic grows geometrically, and
# every E-step holds an (N, M, K) array.
MAX_OFFSETS = 10_000
# Elements of one (K, rows, M) block of the E-step (1 MiB of float64).
_BLOCK_ELEMENTS = 2**17


def check_period(period, n_features: int) -> np.ndarray:
    """Validate the ``period`` parameter and expand it to one entry per feature.

    Parameters
    ----------
    period : None, float or array-like of shape (n_features,)
        ``None`` or ``0`` marks a feature as not periodic. A scalar applies to
        every feature; a sequence gives one period per column of ``[X, y]`` and
        may contain ``None``.
    n_features : int
        Number of columns of the joint data ``[X, y]``.

    Returns
    -------
    ndarray of shape (n_features,)
        Periods, ``0.0`` for non-periodic features.

    Raises
    ------
    ValueError
        If a period is negative, not finite, or the sequence has the wrong length.
    """
    if period is None:
        return np.zeros(n_features)
    if np.ndim(period) == 0:
        values = np.full(n_features, period, dtype=object)
    else:
        values = np.asarray(list(period), dtype=object)
        if values.ndim != 1 or values.shape[0] != n_features:
            raise ValueError(
                f"period must be None, a scalar or a sequence of length "
                f"{n_features} (one entry per column of [X, y]); got "
                f"{np.shape(period)}."
            )
    try:
        out = np.array([0.0 if v is None else float(v) for v in values])
    except (TypeError, ValueError):
        raise ValueError(
            f"period entries must be None or non-negative numbers; got {period!r}."
        ) from None
    if not np.isfinite(out).all() or (out < 0).any():
        raise ValueError(
            f"period entries must be None, 0 or positive finite numbers; got "
            f"{period!r}."
        )
    return out


def lattice(period: np.ndarray, n_tiles: int) -> np.ndarray:
    """Offsets ``v_m`` of the tiling, eq. 2.3.1-2.3.2.

    Parameters
    ----------
    period : ndarray of shape (D,)
        ``0`` for non-periodic features.
    n_tiles : int
        ``u_j``: number of neighbouring periods on each side, for every periodic
        feature.

    Returns
    -------
    ndarray of shape (M, D)
        ``M = (2 n_tiles + 1) ** n_periodic`` offsets; rows are zero on the
        non-periodic features, and the zero offset comes first.
    """
    steps = np.arange(-n_tiles, n_tiles + 1, dtype=float)
    # Zero first: with n_tiles = 0 or no periodic feature the lattice is [0].
    steps = steps[np.argsort(np.abs(steps), kind="stable")]
    axes = [steps * r if r > 0 else np.zeros(1) for r in period]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=-1)


def wrap(values: np.ndarray, period: np.ndarray) -> np.ndarray:
    """Map the periodic columns into ``[0, r)``; other columns are unchanged.

    Parameters
    ----------
    values : ndarray of shape (..., D)
    period : ndarray of shape (D,)

    Returns
    -------
    ndarray of shape (..., D)
    """
    values = np.asarray(values, dtype=float)
    periodic = period > 0
    if not periodic.any():
        return values
    out = values.copy()
    r = period[periodic]
    w = np.mod(values[..., periodic], r)
    # np.mod rounds tiny negative numbers up to exactly r.
    out[..., periodic] = np.where(w >= r, w - r, w)
    return out


def wrap_signed(diff: np.ndarray, period: np.ndarray) -> np.ndarray:
    """Map the periodic columns of a difference into ``[-r/2, r/2]``.

    Parameters
    ----------
    diff : ndarray of shape (..., D)
    period : ndarray of shape (D,)

    Returns
    -------
    ndarray of shape (..., D)
        The nearest-image difference; non-periodic columns are unchanged.
    """
    if not (period > 0).any():
        return diff
    # Whole-array arithmetic (no column gather): the inverse period is 0 on
    # non-periodic columns, which then lose exactly 0 * 0.
    return diff - period * np.rint(diff * _inverse(period))


def _inverse(period: np.ndarray) -> np.ndarray:
    """``1 / r`` on periodic columns, 0 elsewhere."""
    return np.divide(1.0, period, out=np.zeros_like(period), where=period > 0)


def circular_mean(
    values: np.ndarray, weights: np.ndarray, period: np.ndarray, axis: int
) -> np.ndarray:
    """Weighted mean that respects the wrap on periodic columns.

    Periodic columns: the direction of the weighted resultant vector,
    ``atan2(sum w sin theta, sum w cos theta)`` with ``theta = 2 pi x / r``, refined
    by one weighted mean of the nearest-image deviations around it (so that the
    deviations of the values average to zero in the local chart, as the moment
    matching of GMR needs). Other columns: the weighted arithmetic mean.

    Parameters
    ----------
    values : ndarray of shape (..., D)
    weights : ndarray broadcastable to ``values[..., 0]``
        Non-negative, summing to one along ``axis``.
    period : ndarray of shape (D,)
    axis : int
        Axis of ``values`` (not counting the last) averaged over.

    Returns
    -------
    ndarray
        ``values`` without ``axis``; periodic columns in ``[0, r)``.
    """
    w = weights[..., None]
    mean = (w * values).sum(axis=axis)
    periodic = period > 0
    if not periodic.any():
        return mean
    r = period[periodic]
    theta = (2.0 * np.pi / r) * values[..., periodic]
    sin = (w * np.sin(theta)).sum(axis=axis)
    cos = (w * np.cos(theta)).sum(axis=axis)
    ref = np.arctan2(sin, cos) * (r / (2.0 * np.pi))
    dev = values[..., periodic] - np.expand_dims(ref, axis)
    dev = dev - r * np.round(dev / r)
    mean[..., periodic] = ref + (w * dev).sum(axis=axis)
    return wrap(mean, period)


def _nearest(data: np.ndarray, ref: np.ndarray, period: np.ndarray) -> np.ndarray:
    """Nearest-image differences ``wrap(xi_n - ref_k)``, shape (K, N, D)."""
    return wrap_signed(data[None, :, :] - ref[:, None, :], period)


def _lattice_maha(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mahalanobis distances of every lattice image, ``|L_k^{-1}(d_nk - v_m)|^2``.

    Expanded as ``|a|^2 - 2 a.b + |b|^2`` with the whitened deviations
    ``a = L^{-1} d`` and offsets ``b = L^{-1} v``: one ``(N, D) x (D, M)`` product
    per component instead of an ``(N, M, D)`` array of images (faster by the
    ratios in ``benchmarks/bench_wrapped.py``). The offset ``v = 0`` is exactly
    zero, so the nearest image, which dominates every sum, is computed without
    cancellation.

    Parameters
    ----------
    a : ndarray of shape (K, N, D)
    b : ndarray of shape (K, M, D)

    Returns
    -------
    ndarray of shape (K, N, M)
    """
    maha = a @ np.swapaxes(b, -1, -2)  # (K, N, M)
    maha *= -2.0
    maha += np.einsum("knd,knd->kn", a, a)[:, :, None]
    maha += np.einsum("kmd,kmd->km", b, b)[:, None, :]
    return np.maximum(maha, 0.0, out=maha)


def wrapped_log_prob(
    data: np.ndarray,
    weights: np.ndarray,
    means: np.ndarray,
    inv_chol: np.ndarray,
    log_det: np.ndarray,
    period: np.ndarray,
    offsets: np.ndarray,
) -> np.ndarray:
    """``log pi_k + log N(xi_n - v_m | mu_k, Sigma_k)`` on the whole lattice.

    The summands of eq. 2.3.3-2.3.4 in the log domain (with the lattice centred on
    the nearest image of each mean); a log-sum-exp over the last two axes gives
    ``log P(xi_n)``, and normalizing over them gives the responsibilities of the
    E-step (eq. 2.3.5, normalized over ``m`` and ``k`` together).

    Parameters
    ----------
    data : ndarray of shape (N, D)
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
    inv_chol : ndarray of shape (K, D, D)
        ``L_k^{-1}`` with ``Sigma_k = L_k L_k^T``.
    log_det : ndarray of shape (K,)
        ``log |Sigma_k|``.
    period : ndarray of shape (D,)
    offsets : ndarray of shape (M, D)

    Returns
    -------
    ndarray of shape (N, M, K)
    """
    (k, d), n, m = means.shape, data.shape[0], offsets.shape[0]
    inv_t = np.swapaxes(inv_chol, -1, -2)
    white_offsets = offsets @ inv_t
    with np.errstate(divide="ignore"):
        log_w = np.log(weights)
    const = (log_w - 0.5 * (log_det + d * _gauss.LOG_2PI))[:, None, None]  # eq. 2.0.3
    out = np.empty((n, m, k))
    # Blocks of samples keep the (K, rows, M) temporaries in cache: for N = 1e5
    # one block is ~6x slower than blocks of ~3000 rows (bench_wrapped.py).
    rows = max(1, _BLOCK_ELEMENTS // (k * m))
    for start in range(0, n, rows):
        block = slice(start, start + rows)
        white = _nearest(data[block], means, period) @ inv_t
        maha = _lattice_maha(white, white_offsets)
        out[block] = np.transpose(const - 0.5 * maha, (1, 2, 0))
    return out


def m_step(
    data: np.ndarray,
    resp: np.ndarray,
    ref: np.ndarray,
    period: np.ndarray,
    offsets: np.ndarray,
    reg_covar: float,
    covariance_type: str = "full",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M-step of the wrapped GMM, eq. 2.3.6-2.3.8.

    The images ``x_nmk = ref_k + d_nk - v_m``, ``d_nk = wrap(xi_n - ref_k)``, are
    the points the E-step weighted (``ref`` = the means of that E-step). With
    ``rho_nk = sum_m h_nmk`` and ``c_mk = sum_n h_nmk``, eq. 2.3.7 is
    ``mu_k = ref_k + (sum_n rho_nk d_nk - sum_m c_mk v_m) / N_k`` and, with
    ``e_nk = d_nk - (mu_k - ref_k)``, eq. 2.3.8 is
    ``(sum_n rho e e^T - C - C^T + sum_m c v v^T) / N_k`` where
    ``C = sum_nm h e v^T``: matrix products of the responsibilities, no array of
    images.

    Parameters
    ----------
    data : ndarray of shape (N, D)
    resp : ndarray of shape (N, M, K)
        Responsibilities normalized over ``(m, k)`` for every ``n``.
    ref : ndarray of shape (K, D)
        Centres around which the images were taken (ignored on non-periodic
        columns).
    period : ndarray of shape (D,)
    offsets : ndarray of shape (M, D)
    reg_covar : float
        Tikhonov term (eq. 2.1.2) added to the covariances computed here.
    covariance_type : {"full", "diag", "tied", "spherical"}, default="full"

    Returns
    -------
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
        Periodic columns wrapped into one period.
    covariances : ndarray of shape (K, D, D)
        Full matrices whatever ``covariance_type``.
    """
    # Non-periodic columns are taken around 0, so that d is the raw data there.
    centre = np.where(period > 0, ref, 0.0)
    diff = _nearest(data, centre, period)  # (K, N, D)
    r = np.moveaxis(resp, -1, 0)  # (K, N, M)
    rho = r.sum(axis=2)  # (K, N)
    c = r.sum(axis=1)  # (K, M)
    nk = rho.sum(axis=1) + _EPS_NK
    shift = (np.einsum("kn,knd->kd", rho, diff) - c @ offsets) / nk[:, None]
    e = diff - shift[:, None, :]  # eq. 2.3.7: mu_k = centre_k + shift_k
    et = np.swapaxes(e, 1, 2)
    cross = (et @ r) @ offsets  # (K, D, D)
    scatter = (et * rho[:, None, :]) @ e - cross - np.swapaxes(cross, 1, 2)
    scatter += np.einsum("km,md,me->kde", c, offsets, offsets)
    scatter /= nk[:, None, None]  # eq. 2.3.8
    # Then the Tikhonov term, on what was just computed (eq. 2.1.2).
    covariances = _constrain(_gauss.symmetrize(scatter), nk, covariance_type)
    covariances = _gauss.tikhonov(covariances, reg_covar)
    return nk / nk.sum(), wrap(centre + shift, period), covariances  # eq. 2.3.6


def _constrain(scatter: np.ndarray, nk: np.ndarray, covariance_type: str) -> np.ndarray:
    """Project full per-component scatter matrices onto a covariance family."""
    k, d, _ = scatter.shape
    if covariance_type == "full":
        return scatter
    if covariance_type == "tied":
        tied = np.tensordot(nk / nk.sum(), scatter, axes=1)
        return np.broadcast_to(tied, (k, d, d)).copy()
    diag = np.diagonal(scatter, axis1=1, axis2=2)
    if covariance_type == "spherical":
        diag = np.repeat(diag.mean(axis=1, keepdims=True), d, axis=1)
    return diag[:, :, None] * np.eye(d)


# ---------------------------------------------------------------- wrapped GMR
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
    offsets_in : ndarray of shape (M_in, D_in)
        The lattice restricted to the input columns.
    log_const : ndarray of shape (K,)
        ``log pi_i - log|Sigma_i^I| / 2 - D_in log(2 pi) / 2``.
    whitened_offsets : ndarray of shape (K, M_in, D_in)
        ``(L_i^I)^{-1} v_m``.
    slope_offsets : ndarray of shape (K, M_in, D_out)
        ``A_i v_m``.
    inv_period_in, inv_period_out : ndarray of shape (D_in,), (D_out,)
        ``1 / r``, 0 on non-periodic columns (for the one-row lane).
    """

    gmr: _gmr.GMRTerms
    mean_out: np.ndarray
    period_in: np.ndarray
    period_out: np.ndarray
    offsets_in: np.ndarray
    log_const: np.ndarray
    whitened_offsets: np.ndarray
    slope_offsets: np.ndarray
    inv_period_in: np.ndarray
    inv_period_out: np.ndarray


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
    d_in = len(in_idx)
    return WrappedGMRTerms(
        gmr=g,
        mean_out=np.ascontiguousarray(means[:, out_idx]),
        period_in=period[in_idx],
        period_out=period[out_idx],
        offsets_in=offsets,
        log_const=g.log_weights - 0.5 * (g.log_det_in + d_in * _gauss.LOG_2PI),
        whitened_offsets=offsets @ np.swapaxes(g.inv_chol_in, -1, -2),
        slope_offsets=offsets @ np.swapaxes(g.slope, -1, -2),
        inv_period_in=_inverse(period[in_idx]),
        inv_period_out=_inverse(period[out_idx]),
    )


def _input_log_weights(
    terms: WrappedGMRTerms, x_in: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Log weights of eq. 3.2.1, the input log-marginal and the input deviations.

    Returns
    -------
    log_h : ndarray of shape (N, K * M_in)
        Normalized over components and offsets together, component-major.
    log_marginal : ndarray of shape (N,)
        ``log P(xi^I)`` under the wrapped input marginal.
    diff : ndarray of shape (K, N, D_in)
        Nearest-image deviations ``wrap(xi^I - mu_i^I)``.
    """
    g = terms.gmr
    k = g.mean_in.shape[0]
    n, m = x_in.shape[0], terms.offsets_in.shape[0]
    diff = _nearest(x_in, g.mean_in, terms.period_in)
    a = diff @ np.swapaxes(g.inv_chol_in, -1, -2)
    maha = _lattice_maha(a, terms.whitened_offsets)  # (K, N, M)
    log_p = terms.log_const[:, None, None] - 0.5 * maha
    log_p = np.moveaxis(log_p, 1, 0).reshape(n, k * m)
    peak = log_p.max(axis=1, keepdims=True)
    log_marginal = np.log(np.exp(log_p - peak).sum(axis=1, keepdims=True)) + peak
    return log_p - log_marginal, log_marginal[:, 0], diff


def gmr_log_marginal(terms: WrappedGMRTerms, x_in: np.ndarray) -> np.ndarray:
    """``log P(xi^I)`` under the wrapped input marginal, shape (N,)."""
    return _input_log_weights(terms, x_in)[1]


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
    log_h, _, diff = _input_log_weights(terms, x_in)
    n = x_in.shape[0]
    # eq. 3.2.1: mu_i^O + A_i (d_ni - v_m), d the nearest-image input deviation.
    slope_t = np.swapaxes(terms.gmr.slope, -1, -2)
    means = (diff @ slope_t)[:, :, None, :] - terms.slope_offsets[:, None]
    means += terms.mean_out[:, None, None, :]
    return np.exp(log_h), np.moveaxis(means, 1, 0).reshape(n, log_h.shape[1], -1)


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
    h, mu = gmr_conditional(terms, x_in)
    mean = circular_mean(mu, h, terms.period_out, axis=1)
    if not return_cov:
        return mean, None
    n, km, d_out = mu.shape
    k = terms.gmr.cond_cov.shape[0]
    h_k = h.reshape(n, k, km // k).sum(axis=2)
    within = (h_k @ terms.gmr.cond_cov.reshape(k, d_out * d_out)).reshape(
        n, d_out, d_out
    )
    dev = wrap_signed(mu - mean[:, None, :], terms.period_out)
    between = np.einsum("nko,nkp->nop", dev * h[:, :, None], dev)
    return mean, _gauss.symmetrize(within + between)


def gmr_moments_row(
    terms: WrappedGMRTerms, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gmr_moments` for one query, with the fewest numpy calls.

    The same formulas, written without column masks: with ``1 / r = 0`` on
    non-periodic columns, the wrap of a deviation subtracts exactly 0 there and
    the circular mean reduces to the arithmetic mean (its reference angle is 0).

    Parameters
    ----------
    terms : WrappedGMRTerms
    x : ndarray of shape (D_in,)

    Returns
    -------
    mean : ndarray of shape (D_out,)
    cov : ndarray of shape (D_out, D_out)
    """
    g = terms.gmr
    k, d_out = terms.mean_out.shape
    r_in, r_out, inv_out = terms.period_in, terms.period_out, terms.inv_period_out
    diff = x - g.mean_in
    diff -= r_in * np.rint(diff * terms.inv_period_in)  # (K, D_in), nearest image
    a = (g.inv_chol_in @ diff[:, :, None])[:, None, :, 0] - terms.whitened_offsets
    log_p = terms.log_const[:, None] - 0.5 * (a * a).sum(axis=2)  # (K, M)
    h = np.exp(log_p - log_p.max())
    h /= h.sum()
    mu = (g.slope @ diff[:, :, None])[:, :, 0] + terms.mean_out
    mu = (mu[:, None, :] - terms.slope_offsets).reshape(-1, d_out)  # eq. 3.2.1
    h_k = h.sum(axis=1)
    h = h.ravel()
    # Circular mean (see circular_mean): resultant direction, then one step.
    theta = mu * (2.0 * np.pi * inv_out)
    ref = np.arctan2(h @ np.sin(theta), h @ np.cos(theta)) * (r_out / (2.0 * np.pi))
    dev = mu - ref
    dev -= r_out * np.rint(dev * inv_out)
    mean = ref + h @ dev
    mean -= r_out * np.floor(mean * inv_out)
    mean = np.where(mean >= r_out, mean - r_out, mean)  # r_out = 0: no change
    dev = mu - mean
    dev -= r_out * np.rint(dev * inv_out)
    cov = (h_k @ g.cond_cov.reshape(k, -1)).reshape(d_out, d_out) + (dev.T * h) @ dev
    return mean, _gauss.symmetrize(cov)


# ------------------------------------------------------------------- estimator
class WrappedGMM(GMM):
    """Gaussian mixture model for data with periodic columns (report §2.3, §3.2).

    Each component is a wrapped normal on the periodic columns of ``[X, y]``: the
    Gaussian replicated on a lattice of period offsets (eq. 2.3.1-2.3.4). EM
    (eq. 2.3.5-2.3.8) normalizes the responsibilities over the lattice offsets
    and the components together (DESIGN.md erratum) and keeps the means inside
    one period. ``predict`` is wrapped GMR (eq. 3.2.1): a periodic input such as
    a gait phase drives the outputs without a jump where the phase wraps, and
    periodic outputs are averaged on the circle.

    With no periodic column (``period=None``), every computation is that of
    :class:`~skpbd.mixture.GMM`, whose results it then reproduces exactly.

    Parameters
    ----------
    n_components : int, default=1
        Number of wrapped Gaussians K.
    period : None, float or sequence of (float or None), default=None
        Period ``r_j`` of each column of the joint data ``[X, y]`` (inputs first,
        then outputs). ``None`` or ``0`` marks a column as not periodic; a scalar
        makes every column periodic with that period; a sequence must have one
        entry per column. Values of a periodic column are taken modulo its period
        (data in ``[-pi, pi)`` and in ``[0, 2 pi)`` are the same data).
    n_tiles : int, default=1
        ``u`` of eq. 2.3.1: neighbouring periods summed on each side of the nearest
        image, for every periodic column; the lattice has
        ``(2 n_tiles + 1) ** n_periodic`` offsets. The nearest image is always
        used, so ``n_tiles=0`` is still periodic (the "nearest image"
        approximation); 1 or 2 suffice when the component standard deviations are
        below about a quarter of the period. At most ``MAX_OFFSETS`` (10,000)
        offsets are accepted.
    covariance_type, reg_covar, eigenvalue_floor, max_iter, tol, n_init, \
init_params, init_column, weights_init, means_init, precisions_init, \
random_state, warm_start, verbose, verbose_interval
        As in :class:`~skpbd.mixture.GMM`. The ``'kmeans'`` and ``'k-means++'``
        initializations cluster periodic columns through their embedding on a
        circle of the same circumference, so clusters that straddle the wrap stay
        whole; ``means_init`` is wrapped into one period.

    Attributes
    ----------
    weights_ : ndarray of shape (K,)
    means_ : ndarray of shape (K, D)
        Periodic columns in ``[0, r_j)``.
    covariances_ : ndarray of shape (K, D, D)
        Covariances of the Gaussians before wrapping.
    precisions_, precisions_cholesky_ : ndarray of shape (K, D, D)
    period_ : ndarray of shape (D,)
        Validated periods, ``0.0`` for non-periodic columns.
    lattice_ : ndarray of shape (M, D)
        Offsets ``v_m`` of eq. 2.3.2, relative to the nearest image.
    converged_, n_iter_, lower_bound_, n_features_in_, feature_names_in_, \
n_outputs_
        As in :class:`~skpbd.mixture.GMM`.

    Notes
    -----
    Departures from the report, each checked numerically in the tests:

    * the responsibilities of eq. 2.3.5 and the GMR weights of eq. 3.2.1
      normalize over offsets and components together;
    * the lattice is centred on the nearest image of every component mean, so
      the truncated density is exactly periodic in the data and the means (see
      the module docstring); with enough tiles it integrates to 1 over one period;
    * periodic outputs of GMR are averaged on the circle (eq. 3.2.1 as printed
      averages them linearly).

    ``sample`` wraps the Gaussian draws into one period, which samples the exact
    (untruncated) wrapped mixture.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.mixture import WrappedGMM
    >>> phase = np.linspace(0, 2 * np.pi, 300, endpoint=False)[:, None]
    >>> y = np.c_[np.sin(phase[:, 0]), np.cos(2 * phase[:, 0])]
    >>> model = WrappedGMM(8, period=[2 * np.pi, None, None], random_state=0)
    >>> mean = model.fit(phase, y).predict(np.array([[0.0], [2 * np.pi - 1e-9]]))
    >>> bool(np.abs(mean[0] - mean[1]).max() < 1e-6)
    True
    """

    def __init__(
        self,
        n_components=1,
        *,
        period=None,
        n_tiles=1,
        covariance_type="full",
        reg_covar=1e-6,
        eigenvalue_floor=None,
        max_iter=100,
        tol=1e-3,
        n_init=1,
        init_params="kmeans",
        init_column=0,
        weights_init=None,
        means_init=None,
        precisions_init=None,
        random_state=None,
        warm_start=False,
        verbose=0,
        verbose_interval=10,
    ):
        super().__init__(
            n_components,
            covariance_type=covariance_type,
            reg_covar=reg_covar,
            eigenvalue_floor=eigenvalue_floor,
            max_iter=max_iter,
            tol=tol,
            n_init=n_init,
            init_params=init_params,
            init_column=init_column,
            weights_init=weights_init,
            means_init=means_init,
            precisions_init=precisions_init,
            random_state=random_state,
            warm_start=warm_start,
            verbose=verbose,
            verbose_interval=verbose_interval,
        )
        self.period = period
        self.n_tiles = n_tiles

    # ----------------------------------------------------------------- hooks
    @property
    def _periodic(self) -> bool:
        return bool((self.period_ > 0).any())

    def _check_model_params(self, Z):
        super()._check_model_params(Z)
        self.period_ = check_period(self.period, Z.shape[1])
        self._n_tiles = check_int(self.n_tiles, "n_tiles", low=0)
        n_periodic = int((self.period_ > 0).sum())
        n_offsets = (2 * self._n_tiles + 1) ** n_periodic
        if n_offsets > MAX_OFFSETS:
            raise ValueError(
                f"n_tiles={self._n_tiles} with {n_periodic} periodic columns makes a "
                f"lattice of (2 * n_tiles + 1) ** {n_periodic} = {n_offsets} offsets; "
                f"at most {MAX_OFFSETS} are supported. Lower n_tiles or mark fewer "
                "columns as periodic in period."
            )
        self.lattice_ = lattice(self.period_, self._n_tiles)

    def _em_data(self, Z):
        return wrap(Z, self.period_) if self._periodic else super()._em_data(Z)

    def _init_matrix(self, Z) -> np.ndarray:
        """Periodic columns as points on a circle of circumference ``r``."""
        periodic = self.period_ > 0
        if not periodic.any():
            return Z
        r = self.period_[periodic]
        theta = (2.0 * np.pi / r) * Z[:, periodic]
        radius = r / (2.0 * np.pi)
        circle = np.hstack([radius * np.cos(theta), radius * np.sin(theta)])
        return np.hstack([Z[:, ~periodic], circle])

    def _init_from_resp(self, data, resp) -> None:
        if not self._periodic:
            super()._init_from_resp(data, resp)
            return
        # Images around each cluster's circular mean, so a cluster that straddles
        # the wrap is not averaged to the middle of the period.
        nk = resp.sum(axis=0) + _EPS_NK
        weights = (resp / nk).T  # (K, N), columns sum to one
        values = np.broadcast_to(data, (resp.shape[1],) + data.shape)
        ref = circular_mean(values, weights, self.period_, axis=1)
        zero = np.zeros((1, data.shape[1]))
        self._update(data, resp[:, None, :], ref, zero)

    def _apply_user_init(self) -> None:
        super()._apply_user_init()
        if self._periodic:
            self.means_ = wrap(self.means_, self.period_)

    def _m_step(self, data, resp):
        """M-step, eq. 2.3.6-2.3.8, on the images weighted by the last E-step."""
        if not self._periodic:
            super()._m_step(data, resp)
            return
        self._update(data, resp, self.means_, self.lattice_)

    def _update(self, data, resp, ref, offsets) -> None:
        weights, means, cov = m_step(
            data, resp, ref, self.period_, offsets, self.reg_covar, self.covariance_type
        )
        if self.eigenvalue_floor is not None:
            cov = _gauss.eigenvalue_floor(cov, self.eigenvalue_floor)
        self.weights_ = weights
        self.means_ = means
        self._set_covariances(cov)

    def _weighted_log_prob(self, data):
        """Summands of eq. 2.3.3-2.3.4, shape (N, M, K) (or (N, K) if not periodic)."""
        if not self._periodic:
            return super()._weighted_log_prob(data)
        u = self.precisions_cholesky_  # U = L^{-T}
        log_det = -2.0 * np.log(np.diagonal(u, axis1=1, axis2=2)).sum(axis=1)
        return wrapped_log_prob(
            data,
            self.weights_,
            self.means_,
            np.swapaxes(u, -1, -2),
            log_det,
            self.period_,
            self.lattice_,
        )

    def _input_log_marginal(self, X) -> np.ndarray:
        """The wrapped marginal ``log P(x)`` of the inputs (eq. 2.3.3)."""
        if self._wrapped_terms_ is None:
            return super()._input_log_marginal(X)
        return gmr_log_marginal(self._wrapped_terms_, X)

    # ------------------------------------------------------------ generating
    def sample(self, n_samples: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Draw samples of ``[X, y]``, periodic columns wrapped into one period.

        Parameters
        ----------
        n_samples : int, default=1

        Returns
        -------
        Z : ndarray of shape (n_samples, n_features + n_outputs)
        labels : ndarray of shape (n_samples,)
        """
        Z, labels = super().sample(n_samples)
        return wrap(Z, self.period_), labels

    # ------------------------------------------------------------ regression
    def _after_fit(self) -> None:
        super()._after_fit()
        self._wrapped_terms_ = None
        if self.n_outputs_ and self._periodic:
            n_in = self.n_features_in_
            self._wrapped_terms_ = self._wrapped_gmr_terms(
                np.arange(n_in), np.arange(n_in, self._n_joint)
            )

    def _wrapped_gmr_terms(self, in_idx, out_idx) -> WrappedGMRTerms:
        return gmr_terms(
            self.weights_,
            self.means_,
            self.covariances_,
            self.period_,
            self._n_tiles,
            in_idx,
            out_idx,
        )

    def _regress(self, X, return_cov: bool):
        """Wrapped GMR (eq. 3.2.1) for validated queries.

        Periodic outputs are returned inside one period, averaged on the circle;
        the covariance is then that of the unwrapped displacement from the
        returned mean (see :func:`gmr_moments`).
        """
        if self._wrapped_terms_ is None:
            return super()._regress(X, return_cov)
        if X.shape[0] == 1:
            mean, cov = gmr_moments_row(self._wrapped_terms_, X[0])
            return mean[None], cov[None]
        return gmr_moments(self._wrapped_terms_, X, return_cov)

    def _input_posterior(self, X) -> np.ndarray:
        """Posterior of each component given x, summed over the lattice."""
        if self._wrapped_terms_ is None:
            return super()._input_posterior(X)
        h, _ = gmr_conditional(self._wrapped_terms_, X)
        return h.reshape(len(X), self.n_components, -1).sum(axis=2)

    def condition(self, X_in, in_features, out_features=None) -> ConditionalMixture:
        """Condition the fitted wrapped density on any of its columns.

        Parameters
        ----------
        X_in : array-like of shape (N, len(in_features))
        in_features : sequence of int or str
        out_features : sequence of int or str, default=None

        Returns
        -------
        ConditionalMixture
            With ``K * M_in`` components, one per component and input offset
            (column ``i * M_in + m``); their means are in each component's
            unwrapped chart, while ``mean`` and ``covariance`` are those of
            :meth:`predict`.
        """
        check_is_fitted(self)
        if not self._periodic:
            return super().condition(X_in, in_features, out_features)
        in_idx, out_idx, X_in = self._condition_args(X_in, in_features, out_features)
        terms = self._wrapped_gmr_terms(in_idx, out_idx)
        weights, means = gmr_conditional(terms, X_in)
        mean, cov = gmr_moments(terms, X_in, return_cov=True)
        covs = np.repeat(terms.gmr.cond_cov, terms.offsets_in.shape[0], axis=0)
        return ConditionalMixture(weights, means, covs, mean, cov)
