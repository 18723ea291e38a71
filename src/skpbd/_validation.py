"""Argument checks shared by the estimators, and the fast lane for online use.

The fast lane (DESIGN.md: online use is a first-class path) is three thin
callers, each in front of the scikit-learn machinery it shortens, never a copy
of it: anything but the plain case goes through scikit-learn itself.

* :func:`fast_rows`: query rows for predict/transform (``validate_data`` with
  ``reset=False``);
* :func:`fast_fit_rows`: the inputs ``X`` of a fit whose ``y`` scikit-learn's
  validation does not take (``validate_data`` with ``reset=True``);
* :class:`FastTransformMixin`: ``transform`` without the ``set_output``
  wrapper while no output container is configured.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from numbers import Integral, Real

import numpy as np
from sklearn import get_config
from sklearn.base import BaseEstimator, TransformerMixin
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
        # One row (a control tick): its few entries as Python floats, cheaper
        # than a numpy reduction. Else a finite sum proves every entry finite
        # (NaN and inf propagate); only when it is not (or it overflowed) is
        # each entry looked at.
        if X.shape[0] == 1:
            finite = all(map(math.isfinite, X[0].tolist()))
        else:
            finite = math.isfinite(X.sum()) or np.isfinite(X).all()
        if not finite:
            raise ValueError("Input X contains NaN or infinity.")
        return X
    return validate_data(estimator, X, reset=False, dtype=np.float64)


def fast_fit_rows(estimator, X) -> np.ndarray:
    """Validate the inputs of a fit, with a fast lane for plain float64 arrays.

    What ``validate_data(estimator, X, dtype=np.float64, ensure_min_samples=1)``
    does for a C- or F-ordered float64 2-D ``ndarray`` with at least one row
    and column: refuse NaN and inf, set ``n_features_in_`` and remove a stale
    ``feature_names_in_``, for a tenth of the cost (5% of a whole TPGMM fit,
    measured). Anything else (lists, DataFrames, other dtypes, sparse input)
    goes through ``validate_data`` itself. For fits whose ``y`` scikit-learn's
    validation does not take (a tensor); the caller checks ``y``.

    Parameters
    ----------
    estimator : estimator being fitted
    X : array-like of shape (N, n_features)

    Returns
    -------
    ndarray of shape (N, n_features), dtype float64
    """
    if (
        type(X) is np.ndarray
        and X.dtype == np.float64
        and X.ndim == 2
        and X.shape[0] > 0
        and X.shape[1] > 0
    ):
        # A finite sum proves every entry finite; only otherwise look at each.
        if not math.isfinite(X.sum()) and not np.isfinite(X).all():
            raise ValueError("Input X contains NaN or infinity.")
        estimator.n_features_in_ = X.shape[1]
        if hasattr(estimator, "feature_names_in_"):
            del estimator.feature_names_in_
        return X
    return validate_data(estimator, X, dtype=np.float64, ensure_min_samples=1)


# --------------------------------------------------------- output containers
# scikit-learn wraps every transformer's ``transform`` so that ``set_output``
# can turn its ndarray into a DataFrame; the wrapper looks the configuration up
# on every call (about 3 us, a twentieth of a control tick). The setting of one
# estimator is read from where ``set_output`` stores it, an attribute that is
# not public API: _READABLE records, once at import, whether ``set_output``
# still stores it there; if not (a future scikit-learn), every call takes the
# wrapped path: slower, never wrong.

_CONFIG_ATTRIBUTE = "_sklearn_output_config"


class _Probe(TransformerMixin, BaseEstimator):
    def transform(self, X):
        return X

    def get_feature_names_out(self, input_features=None):
        return input_features


def _config_is_readable() -> bool:
    """Whether ``set_output`` stores the container in :data:`_CONFIG_ATTRIBUTE`."""
    probe = _Probe().set_output(transform="pandas")
    return vars(probe).get(_CONFIG_ATTRIBUTE, {}).get("transform") == "pandas"


_READABLE = _config_is_readable()


def plain_output(estimator) -> bool:
    """True when ``estimator.transform`` must return its plain ndarray.

    The estimator's own ``set_output`` setting wins over the global
    ``transform_output``, as in scikit-learn.
    """
    if not _READABLE:
        return False
    config = vars(estimator).get(_CONFIG_ATTRIBUTE)
    if config and "transform" in config:
        return config["transform"] == "default"
    return get_config()["transform_output"] == "default"


def _lean_transform(wrapped: Callable) -> Callable:
    """A dispatcher in front of a ``transform`` that ``set_output`` wrapped.

    When :func:`plain_output` holds it calls the undecorated method (the
    wrapper's ``__wrapped__``) and returns its ndarray; otherwise the wrapped
    method, so containers behave exactly as scikit-learn makes them. Its
    signature is the undecorated method's, so metadata routing
    (``set_transform_request``) sees the same arguments. A method without
    ``__wrapped__`` is returned unchanged.
    """
    raw = getattr(wrapped, "__wrapped__", None)
    if raw is None:
        return wrapped

    @functools.wraps(raw)
    def transform(self, X, *args, **kwargs):
        if plain_output(self):
            return raw(self, X, *args, **kwargs)
        return wrapped(self, X, *args, **kwargs)

    return transform


class FastTransformMixin(TransformerMixin):
    """``transform`` that skips the ``set_output`` wrapper while it is idle.

    Every class that inherits from it and defines ``transform`` (the class
    itself and each subclass that overrides it) gets, when the class is
    created and after scikit-learn's own wrapping, a dispatcher in front of
    its ``transform``: with no output container configured for the estimator
    or globally, it returns the method's ndarray directly; otherwise it goes
    through scikit-learn's wrapper, so ``set_output(transform="pandas")``
    works exactly as for any transformer. Place it before the other bases.
    """

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)  # scikit-learn wraps transform first
        if "transform" in cls.__dict__:
            cls.transform = _lean_transform(cls.transform)
