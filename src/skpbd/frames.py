"""Frames of reference as homogeneous transforms (report §6, Fig. 7).

A frame is ``H = [[A, b], [0, 1]]`` of shape ``(D+1, D+1)``: its origin ``b`` and
its basis vectors, the columns of ``A``, both expressed in global coordinates. A
point with local coordinates ``x`` is the global point ``A x + b``; a global point
``y`` has local coordinates ``A^{-1} (y - b)``. ``A`` may be any invertible matrix
(rotation, scaling, shear), not only a rotation.

Task parameters are stacks of frames: ``(N, P, D+1, D+1)``, one set of ``P``
frames per sample, or ``(P, D+1, D+1)``, the same frames for every sample
(broadcast along the sample axis). Keeping them in one sample-aligned array lets
cross-validation splitters and metadata routing index them like ``sample_weight``.
"""

from __future__ import annotations

import functools

import numpy as np

from ._validation import as_float_array

__all__ = [
    "affine_parts",
    "check_frames",
    "from_affine",
    "from_rotation",
    "invert",
    "project",
    "relative_inverse",
    "rotation_2d",
    "unproject",
]

# A frame whose Frobenius condition number ||A||_F ||A^-1||_F exceeds
# 1 / (D * _RCOND_EPS) is numerically singular: its inverse has no correct digit.
_RCOND_EPS = np.finfo(float).eps


def _where(index: tuple[int, ...], n_lead: int) -> str:
    """Describe the position of one frame inside a stack, for error messages."""
    if n_lead == 2:
        return f"sample {index[0]}, frame {index[1]}"
    if n_lead == 1:
        return f"frame {index[0]} (shared by all samples)"
    return f"index {index}"


@functools.cache
def _identity(d: int) -> np.ndarray:
    """``I_d`` (read-only, shared)."""
    eye = np.eye(d)
    eye.flags.writeable = False
    return eye


@functools.cache
def _bottom_row(d: int) -> np.ndarray:
    """``[0, ..., 0, 1]`` of length ``d + 1`` (read-only, shared)."""
    row = np.zeros(d + 1)
    row[d] = 1.0
    row.flags.writeable = False
    return row


