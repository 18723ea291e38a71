"""Numeric constants and the log-domain normalizer, defined once for every module.

Each constant carries the reason for its value; modules import them from here
instead of writing the number again.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "BLOCK_ELEMENTS",
    "CANCELLATION_LIMIT",
    "EPS",
    "EXP_FLOOR",
    "TINY_COUNT",
    "exp_normalize",
    "exp_normalize_columns",
    "logsumexp_rows",
    "shifted_exp",
]

EPS = float(np.finfo(float).eps)

# exp() of arguments below about -708 (subnormal or zero results) is tens to
# hundreds of times slower per element in numpy; once components separate, a third
# of the shifted log-probabilities are that small. Clipping them at -700 changes
# the normalizer by less than K * 1e-304 relative (nothing, in float64) and the
# responsibilities by less than 1e-304.
EXP_FLOOR = -700.0

# Elements of one blocked temporary (2**17 float64 = 1 MiB): a block of samples
# and its per-component temporaries stay in the L2 cache.
BLOCK_ELEMENTS = 2**17

# Ratio of a squared offset to the variance it is compared with, above which a
# one-pass (uncentred) second moment loses more than ~EPS * 1e5 ~ 2e-11 relative
# accuracy to cancellation; such terms are recomputed in centred form.
CANCELLATION_LIMIT = 1e5

# Added to every component's responsibility sum so that an empty component divides
# by a tiny positive number instead of zero (10 ulp of a unit weight: no effect on
# any component that holds data).
TINY_COUNT = 10.0 * EPS


def shifted_exp(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``exp(a - peak)`` over every axis but the first, with its row sums and peak.

    Parameters
    ----------
    a : ndarray of shape (N, ...)
        Log-values; every axis after the first is normalized together.

    Returns
    -------
    e : ndarray of shape (N, ...)
        ``exp(a - peak)``, the layout of ``a`` kept.
    total : ndarray of shape (N,)
        Row sums of ``e`` (at least 1).
    peak : ndarray of shape (N,)
        Row maxima of ``a`` (0 where a row is all ``-inf``).
    """
    flat = a.reshape(a.shape[0], -1)
    peak = flat.max(axis=1)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    e = a - peak.reshape((-1,) + (1,) * (a.ndim - 1))
    np.maximum(e, EXP_FLOOR, out=e)
    np.exp(e, out=e)
    return e, e.reshape(a.shape[0], -1).sum(axis=1), peak


def exp_normalize_columns(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In place, ``w <- exp(w - peak)`` for a (K, B) block of log-values.

    Parameters
    ----------
    w : ndarray of shape (K, B)
        Log-values, components first; overwritten.

    Returns
    -------
    total : ndarray of shape (B,)
        Column sums of the result, so that ``log(total) + peak`` is the
        log-normalizer and ``w / total`` the normalized weights.
    peak : ndarray of shape (B,)
        Column maxima (0 where a column is all ``-inf``).
    """
    peak = w.max(axis=0)
    # A finite sum proves every peak finite (the common case, in one call).
    if not math.isfinite(np.add.reduce(peak)):
        peak[~np.isfinite(peak)] = 0.0
    w -= peak
    np.maximum(w, EXP_FLOOR, out=w)
    np.exp(w, out=w)
    return np.add.reduce(w, axis=0), peak  # (no ndarray.sum wrapper: ~1 us)


def exp_normalize(v: np.ndarray, peak: float) -> np.ndarray:
    """Normalized weights ``exp(v - peak) / sum(exp(v - peak))`` of one vector.

    The one-row size of :func:`exp_normalize_columns`, for a control tick: with
    K log-values the clipping at :data:`EXP_FLOOR` buys nothing, so it is left
    out (the result differs by less than ``K * 1e-304``).

    Parameters
    ----------
    v : ndarray of shape (K,)
        Log-values; overwritten.
    peak : float
        ``v.max()``, finite (the caller has checked it).

    Returns
    -------
    ndarray of shape (K,)
        ``v`` itself, now summing to one.
    """
    v -= peak
    np.exp(v, out=v)
    # Summed in order as Python floats (cheaper than a reduction for K values,
    # and the order of exp_normalize_columns' sum over the components).
    v /= sum(v.tolist())
    return v


def logsumexp_rows(a: np.ndarray) -> np.ndarray:
    """``log sum exp`` over every axis but the first.

    Parameters
    ----------
    a : ndarray of shape (N, ...)

    Returns
    -------
    ndarray of shape (N,)
    """
    _, total, peak = shifted_exp(a)
    return np.log(total) + peak
