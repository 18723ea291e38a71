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
  ``mu_k + wrap(xi - mu_k) - v_m`` built around the current means, reduced to
  the weighted statistics of :mod:`._stats` (:func:`lattice_stats`) and turned
  into parameters by the M-step every Gaussian mixture shares; the updated
  means are then wrapped back into one period, which leaves the density unchanged
  because it is periodic in ``mu_k``. As the window of images is re-centred at
  every E-step, this is EM for the untruncated wrapped model up to the neglected
  images (the tests check that the log-likelihood never decreases).

The functions here are the model's batched kernels: the lattice is one axis of
every array, never a Python loop (the E-step only walks over blocks of samples,
to keep its temporaries in cache).
"""

from __future__ import annotations

import numpy as np

from .. import _gauss
from .._numeric import BLOCK_ELEMENTS, TINY_COUNT
from ._stats import MomentStats
from ._stats import m_step as stats_m_step

# Largest lattice accepted: (2 n_tiles + 1) ** n_periodic grows geometrically, and
# every E-step holds an (N, M, K) array.
MAX_OFFSETS = 10_000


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

    The grid spans the periodic columns only: ``M`` depends on how many columns
    are periodic, never on how many there are (any number of non-periodic
    columns is fine).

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
        non-periodic features, the zero offset comes first, and the last
        periodic column varies fastest.
    """
    periodic = np.flatnonzero(period > 0)
    s = 2 * n_tiles + 1
    steps = np.arange(-n_tiles, n_tiles + 1, dtype=float)
    # Zero first: with n_tiles = 0 or no periodic feature the lattice is [0].
    steps = steps[np.argsort(np.abs(steps), kind="stable")]
    p = len(periodic)
    # Row m holds the base-s digits of m, most significant first (no meshgrid,
    # whose arrays are limited to 32 or 64 dimensions).
    place = s ** np.arange(p - 1, -1, -1, dtype=np.int64)
    digits = (np.arange(s**p, dtype=np.int64)[:, None] // place) % s
    out = np.zeros((s**p, len(period)))
    out[:, periodic] = steps[digits] * period[periodic]
    return out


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


def wrap_signed(
    diff: np.ndarray, period: np.ndarray, inv_period: np.ndarray | None = None
) -> np.ndarray:
    """Map the periodic columns of a difference into ``[-r/2, r/2]``.

    Parameters
    ----------
    diff : ndarray of shape (..., D)
    period : ndarray of shape (D,)
    inv_period : ndarray of shape (D,), optional
        :func:`inverse_period` of ``period``, when the caller keeps it (and
        calls this only with a periodic column: without one the result is
        ``diff``, computed).

    Returns
    -------
    ndarray of shape (..., D)
        The nearest-image difference; non-periodic columns are unchanged.
    """
    if inv_period is None:
        inv_period = inverse_period(period)
        if not inv_period.any():
            return diff
    # Whole-array arithmetic (no column gather): the inverse period is 0 on
    # non-periodic columns, which then lose exactly 0 * 0.
    return diff - period * np.rint(diff * inv_period)


def inverse_period(period: np.ndarray) -> np.ndarray:
    """``1 / r`` on periodic columns, 0 elsewhere, shape (D,)."""
    return np.divide(1.0, period, out=np.zeros_like(period), where=period > 0)


def circular_mean(
    values: np.ndarray,
    weights: np.ndarray,
    period: np.ndarray,
    periodic: np.ndarray | None = None,
    columns: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Weighted means over the first axis that respect the wrap on periodic columns.

    Periodic columns: the direction of the weighted resultant vector,
    ``atan2(sum w sin theta, sum w cos theta)`` with ``theta = 2 pi x / r``, refined
    by one weighted mean of the nearest-image deviations around it (so that the
    deviations of the values average to zero in the local chart, as the moment
    matching of GMR needs). Other columns: the weighted arithmetic mean.

    The layout is the GMR kernel's (averaged axis first, the B means last), so
    that every sum adds contiguous rows.

    Parameters
    ----------
    values : ndarray of shape (M, D, B)
        ``M`` values of each of ``B`` means.
    weights : ndarray of shape (M, B)
        Non-negative, each column summing to one.
    period : ndarray of shape (D,)
    periodic : ndarray of int, optional
        ``np.flatnonzero(period > 0)``, when the caller keeps it.
    columns : tuple of three ndarrays of shape (P, 1), optional
        :func:`periodic_columns` of ``period`` and ``periodic``, when the
        caller keeps them.

    Returns
    -------
    ndarray of shape (D, B)
        Periodic columns in ``[0, r)``.
    """
    if periodic is None:
        periodic = np.flatnonzero(period > 0)
    w = weights[:, None, :]
    add = np.add.reduce  # the sums over the first axis, without ndarray.sum's wrapper
    if not len(periodic):
        return add(w * values, axis=0)
    d = values.shape[1]
    r, to_angle, to_value = columns or periodic_columns(period, periodic)
    picked = values[:, periodic]
    theta = picked * to_angle
    # The arithmetic means and the resultant vectors in one weighted sum.
    sums = add(w * np.concatenate([values, np.sin(theta), np.cos(theta)], axis=1), 0)
    mean, sin, cos = sums[:d], sums[d : d + len(r)], sums[d + len(r) :]
    ref = np.arctan2(sin, cos)
    ref *= to_value
    dev = picked - ref
    dev -= r * np.rint(dev / r)
    circ = np.mod(add(w * dev, axis=0) + ref, r)
    # np.mod rounds tiny negative numbers up to exactly r (as in wrap).
    np.subtract(circ, r, out=circ, where=circ >= r)
    mean[periodic] = circ
    return mean


def periodic_columns(
    period: np.ndarray, periodic: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``r``, ``2 pi / r`` and ``r / (2 pi)`` of the periodic columns, (P, 1) each."""
    r = period[periodic, None]
    return r, 2.0 * np.pi / r, r / (2.0 * np.pi)


def nearest_images(data: np.ndarray, ref: np.ndarray, period: np.ndarray) -> np.ndarray:
    """Nearest-image differences ``wrap(xi_n - ref_k)``, shape (K, N, D)."""
    return wrap_signed(data[None, :, :] - ref[:, None, :], period)


def lattice_maha(
    a: np.ndarray,
    b: np.ndarray,
    parts: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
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
    parts : tuple of two ndarrays, optional
        :func:`lattice_parts` of ``b``, when the caller keeps them.

    Returns
    -------
    ndarray of shape (K, N, M)
    """
    if b.shape[1] == 1:  # the lattice [0] (no periodic column here): |a|^2
        return np.add.reduce(a * a, axis=2, keepdims=True)
    neg2_bt, b_sq = parts or lattice_parts(b)
    maha = a @ neg2_bt  # (K, N, M)
    maha += np.einsum("knd,knd->kn", a, a)[:, :, None]
    maha += b_sq
    return np.maximum(maha, 0.0, out=maha)


def lattice_parts(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`lattice_maha` needs of the whitened offsets ``b`` (K, M, D) alone.

    ``-2 b^T`` (K, D, M) (the factor is exact: ``a @ (-2 b^T)`` is ``-2 (a @
    b^T)`` bit for bit) and ``|b|^2`` (K, 1, M).
    """
    return -2.0 * np.swapaxes(b, -1, -2), np.einsum("kmd,kmd->km", b, b)[:, None, :]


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
    rows = max(1, BLOCK_ELEMENTS // (k * m))
    for start in range(0, n, rows):
        block = slice(start, start + rows)
        white = nearest_images(data[block], means, period) @ inv_t
        maha = lattice_maha(white, white_offsets)
        out[block] = np.transpose(const - 0.5 * maha, (1, 2, 0))
    return out


def lattice_stats(
    data: np.ndarray,
    resp: np.ndarray,
    ref: np.ndarray,
    period: np.ndarray,
    offsets: np.ndarray,
) -> MomentStats:
    """The weighted statistic of the lattice images (eq. 2.3.6-2.3.8).

    The images ``x_nmk = c_k + d_nk - v_m``, ``d_nk = wrap(xi_n - c_k)``, are
    the points the E-step weighted (``c`` = ``ref`` on periodic columns, 0
    elsewhere). With ``rho_nk = sum_m h_nmk`` and ``c_mk = sum_n h_nmk``, their
    weighted mean is ``c_k + (sum_n rho_nk d_nk - sum_m c_mk v_m) / N_k`` and,
    with ``e_nk = d_nk - (mu_k - c_k)``, their weighted covariance is ``(sum_n
    rho e e^T - C - C^T + sum_m c v v^T) / N_k`` where ``C = sum_nm h e v^T``:
    matrix products of the responsibilities, no array of images.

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

    Returns
    -------
    MomentStats
        ``mean`` (K, D) about ``origin`` (K, D), the centres, in the unwrapped
        chart around ``ref``; ``cov`` (K, D, D). Merged and scaled like any
        statistic of :mod:`skpbd.mixture._stats`.
    """
    # Non-periodic columns are taken around 0, so that d is the raw data there.
    centre = np.where(period > 0, ref, 0.0)
    diff = nearest_images(data, centre, period)  # (K, N, D)
    r = np.moveaxis(resp, -1, 0)  # (K, N, M)
    rho = r.sum(axis=2)  # (K, N)
    c = r.sum(axis=1)  # (K, M)
    count = rho.sum(axis=1)
    nk = count + TINY_COUNT
    shift = (np.einsum("kn,knd->kd", rho, diff) - c @ offsets) / nk[:, None]
    e = diff - shift[:, None, :]  # eq. 2.3.7: mu_k = centre_k + shift_k
    et = np.swapaxes(e, 1, 2)
    cross = (et @ r) @ offsets  # (K, D, D)
    scatter = (et * rho[:, None, :]) @ e - cross - np.swapaxes(cross, 1, 2)
    scatter += np.einsum("km,md,me->kde", c, offsets, offsets)
    scatter /= nk[:, None, None]  # eq. 2.3.8
    return MomentStats(count, shift, _gauss.symmetrize(scatter), centre)


def m_step(
    data: np.ndarray,
    resp: np.ndarray,
    ref: np.ndarray,
    period: np.ndarray,
    offsets: np.ndarray,
    reg_covar: float,
    covariance_type: str = "full",
    eigenvalue_floor: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M-step of the wrapped GMM, eq. 2.3.6-2.3.8: :func:`lattice_stats`, then the
    shared M-step from statistics (:func:`skpbd.mixture._stats.m_step`).

    Parameters
    ----------
    data, resp, ref, period, offsets
        As in :func:`lattice_stats`.
    reg_covar : float
        Tikhonov term (eq. 2.1.2) added to the covariances computed here.
    covariance_type : {"full", "diag", "tied", "spherical"}, default="full"
    eigenvalue_floor : float or None, default=None
        Eq. 2.1.1, after the Tikhonov term.

    Returns
    -------
    weights : ndarray of shape (K,)
    means : ndarray of shape (K, D)
        Periodic columns wrapped into one period.
    covariances : ndarray of shape (K, D, D)
        Full matrices whatever ``covariance_type``.
    """
    stats = lattice_stats(data, resp, ref, period, offsets)
    return m_step_from_stats(
        stats, period, reg_covar, covariance_type, eigenvalue_floor
    )


def m_step_from_stats(
    stats: MomentStats,
    period: np.ndarray,
    reg_covar: float,
    covariance_type: str = "full",
    eigenvalue_floor: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The shared M-step (:func:`skpbd.mixture._stats.m_step`) on statistics of
    lattice images, with the periodic means wrapped into one period (eq. 2.3.6).

    Parameters
    ----------
    stats : MomentStats
        From :func:`lattice_stats`, or summed / averaged such statistics.
    period : ndarray of shape (D,)
    reg_covar, covariance_type, eigenvalue_floor
        As in :func:`m_step`.

    Returns
    -------
    weights, means, covariances
        As in :func:`m_step`.
    """
    weights, means, covariances = stats_m_step(
        stats, covariance_type, reg_covar, eigenvalue_floor
    )
    return weights, wrap(means, period), covariances


# ---------------------------------------------------------------- wrapped GMR