def _first_bad(mask: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


def _invert_checked(mats: np.ndarray, name: str, d: int) -> np.ndarray:
    """Inverse of stacked matrices whose leading ``d x d`` block is a frame's ``A``.

    ``mats`` is either ``A`` itself or the homogeneous ``[[A, b], [0, 1]]``, whose
    inverse has ``A^{-1}`` as its leading block. Singular ``A`` are refused with
    their position.
    """
    n_lead = mats.ndim - 2
    try:
        inv = np.linalg.inv(mats)
    except np.linalg.LinAlgError:
        # An exact zero pivot somewhere: find it with the singular values.
        sv = np.linalg.svd(mats[..., :d, :d], compute_uv=False)
        rcond = sv[..., -1] / np.maximum(sv[..., 0], np.finfo(float).tiny)
        index = _first_bad(rcond == rcond.min())
        raise ValueError(
            f"{name}: the matrix A of {_where(index, n_lead)} is singular; every "
            "frame needs an invertible A."
        ) from None
    a, a_inv = mats[..., :d, :d], inv[..., :d, :d]
    limit = 1.0 / (d * _RCOND_EPS) ** 2
    # Squared Frobenius condition numbers; their bound by the totals over the
    # stack (two calls) settles the usual case, the per-frame values name a culprit.
    total = np.vdot(a, a) * np.vdot(a_inv, a_inv)
    if not total < limit:
        with np.errstate(over="ignore", invalid="ignore"):  # 0 * inf: refused
            kappa2 = np.einsum("...ij,...ij->...", a, a) * np.einsum(
                "...ij,...ij->...", a_inv, a_inv
            )
        if not kappa2.max() < limit:  # also catches NaN from overflow
            index = _first_bad(~(kappa2 < limit))
            raise ValueError(
                f"{name}: the matrix A of {_where(index, n_lead)} is singular to "
                f"working precision (condition number {np.sqrt(kappa2[index]):.3g}); "
                "every frame needs an invertible A."
            )
    return inv


def check_frames(
    frames: np.ndarray,
    *,
    n_samples: int | None = None,
    n_frames: int | None = None,
    n_dims: int | None = None,
    name: str = "frames",
) -> np.ndarray:
    """Validate a stack of homogeneous frames and return it as a float array.

    Parameters
    ----------
    frames : array-like of shape (N, P, D+1, D+1) or (P, D+1, D+1)
        Homogeneous transforms ``[[A, b], [0, 1]]``.
    n_samples : int, optional
        Expected ``N`` when ``frames`` has a sample axis.
    n_frames : int, optional
        Expected ``P``.
    n_dims : int, optional
        Expected ``D``.
    name : str, default="frames"
        Argument name used in error messages.

    Returns
    -------
    frames : ndarray of shape (N, P, D+1, D+1) or (P, D+1, D+1)

    Raises
    ------
    ValueError
        On a wrong shape, a count that does not match, a non-finite entry, a last
        row other than ``[0, ..., 0, 1]`` or a singular ``A``; the message names the
        sample and frame at fault.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.frames import check_frames
    >>> check_frames(np.eye(3)[None], n_frames=1).shape
    (1, 3, 3)
    >>> check_frames(np.zeros((1, 3, 3)))
    Traceback (most recent call last):
        ...
    ValueError: ...
    """
    frames, _ = _check_and_invert(
        frames, n_samples=n_samples, n_frames=n_frames, n_dims=n_dims, name=name
    )
    return frames


def _check_and_invert(
    frames: np.ndarray,
    *,
    n_samples: int | None = None,
    n_frames: int | None = None,
    n_dims: int | None = None,
    name: str = "frames",
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`check_frames`, also returning the inverse frames (same shape)."""
    frames = _checked_shape(frames, n_samples, n_frames, n_dims, name)
    d = frames.shape[-1] - 1
    inverse = _invert_if_clearly_valid(frames, d)
    if inverse is None:
        inverse = _diagnose_and_invert(frames, name, d)
    return frames, inverse


def _checked_shape(frames, n_samples, n_frames, n_dims, name: str) -> np.ndarray:
    """``frames`` as a float array of frame stacks with the expected counts."""
    frames = as_float_array(frames, name)
    if frames.ndim not in (3, 4) or frames.shape[-1] != frames.shape[-2]:
        raise ValueError(
            f"{name} must have shape (N, P, D+1, D+1) or (P, D+1, D+1) with square "
            f"homogeneous matrices; got shape {frames.shape}."
        )
    if frames.shape[-1] < 2:
        raise ValueError(
            f"{name} must hold (D+1, D+1) homogeneous matrices with D >= 1; got "
            f"shape {frames.shape}."
        )
    if frames.ndim == 4 and n_samples is not None and frames.shape[0] != n_samples:
        raise ValueError(
            f"{name} has frames for {frames.shape[0]} samples but {n_samples} "
            "samples were given; pass one set of frames per sample, shape "
            "(N, P, D+1, D+1), or one shared set, shape (P, D+1, D+1)."
        )
    if n_frames is not None and frames.shape[-3] != n_frames:
        raise ValueError(
            f"{name} has {frames.shape[-3]} frames (axis -3) but {n_frames} were "
            "expected."
        )
    d = frames.shape[-1] - 1
    if n_dims is not None and d != n_dims:
        raise ValueError(
            f"{name} holds {d + 1}x{d + 1} homogeneous matrices, i.e. D={d}, but "
            f"the data have D={n_dims}; expected shape (..., {n_dims + 1}, "
            f"{n_dims + 1})."
        )
    return frames


def relative_inverse(
    frames: np.ndarray,
    *,
    n_samples: int | None = None,
    n_frames: int | None = None,
    n_dims: int | None = None,
    name: str = "frames",
) -> tuple[np.ndarray, np.ndarray]:
    """Validated frames inverted about the origin of their first frame.

    A global point ``y`` has the local coordinates ``A_j^{-1} (y - b_j) =
    A_j^{-1} (y - o) + A_j^{-1} (o - b_j)`` in frame ``j``; with ``o = b_1``
    the maps ``[A_j^{-1}, A_j^{-1} (o - b_j)]`` take points relative to ``o``
    to every frame. They are the top rows of the inverses of the frames moved
    by ``-o``, computed from the differences ``o - b_j`` (exact for frames
    close to each other, however far they are from the global origin) by one
    LU solve with ``A_j`` per frame.

    Parameters
    ----------
    frames : array-like of shape (N, P, D+1, D+1) or (P, D+1, D+1)
        Homogeneous transforms ``[[A, b], [0, 1]]``.
    n_samples, n_frames, n_dims : int, optional
        Expected ``N``, ``P`` and ``D``, as in :func:`check_frames`.
    name : str, default="frames"
        Argument name used in error messages.

    Returns
    -------
    origin : ndarray of shape (N, D) or (D,)
        ``o = b_1``, the origin of the first frame (a copy).
    maps : ndarray of shape (N, P, D, D+1) or (P, D, D+1)
        ``[A_j^{-1}, A_j^{-1} (o - b_j)]``.

    Raises
    ------
    ValueError
        As :func:`check_frames`.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.frames import from_affine, relative_inverse
    >>> frames = np.stack([from_affine(np.eye(2), [1e12, 0.0]),
    ...                    from_affine(2.0 * np.eye(2), [1e12 + 2.0, 4.0])])
    >>> origin, maps = relative_inverse(frames)
    >>> origin
    array([1.e+12, 0.e+00])
    >>> maps[1]
    array([[ 0.5,  0. , -1. ],
           [ 0. ,  0.5, -2. ]])
    """
    frames = _checked_shape(frames, n_samples, n_frames, n_dims, name)
    d = frames.shape[-1] - 1
    origin = frames[..., 0, :d, d].copy()
    # The cheap proof of validity of _invert_if_clearly_valid, on the maps: the
    # last rows bitwise, then sum ||H||_F^2 finite and below 1e300 (every entry
    # finite, and the differences o - b_j free of overflow), the solve, and
    # sum ||H||_F^2 * sum ||[A^{-1}, A^{-1} (o - b)]||_F^2, an upper bound of
    # every frame's squared condition number, below the singularity limit.
    total = np.vdot(frames, frames)
    if _bottom_rows_exact(frames, d) and total < 1e300:
        try:
            maps = _relative_solve(frames, origin, d)
        except np.linalg.LinAlgError:
            maps = None
        if maps is not None and _clearly_conditioned(total, maps, d):
            return origin, maps
    _diagnose_and_invert(frames, name, d)  # raises, naming the frame at fault
    with np.errstate(over="ignore", invalid="ignore"):  # valid but extreme
        return origin, _relative_solve(frames, origin, d)


def _relative_solve(frames: np.ndarray, origin: np.ndarray, d: int) -> np.ndarray:
    """``A_j^{-1} [I, o - b_j]``, (..., P, D, D+1), of frames with invertible A."""
    rhs = np.empty(frames.shape[:-2] + (d, d + 1))
    rhs[..., :d] = _identity(d)
    np.subtract(origin[..., None, :], frames[..., :d, d], out=rhs[..., d])
    # A contiguous copy of the A first: numpy's solve then takes half the time
    # for stacks of small matrices (measured, 400 of 2 x 2).
    return np.linalg.solve(np.ascontiguousarray(frames[..., :d, :d]), rhs)


def _invert_if_clearly_valid(frames: np.ndarray, d: int) -> np.ndarray | None:
    """The inverse frames if three cheap tests prove the stack valid, else None.

    The tests: every last row is ``[0, ..., 0, 1]`` (bitwise), the LU inversion
    succeeds, and ``sum ||H||_F^2 * sum ||H^{-1}||_F^2`` over the stack is below
    the singularity limit of :func:`_invert_checked`. That product bounds every
    frame's squared condition number ``||A||_F^2 ||A^{-1}||_F^2`` from above
    (``A`` is a block of ``H``, ``A^{-1}`` of ``H^{-1}``), and it is NaN or
    infinite when an entry of a frame or of its inverse is, so passing it proves
    the frames finite and invertible. A stack that fails (or for which the bound
    is loose: translations or scales beyond ~1e15) goes through
    :func:`_diagnose_and_invert`, which decides frame by frame and names the
    culprit.
    """
    if not _bottom_rows_exact(frames, d):
        return None
    try:
        inverse = np.linalg.inv(frames)
    except np.linalg.LinAlgError:
        return None
    norm2 = np.vdot(frames, frames)
    return inverse if _clearly_conditioned(norm2, inverse, d) else None


def _bottom_rows_exact(frames: np.ndarray, d: int) -> bool:
    """Every last row is ``[0, ..., 0, 1]``, bitwise (4x cheaper than an
    element-wise test; a row that differs only by a -0.0 goes to the diagnosis)."""
    count = frames.size // (d + 1) ** 2
    return frames[..., d, :].tobytes() == _bottom_row(d).tobytes() * count


def _clearly_conditioned(norm2: float, inverse: np.ndarray, d: int) -> bool:
    """``sum ||H||_F^2 * sum ||inverse||_F^2`` (``norm2`` the first factor) below
    the singularity limit of :func:`_invert_checked`: an upper bound of every
    frame's squared condition number, NaN or infinite when an entry is."""
    return bool(norm2 * np.vdot(inverse, inverse) < 1.0 / (d * _RCOND_EPS) ** 2)


def _diagnose_and_invert(frames: np.ndarray, name: str, d: int) -> np.ndarray:
    """Frame-by-frame checks with the position of the first bad frame."""
    n_lead = frames.ndim - 2
    if not np.isfinite(frames).all():
        index = _first_bad(~np.isfinite(frames).all(axis=(-2, -1)))
        raise ValueError(
            f"{name}: {_where(index, n_lead)} contains NaN or infinite values."
        )
    last = frames[..., d, :]
    bottom = _bottom_row(d)
    if (last != bottom).any():
        index = _first_bad((last != bottom).any(axis=-1))
        raise ValueError(
            f"{name}: the last row of {_where(index, n_lead)} is "
            f"{frames[index][d].tolist()}; a homogeneous frame [[A, b], [0, 1]] "
            "ends with [0, ..., 0, 1]."
        )
    return _invert_checked(frames, name, d)


def from_affine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Build homogeneous frames ``[[A, b], [0, 1]]`` from their parts.

    Parameters
    ----------
    a : array-like of shape (..., D, D)
        Basis vectors of each frame as columns; any invertible matrix.
    b : array-like of shape (..., D)
        Origins. The leading axes of ``a`` and ``b`` broadcast.

    Returns
    -------
    frames : ndarray of shape (..., D+1, D+1)

    Raises
    ------
    ValueError
        If the shapes do not fit, an entry is not finite or an ``A`` is singular.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.frames import from_affine
    >>> from_affine(np.eye(2), [1.0, 2.0])
    array([[1., 0., 1.],
           [0., 1., 2.],
           [0., 0., 1.]])
    """
    a = as_float_array(a, "a")
    b = as_float_array(b, "b")
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise ValueError(f"a must have shape (..., D, D); got shape {a.shape}.")
    d = a.shape[-1]
    if b.ndim < 1 or b.shape[-1] != d:
        raise ValueError(
            f"b must have shape (..., {d}) to match a of shape {a.shape}; got "
            f"shape {b.shape}."
        )
    try:
        lead = np.broadcast_shapes(a.shape[:-2], b.shape[:-1])
    except ValueError:
        raise ValueError(
            f"the leading axes of a {a.shape[:-2]} and b {b.shape[:-1]} do not "
            "broadcast."
        ) from None
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("a and b must be finite; got NaN or infinite values.")
    _invert_checked(a, "a", d)
    frames = np.zeros(lead + (d + 1, d + 1))
    frames[..., :d, :d] = a
    frames[..., :d, d] = b
    frames[..., d, d] = 1.0
    return frames


def rotation_2d(angle: np.ndarray | float) -> np.ndarray:
    """Planar rotation matrices.

    Parameters
    ----------
    angle : float or array-like of shape (...)
        Counter-clockwise angles in radians.

    Returns
    -------
    ndarray of shape (..., 2, 2)

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.frames import rotation_2d
    >>> rotation_2d(np.pi / 2).round(12)
    array([[ 0., -1.],
           [ 1.,  0.]])
    >>> rotation_2d([0.0, np.pi]).shape
    (2, 2, 2)
    """
    angle = as_float_array(angle, "angle")
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def from_rotation(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Build rigid frames from a rotation and a translation.

    Parameters
    ----------
    rotation : float, array-like of shape (...) or (..., D, D)
        In 2-D, angles in radians (shape ``translation.shape[:-1]``, or
        broadcastable to it); in any dimension, rotation matrices.
    translation : array-like of shape (..., D)
        Origins of the frames.

    Returns
    -------
    frames : ndarray of shape (..., D+1, D+1)

    Raises
    ------
    ValueError
        If a matrix is not a rotation (orthonormal with determinant +1, to 1e-8);
        use :func:`from_affine` for scaled or sheared frames.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.frames import from_rotation, rotation_2d
    >>> frame = from_rotation(rotation_2d(np.pi / 2), [1.0, 0.0])
    >>> (frame @ [1.0, 0.0, 1.0]).round(12)  # the point (1, 0) rotated, then moved
    array([1., 1., 1.])
    """
    rotation = as_float_array(rotation, "rotation")
    translation = as_float_array(translation, "translation")
    if translation.ndim < 1:
        raise ValueError(
            f"translation must have shape (..., D); got shape {translation.shape}."
        )
    d = translation.shape[-1]
    if rotation.ndim >= 2 and rotation.shape[-2:] == (d, d):
        gram = np.swapaxes(rotation, -1, -2) @ rotation
        orthonormal = np.abs(gram - np.eye(d)).max(axis=(-2, -1)) <= 1e-8
        proper = np.linalg.det(rotation) > 0
        if not (orthonormal & proper).all():
            raise ValueError(
                "rotation must hold rotation matrices (R^T R = I, det R = +1); use "
                "from_affine for scaled or sheared frames."
            )
        a = rotation
    elif d == 2:
        a = rotation_2d(rotation)
    else:
        raise ValueError(
            f"rotation must be angles (2-D only) or rotation matrices of shape "
            f"(..., {d}, {d}); got shape {rotation.shape} for D={d}."
        )
    return from_affine(a, translation)


def affine_parts(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split homogeneous frames into ``A (..., D, D)`` and ``b (..., D)`` (views).

    Parameters
    ----------
    frames : array-like of shape (..., D+1, D+1)
        Homogeneous transforms ``[[A, b], [0, 1]]``.

    Returns
    -------
    a : ndarray of shape (..., D, D)
    b : ndarray of shape (..., D)

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.frames import affine_parts, from_affine
    >>> a, b = affine_parts(from_affine(2.0 * np.eye(2), [1.0, -1.0]))
    >>> a.tolist(), b.tolist()
    ([[2.0, 0.0], [0.0, 2.0]], [1.0, -1.0])
    """
    frames = as_float_array(frames, "frames")
    d = frames.shape[-1] - 1
    return frames[..., :d, :d], frames[..., :d, d]


def invert(frames: np.ndarray) -> np.ndarray:
    """Inverse transforms ``[[A^{-1}, -A^{-1} b], [0, 1]]``.

    Parameters
    ----------
    frames : array-like of shape (N, P, D+1, D+1) or (P, D+1, D+1)

    Returns
    -------
    ndarray of the same shape
        The frame of the global coordinate system seen from each frame.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.frames import from_affine, invert
    >>> frame = from_affine([[2.0, 0.0], [0.0, 4.0]], [1.0, 1.0])
    >>> invert(frame[None])[0]
    array([[ 0.5 ,  0.  , -0.5 ],
           [ 0.  ,  0.25, -0.25],
           [ 0.  ,  0.  ,  1.  ]])
    """
    frames, inv = _check_and_invert(frames)
    d = frames.shape[-1] - 1
    inv[..., d, :d] = 0.0  # exactly, whatever the rounding of the LU solve
    inv[..., d, d] = 1.0
    return inv


def _check_points(y: np.ndarray, name: str, ndim: int) -> np.ndarray:
    y = as_float_array(y, name)
    if y.ndim != ndim:
        shape = "(N, D)" if ndim == 2 else "(N, P, D)"
        raise ValueError(f"{name} must have shape {shape}; got shape {y.shape}.")
    if not np.isfinite(y).all():
        raise ValueError(f"{name} contains NaN or infinite values.")
    return y


def project(y: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Global points seen from every frame: ``Y[n, p] = A_np^{-1} (y_n - b_np)``.

    Parameters
    ----------
    y : array-like of shape (N, D)
        Points in global coordinates.
    frames : array-like of shape (N, P, D+1, D+1) or (P, D+1, D+1)

    Returns
    -------
    Y : ndarray of shape (N, P, D)
        Local coordinates of each point in each frame (the report's third-order
        tensor, sample-major).

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.frames import from_affine, project
    >>> frames = np.stack([from_affine(np.eye(2), [0.0, 0.0]),
    ...                    from_affine(2.0 * np.eye(2), [1.0, 1.0])])
    >>> project(np.array([[3.0, 1.0]]), frames)  # (N, P, D)
    array([[[3., 1.],
            [1., 0.]]])
    """
    y = _check_points(y, "y", 2)
    frames, inv = _check_and_invert(frames, n_samples=y.shape[0], n_dims=y.shape[1])
    d = y.shape[1]
    diff = y[:, None, :] - frames[..., :d, d]
    return np.einsum("...ij,...j->...i", inv[..., :d, :d], diff)


def unproject(y_local: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Local coordinates back to global ones: ``y[n, p] = A_np Y[n, p] + b_np``.

    Parameters
    ----------
    y_local : array-like of shape (N, P, D)
        Coordinates of points in each frame.
    frames : array-like of shape (N, P, D+1, D+1) or (P, D+1, D+1)

    Returns
    -------
    ndarray of shape (N, P, D)
        The global point each local observation stands for. For ``Y =
        project(y, frames)`` every ``[:, p]`` slice equals ``y``.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.frames import from_affine, project, unproject
    >>> frames = np.stack([from_affine(2.0 * np.eye(2), [1.0, 1.0])])
    >>> y = np.array([[3.0, 1.0], [0.0, 5.0]])
    >>> unproject(project(y, frames), frames)[:, 0]
    array([[3., 1.],
           [0., 5.]])
    """
    y_local = _check_points(y_local, "y_local", 3)
    frames = check_frames(
        frames,
        n_samples=y_local.shape[0],
        n_frames=y_local.shape[1],
        n_dims=y_local.shape[2],
    )
    a, b = affine_parts(frames)
    return np.einsum("...ij,...j->...i", a, y_local) + b
