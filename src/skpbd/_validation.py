"""Argument checks shared by the estimators, and the one-row fast lane."""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np
from sklearn.utils.validation import validate_data


def check_int(
    value, name: str, *, low: int | None = None, high: int | None = None
) -> int:
    """Return ``value`` as int or raise ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ValueError(f"{name} must be an integer; got {value!r}.")
    if low is not None and value < low:
        raise ValueError(f"{name} must be >= {low}; got {value}.")
    if high is not None and value > high:
        raise ValueError(f"{name} must be <= {high}; got {value}.")
    return int(value)


def check_real(
    value, name: str, *, low: float | None = None, strict: bool = False
) -> float:
    """Return ``value`` as a finite float or raise ValueError naming ``name``.

    ``low`` is a lower bound, exclusive when ``strict``.
    """
    if isinstance(value, bool) or not isinstance(value, Real) or not np.isfinite(value):
        raise ValueError(f"{name} must be a finite real number; got {value!r}.")
    if low is not None and (value <= low if strict else value < low):
        if low == 0:
            kind = "positive (> 0)" if strict else "non-negative (>= 0)"
        else:
            kind = f"{'>' if strict else '>='} {low}"
        raise ValueError(f"{name} must be a finite {kind} number; got {value!r}.")
    return float(value)


def check_choice(value, name: str, choices) -> str:
    """Raise ValueError unless ``value`` is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}; got {value!r}.")
    return value


def as_float_array(value, name: str) -> np.ndarray:
    """``value`` as a float64 array, refusing complex and non-numeric input.

    ``np.asarray(value, dtype=float)`` would drop the imaginary part of complex
    input with only a ``ComplexWarning``; here it is a ``ValueError`` naming the
    argument. A float64 array is returned as it is (no copy).

    Parameters
    ----------
    value : array-like
    name : str
        Name of the argument, for the error message.

    Returns
    -------
    ndarray of dtype float64
    """
    if type(value) is np.ndarray and value.dtype == np.float64:
        return value
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists and the like
        raise ValueError(f"{name} must be a numeric array; got {value!r}.") from exc
    if arr.dtype.kind == "c":
        raise ValueError(f"{name} must be real; got a complex array.")
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be a numeric array; got dtype {arr.dtype}.")
    return arr.astype(np.float64, copy=False)


def check_array_finite(arr, name: str, shape: tuple | None = None) -> np.ndarray:
    """Float array with an optional exact shape, refusing complex, NaN and inf."""
    arr = as_float_array(arr, name)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}; got {arr.shape}.")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or infinite values.")
    return arr


def fast_rows(estimator, X, n_columns: int) -> np.ndarray:
    """Validate query rows, with a fast lane for plain float64 arrays.

    Robots query a fitted model once per control tick; scikit-learn's generic
    validation costs tens of microseconds per call. A C-contiguous float64
    ``ndarray`` of the right width (or a 1-D row, refused as scikit-learn does)
    is checked here directly for shape and finiteness; anything else (lists,
    DataFrames, other dtypes, sparse input) goes through ``validate_data``, which
    also checks feature names.

    Parameters
    ----------
    estimator : fitted estimator
    X : array-like of shape (N, n_columns)
    n_columns : int
        Expected width.

    Returns
    -------
    ndarray of shape (N, n_columns), dtype float64
    """
    if (
        type(X) is np.ndarray
        and X.dtype == np.float64
        and X.ndim == 2
        and X.shape[1] == n_columns
        and X.shape[0] > 0
        and not hasattr(estimator, "feature_names_in_")
    ):
        # A finite sum proves every entry finite (NaN and inf propagate); only
        # when it is not (or it overflowed) is each entry looked at.
        if not math.isfinite(X.sum()) and not np.isfinite(X).all():
            raise ValueError("Input X contains NaN or infinity.")
        return X
    return validate_data(estimator, X, reset=False, dtype=np.float64)
