"""Argument checks shared by the control modules.

Every check raises a ``ValueError`` that names the argument and says what was
expected; none of them returns NaN or silently repairs a matrix beyond removing
rounding-level asymmetry.
"""

from __future__ import annotations

import numpy as np

from .._numeric import EPS
from .._validation import check_real

# Relative asymmetry tolerated in a matrix declared symmetric: rounding from a
# product such as ``L @ L.T`` or an inverse stays many orders below this.
SYMMETRY_RTOL = 1e-8


def as_real_array(value, name: str) -> np.ndarray:
    """``value`` as a finite float64 array, refusing complex and non-numeric input."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged nested lists and the like
        raise ValueError(f"{name} must be a numeric array; got {value!r}.") from exc
    if arr.dtype.kind == "c":
        raise ValueError(f"{name} must be real; got a complex array.")
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be a numeric array; got dtype {arr.dtype}.")
    arr = arr.astype(float, copy=False)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or infinite values.")
    return arr


def check_symmetric(mat: np.ndarray, name: str) -> np.ndarray:
    """Symmetrized copy of stacked square matrices, refusing real asymmetry."""
    if mat.ndim < 2 or mat.shape[-1] != mat.shape[-2]:
        raise ValueError(
            f"{name} must be square, shape (..., n, n); got shape {mat.shape}."
        )
    scale = np.abs(mat).max(axis=(-2, -1), initial=0.0)
    asym = np.abs(mat - np.swapaxes(mat, -1, -2)).max(axis=(-2, -1), initial=0.0)
    if (asym > SYMMETRY_RTOL * scale).any():
        raise ValueError(f"{name} must be symmetric.")
    return 0.5 * (mat + np.swapaxes(mat, -1, -2))


def spd_cholesky(mat: np.ndarray, name: str) -> np.ndarray:
    """Lower Cholesky factors of stacked symmetric positive definite matrices."""
    mat = check_symmetric(mat, name)
    try:
        chol = np.linalg.cholesky(mat)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be symmetric positive definite.") from None
    diag = np.diagonal(chol, axis1=-2, axis2=-1)
    # A pivot at rounding level means the matrix is singular to working precision.
    scale = np.sqrt(np.abs(np.diagonal(mat, axis1=-2, axis2=-1)).max(axis=-1))
    if (diag.min(axis=-1) <= mat.shape[-1] * EPS * scale).any():
        raise ValueError(
            f"{name} must be symmetric positive definite; it is singular to "
            "working precision."
        )
    return chol


def check_psd(mat: np.ndarray, name: str) -> np.ndarray:
    """Symmetrized copy of stacked positive semi-definite matrices."""
    mat = check_symmetric(mat, name)
    if mat.shape[-1] == 0:
        return mat
    eigval = np.linalg.eigvalsh(mat)
    floor = -mat.shape[-1] * 10 * EPS * np.abs(eigval).max(axis=-1, initial=0.0)
    if (eigval.min(axis=-1) < floor).any():
        raise ValueError(f"{name} must be symmetric positive semi-definite.")
    return mat


def cost_matrix(
    value, dim: int, name: str, *, definite: bool, batch: bool = False
) -> np.ndarray:
    """A cost weight given as a scalar (times identity) or as a matrix.

    Parameters
    ----------
    value : float or array-like of shape (dim, dim) or (T, dim, dim)
    dim : int
    name : str
    definite : bool
        Require positive definiteness (control costs) rather than semi-definiteness
        (state costs).
    batch : bool, default=False
        Accept a leading time axis ``(T, dim, dim)``.

    Returns
    -------
    ndarray of shape (dim, dim) or (T, dim, dim)
    """
    arr = as_real_array(value, name)
    if arr.ndim == 0:
        scalar = check_real(float(arr), name, low=0.0, strict=definite)
        return scalar * np.eye(dim)
    ok_ndim = (2, 3) if batch else (2,)
    if arr.ndim not in ok_ndim or arr.shape[-2:] != (dim, dim):
        shape = f"({dim}, {dim})" + (f" or (T, {dim}, {dim})" if batch else "")
        raise ValueError(
            f"{name} must be a scalar or an array of shape {shape}; "
            f"got shape {arr.shape}."
        )
    if definite:
        spd_cholesky(arr, name)
        return check_symmetric(arr, name)
    return check_psd(arr, name)


def leading_feature_names(estimator, input_features, n_dims: int) -> list[str]:
    """Names of the first ``n_dims`` input columns of a fitted transformer.

    ``input_features`` (validated against ``n_features_in_``), else
    ``feature_names_in_``, else ``x0, x1, ...``.
    """
    if input_features is None:
        input_features = getattr(estimator, "feature_names_in_", None)
    if input_features is None:
        return [f"x{i}" for i in range(n_dims)]
    input_features = np.asarray(input_features, dtype=object)
    if input_features.shape != (estimator.n_features_in_,):
        raise ValueError(
            f"input_features must have {estimator.n_features_in_} names; got "
            f"{input_features.shape}."
        )
    return [str(f) for f in input_features[:n_dims]]
