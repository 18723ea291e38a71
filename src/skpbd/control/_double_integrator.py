"""Closed-form LQR gains of the double integrator (report eq. 5.1.1, 5.2.8-5.2.10).

One kernel serves every lane: :func:`covariance_gains` turns stacked covariances
(``LQRImpedance``'s rows, one or many) into stiffness and damping, and
:func:`double_integrator_gains` does the same from precisions; both assemble the
gains with :func:`gains_from_eig`. The ``D = 2`` case of ``covariance_gains``
uses the 2 x 2 closed form (:func:`planar_spectrum`, :func:`planar_gains`),
written once for Python floats (one row) and numpy arrays (a batch).

Scaling law (eq. 5.2.10). With ``Q = c Sigma^{-1}`` and ``R = r I``,
``Kp = (c / r)^{1/2} Sigma^{-1/2}`` and ``Kv = (2 Kp + qv / r)^{1/2}``, so for
``s > 0``

``Kp(s Sigma) = s^{-1/2} Kp(Sigma)``,  eigenvalues of ``Kv(s Sigma)``:
``(2 s^{-1/2} kp_i + qv / r)^{1/2}`` on the same eigenvectors

(with ``qv = 0``: ``Kv(s Sigma) = s^{-1/4} Kv(Sigma)``). The kernel writes each
matrix as ``4^k`` times one whose largest diagonal entry lies in ``[0.5, 2)``,
solves that one and applies ``2^{-k}`` to the stiffness eigenvalues before the
damping is formed. Powers of two are exact, so ordinary inputs give the same bits
as without the scaling, and covariances from subnormal to ``1e308`` give finite
gains whenever the gains are representable; when they are not, a ValueError says
so.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import linalg
from scipy.linalg import lapack

from .._numeric import EPS
from .._validation import check_real
from ._checks import as_real_array, check_psd, cost_matrix, spd_cholesky

__all__ = [
    "covariance_gains",
    "control_cost_factor",
    "cost_similarity",
    "double_integrator",
    "double_integrator_gains",
    "gains_from_eig",
    "planar_gains",
    "planar_spectrum",
    "power_of_four",
    "spd_eigh",
    "stiffness_roots",
]


def double_integrator(n_dims: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time double integrator ``[x; x']' = A [x; x'] + B u`` (eq. 5.1.1).

    Parameters
    ----------
    n_dims : int
        Dimension ``D`` of the position ``x``.

    Returns
    -------
    A : ndarray of shape (2D, 2D)
        ``[[0, I], [0, 0]]``.
    B : ndarray of shape (2D, D)
        ``[[0], [I]]``.

    Examples
    --------
    >>> from skpbd.control import double_integrator
    >>> A, B = double_integrator(1)
    >>> A
    array([[0., 1.],
           [0., 0.]])
    """
    if (
        isinstance(n_dims, bool)
        or not isinstance(n_dims, (int, np.integer))
        or (n_dims < 1)
    ):
        raise ValueError(f"n_dims must be a positive integer; got {n_dims!r}.")
    eye = np.eye(n_dims)
    zero = np.zeros((n_dims, n_dims))
    return np.block([[zero, eye], [zero, zero]]), np.vstack([zero, eye])


# --------------------------------------------------------------------------------
# Scaling and assembly shared by every lane
# --------------------------------------------------------------------------------


def power_of_four(peak, xp=np):
    """``k`` with ``peak / 4^k`` in ``[0.5, 2)``, for ``peak > 0``.

    Parameters
    ----------
    peak : float or ndarray of shape (N,)
        The largest diagonal entry of each matrix (subnormal values included).
    xp : module, default=numpy
        ``math`` for a Python float, ``numpy`` for an array.

    Returns
    -------
    int or ndarray of shape (N,)
    """
    return xp.frexp(peak)[1] // 2


def stiffness_roots(eigval, gain, velocity_cost: float, xp=np):
    """Square roots of the gain eigenvalues along the eigenvectors of ``Sigma``.

    ``kp = gain / sqrt(lambda)`` and ``kv = sqrt(2 kp + qv)`` (eq. 5.2.8-5.2.10,
    per decoupled direction), returned as ``kp^{1/2}`` and ``kv^{1/2}``: the
    factors :func:`gains_from_eig` multiplies the eigenvectors by.

    Parameters
    ----------
    eigval : float or ndarray of shape (N, D)
        Eigenvalues ``lambda > 0`` of (normalized) covariances.
    gain : float or ndarray of shape (N, 1)
        ``sqrt(state_cost / r)``, times ``2^-k`` for a normalized covariance.
    velocity_cost : float
        ``qv / r``.
    xp : module, default=numpy
        ``math`` for one eigenvalue as a float (one row: D floats are faster
        than arrays of D numbers), ``numpy`` for arrays.

    Returns
    -------
    tuple of two floats or ndarrays of shape (N, D)
    """
    kp = gain / xp.sqrt(eigval)
    return xp.sqrt(kp), xp.sqrt(xp.sqrt(2.0 * kp + velocity_cost))


def gains_from_eig(eigvec, roots, similarity=None):
    """Assemble the closed-form gains from eigenvectors and gain eigenvalues.

    In the coordinates ``z = L^T x`` (``R = L L^T``) the control cost is ``|w|^2``
    and the position cost ``M = L^{-1} Q L^{-T} = W diag(m) W^T``; the problem then
    decouples along ``W`` into scalar double integrators whose ARE gives
    ``kp = sqrt(m)`` and ``kv = sqrt(2 kp + qv)`` (eq. 5.2.8-5.2.10). Back in
    ``x``: ``K = L^{-T} W diag(k) W^T L^T``, computed as
    ``(W k^{1/2})(W k^{1/2})^T`` (symmetric by construction, both gains in one
    stacked product).

    Parameters
    ----------
    eigvec : ndarray of shape (N, D, D) or (D, D)
        ``W`` (columns).
    roots : ndarray of shape (2, N, 1, D) or (2, 1, D)
        ``kp_i^{1/2}`` and ``kv_i^{1/2}``, as rows that scale the columns of
        ``eigvec``.
    similarity : tuple of two ndarrays of shape (D, D), optional
        ``(L^{-T}, L^T)``; None for a scalar ``R`` (the gains are symmetric).

    Returns
    -------
    ndarray of shape (2, N, D, D) or (2, D, D)
        ``[Kp, Kv]``.
    """
    half = eigvec * roots
    both = half @ half.swapaxes(-1, -2)
    if similarity is None:
        return both
    left, right = similarity
    return left @ both @ right


# Gains below this bound (about 1e307, under the float64 maximum 1.8e308 with
# room for rounding) cannot overflow when assembled from their eigenvalues.
_SAFE_GAIN = 1e307


def _unrepresentable() -> ValueError:
    return ValueError(
        "The stiffness or damping overflows float64: the gains are too large to be "
        "represented (the covariance or control_cost is too small for this "
        "state_cost); rescale the costs."
    )


def _check_finite(both: np.ndarray) -> np.ndarray:
    """``both``, or a ValueError when any gain overflowed."""
    # A finite sum proves every entry finite; only when it is not is each entry
    # looked at (the sum of large finite gains may overflow on its own).
    if not math.isfinite(both.sum()) and not np.isfinite(both).all():
        raise _unrepresentable()
    return both


# --------------------------------------------------------------------------------
# The 2 x 2 closed form (the D = 2 case of covariance_gains)
# --------------------------------------------------------------------------------


def planar_spectrum(a, b, c, xp=np):
    """``lambda_max`` and ``lambda_min / lambda_max`` of ``[[a, b], [b, c]]``.

    ``lambda_min = det / lambda_max`` on the matrix scaled by ``lambda_max`` is as
    accurate as LAPACK's (measured against 40-digit arithmetic up to condition
    1e8). Floats with ``xp=math``, arrays of shape (N,) with ``xp=numpy``; the
    caller guarantees ``max(a, c) > 0``, so ``lambda_max > 0``.
    """
    lam_max = 0.5 * (a + c) + xp.hypot(0.5 * (a - c), b)
    sa, sb, sc = a / lam_max, b / lam_max, c / lam_max
    return lam_max, sa * sc - sb * sb


def planar_gains(a, b, c, lam_max, unit_min, gain, velocity_cost, xp=np):
    """Closed-form gains of one SPD ``Sigma = [[a, b], [b, c]]`` (scalar ``R``).

    The gains of :func:`gains_from_eig` without an eigensolver: for a 2 x 2 SPD
    ``M`` with eigenvalues ``m1, m2``, ``M^{1/2} = (M + sqrt(m1 m2) I) /
    (sqrt(m1) + sqrt(m2))``. ``Kp = gain Sigma^{-1/2}`` (the adjugate of
    ``Sigma^{1/2}`` over its determinant) and ``Kv = (2 Kp + qv I)^{1/2}``, whose
    eigenvalues ``2 gain / sqrt(lambda_i) + qv`` are known.

    Parameters
    ----------
    a, b, c : float or ndarray of shape (N,)
    lam_max, unit_min : float or ndarray of shape (N,)
        From :func:`planar_spectrum`; ``unit_min > 0``.
    gain : float or ndarray of shape (N,)
        ``sqrt(state_cost / r)``.
    velocity_cost : float
        ``qv / r``.
    xp : module, default=numpy
        ``math`` for floats, ``numpy`` for arrays.

    Returns
    -------
    tuple of 8 floats or ndarrays of shape (N,)
        ``Kp`` then ``Kv``, each row-major.
    """
    root_max = xp.sqrt(lam_max)
    root_min = root_max * xp.sqrt(unit_min)
    det_root = root_min * root_max  # sqrt(det Sigma)
    scale = gain / (det_root * (root_min + root_max))
    p11, p12, p22 = scale * (c + det_root), -scale * b, scale * (a + det_root)
    # Kv's eigenvalues sqrt(2 kp_i + qv), the square roots of those of 2 Kp + qv I.
    v_min = xp.sqrt(2.0 * gain / root_max + velocity_cost)
    v_max = xp.sqrt(2.0 * gain / root_min + velocity_cost)
    shift, norm = v_min * v_max, v_min + v_max
    v11 = (2.0 * p11 + velocity_cost + shift) / norm
    v22 = (2.0 * p22 + velocity_cost + shift) / norm
    v12 = 2.0 * p12 / norm
    return p11, p12, p12, p22, v11, v12, v12, v22


# --------------------------------------------------------------------------------
# The kernel
# --------------------------------------------------------------------------------


def _not_spd(row: int) -> ValueError:
    return ValueError(
        f"X row {row}: the covariance block is not symmetric positive definite."
    )


# Covariances whose largest diagonal entry lies in this range need no scaling:
# squares of their entries stay normal (2^-800 to 2^800), so LAPACK and the
# closed forms are accurate to rounding as they are, and scaling by a power of
# two would change no bit of the gains. Outside it they are normalized.
_LOW, _HIGH = 2.0**-400, 2.0**400


def _exponent(peak: float) -> int:
    """``k`` to normalize one matrix by (0 inside ``[_LOW, _HIGH]``).

    ``peak`` is its largest diagonal entry; not positive: not SPD (row 0).
    """
    if not peak > 0.0:
        raise _not_spd(0)
    if _LOW <= peak <= _HIGH:
        return 0
    return power_of_four(peak, math)


def _scaled_gain(gain: float, k):
    """``gain 2^-k``: the scaling law ``kp_i(4^k Sigma') = 2^-k kp_i(Sigma')``.

    Exact in binary; inf, without a warning, where it overflows (the caller
    checks the gains).
    """
    if isinstance(k, int):  # a Python float never warns
        return gain * 2.0**-k
    with np.errstate(over="ignore"):
        return gain * 2.0**-k


def _normalized(cov: np.ndarray):
    """``(cov / 4^k, k)`` per matrix (the scaling law; exact in binary).

    Refuses a matrix whose largest diagonal entry is not positive. ``k`` has
    shape (N, 1), or is the int 0 when no matrix needs scaling (the common
    case: the gain then stays a Python float). One matrix is normalized by
    :func:`_row_spectrum` or :func:`_planar_row`, on Python floats.
    """
    peak = cov.diagonal(axis1=1, axis2=2).max(axis=1)
    if _LOW <= peak.min() and peak.max() <= _HIGH:
        return cov, 0
    bad = ~(peak > 0.0)
    if bad.any():
        raise _not_spd(int(np.argmax(bad)))
    inside = (peak >= _LOW) & (peak <= _HIGH)
    k = np.where(inside, 0, power_of_four(peak))[:, None]
    return np.ldexp(cov, -2 * k[:, :, None]), k


def _row_eigh(mat: np.ndarray, cost_factor: np.ndarray | None):
    """LAPACK ``dsyev`` of ``L^T mat L`` (lower triangle): eigval, eigvec, info."""
    if cost_factor is not None:
        mat = cost_factor.T @ mat @ cost_factor
    return lapack.dsyev(mat, 1, 1)  # compute_v, lower (positional: cheaper)


def _row_spectrum(mat: np.ndarray, cost_factor: np.ndarray | None):
    """Eigenpairs of ``L^T Sigma L / 4^k`` for one matrix, eigenvalues as floats.

    ``numpy.linalg.eigh`` costs more in argument handling than in arithmetic
    for a 3 x 3 matrix, so LAPACK's ``dsyev`` is called directly. Inside
    ``[_LOW, _HIGH]`` normalizing changes no bit, so the matrix is solved as
    it is and normalized only when its largest eigenvalue falls outside. The
    checks run on the eigenvalues as Python floats (a list): cheaper than
    indexing the array for each.

    Returns
    -------
    eigval : ndarray of shape (D,)
    lams : list of D floats
        ``eigval``, ascending, ``lambda_min > D eps lambda_max``.
    eigvec : ndarray of shape (D, D)
    k : int
    """
    eigval, eigvec, info = _row_eigh(mat, cost_factor)
    lams = eigval.tolist()
    k = 0
    if not (info == 0 and _LOW <= lams[-1] <= _HIGH):
        k = _exponent(max(mat.diagonal().tolist()))
        if k:
            eigval, eigvec, info = _row_eigh(np.ldexp(mat, -2 * k), cost_factor)
            lams = eigval.tolist()
    if info != 0 or not lams[0] > len(lams) * EPS * abs(lams[-1]):
        raise _not_spd(0)
    return eigval, lams, eigvec, k


def spd_eigh(cov: np.ndarray, cost_factor: np.ndarray | None = None):
    """Eigenpairs of ``L^T Sigma_t L / 4^k_t``, refusing blocks that are not SPD.

    Parameters
    ----------
    cov : ndarray of shape (N, D, D)
        Symmetric covariances (the lower triangle is read).
    cost_factor : ndarray of shape (D, D), optional
        ``L``; identity when omitted.

    Returns
    -------
    eigval : ndarray of shape (N, D), or (D,) when N = 1
        Ascending, ``lambda_min > D eps lambda_max`` (positive definite to
        working precision).
    eigvec : ndarray of shape (N, D, D), or (D, D) when N = 1
    k : ndarray of shape (N, 1), or int (N = 1, or no matrix scaled)
        ``Sigma_t = 4^k_t (...)``.

    Raises
    ------
    ValueError
        Naming the first row that is not symmetric positive definite.
    """
    n, d, _ = cov.shape
    if n == 1:
        eigval, _, eigvec, k = _row_spectrum(cov[0], cost_factor)
        return eigval, eigvec, k
    cov, k = _normalized(cov)
    if cost_factor is not None:
        cov = cost_factor.T @ cov @ cost_factor
    eigval, eigvec = np.linalg.eigh(cov)
    bad = ~(eigval[:, 0] > d * EPS * np.abs(eigval[:, -1]))
    if bad.any():
        raise _not_spd(int(np.argmax(bad)))
    return eigval, eigvec, k


def covariance_gains(
    cov: np.ndarray,
    gain: float,
    velocity_cost: float,
    cost_factor: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None,
) -> np.ndarray:
    """Closed-form gains (eq. 5.2.10) of stacked covariances, one row or many.

    ``Q_t = state_cost Sigma_t^{-1}`` and ``R = r L L^T`` give ``Kp_t =
    gain L^{-T} M_t^{-1/2} L^T`` with ``M_t = L^T Sigma_t L`` and ``gain =
    sqrt(state_cost / r)``, and ``Kv_t = (2 Kp_t + qv / r)^{1/2}``. Each
    ``Sigma_t`` is normalized by a power of four first (the scaling law in the
    module docstring). For ``D = 2`` with a scalar ``R`` the 2 x 2 closed form
    replaces the eigensolver; otherwise :func:`spd_eigh`,
    :func:`stiffness_roots` and :func:`gains_from_eig`. One row runs the same
    functions on Python floats where that is faster than arrays of D numbers.

    Parameters
    ----------
    cov : ndarray of shape (N, D, D)
        Symmetric covariances (the lower triangle is read).
    gain : float
        ``sqrt(state_cost / r)``.
    velocity_cost : float
        ``qv / r``.
    cost_factor : tuple, optional
        ``(L, (L^{-T}, L^T))`` for a matrix control cost (from
        :func:`control_cost_factor` and :func:`cost_similarity`); None for
        ``r I``.

    Returns
    -------
    ndarray of shape (2, N, D, D)
        ``[Kp, Kv]``.

    Raises
    ------
    ValueError
        Naming the first row whose covariance is not symmetric positive definite
        to working precision (``lambda_min <= D eps lambda_max``), or saying that
        the gains overflow.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.control._double_integrator import covariance_gains
    >>> kp, kv = covariance_gains(np.array([[[0.25]]]), gain=1.0, velocity_cost=0.0)
    >>> float(kp[0, 0, 0]), float(kv[0, 0, 0])
    (2.0, 2.0)
    """
    n, d, _ = cov.shape
    if d == 2 and cost_factor is None:
        if n == 1:
            return _planar_row(cov, gain, velocity_cost)
        return _planar_batch(cov, gain, velocity_cost)
    factor, similarity = (None, None) if cost_factor is None else cost_factor
    if n > 1:
        eigval, eigvec, k = spd_eigh(cov, factor)
    else:  # one row: the checks and the eigenvalue map on Python floats
        eigval, lams, eigvec, k = _row_spectrum(cov[0], factor)
        if similarity is None:
            scaled = _scaled_gain(gain, k)
            # The entries of W diag(k) W^T are at most max(k) (orthonormal W),
            # and the smallest eigenvalue (first) gives the largest kp and kv:
            # below _SAFE_GAIN nothing can overflow and no check is needed.
            kp_max = scaled / math.sqrt(lams[0])
            if kp_max < _SAFE_GAIN and 2.0 * kp_max + velocity_cost < _SAFE_GAIN:
                pairs = [stiffness_roots(v, scaled, velocity_cost, math) for v in lams]
                kp, kv = zip(*pairs, strict=True)
                return gains_from_eig(eigvec, np.array(kp + kv).reshape(2, 1, 1, -1))
    scaled = _scaled_gain(gain, k)
    with np.errstate(over="ignore", invalid="ignore"):  # checked below
        roots = np.array(stiffness_roots(eigval, scaled, velocity_cost))
        both = gains_from_eig(eigvec, roots[..., None, :], similarity)
    return _check_finite(both if n > 1 else both[:, None])


def _planar_row(cov: np.ndarray, gain: float, velocity_cost: float) -> np.ndarray:
    """``covariance_gains`` for one row, ``D = 2``, scalar ``R``: Python floats."""
    [[[a, _], [b, c]]] = cov.tolist()  # the lower triangle, as dsyev reads
    peak = a if a > c else c
    if not _LOW <= peak <= _HIGH:  # also when peak <= 0
        k = _exponent(peak)
        a, b, c = math.ldexp(a, -2 * k), math.ldexp(b, -2 * k), math.ldexp(c, -2 * k)
        gain = _scaled_gain(gain, k)
    lam_max, unit_min = planar_spectrum(a, b, c, math)
    # lambda_min <= 2 eps lambda_max: not positive definite, as for eigh.
    if not unit_min > 2.0 * EPS:
        raise _not_spd(0)
    entries = planar_gains(a, b, c, lam_max, unit_min, gain, velocity_cost, math)
    if not math.isfinite(sum(entries)) and not all(map(math.isfinite, entries)):
        raise _unrepresentable()
    # A flat list converts 2.5x faster than the nested one.
    return np.array(entries).reshape(2, 1, 2, 2)


def _planar_batch(cov: np.ndarray, gain: float, velocity_cost: float) -> np.ndarray:
    """``covariance_gains`` for a stack, ``D = 2``, scalar ``R``: arrays."""
    cov, k = _normalized(cov)
    a, b, c = cov[:, 0, 0], cov[:, 1, 0], cov[:, 1, 1]
    scaled = _scaled_gain(gain, k if isinstance(k, int) else k[:, 0])
    # Arrays may overflow where the gains do (checked).
    with np.errstate(over="ignore", invalid="ignore"):
        lam_max, unit_min = planar_spectrum(a, b, c, np)
        # lambda_min <= 2 eps lambda_max: not positive definite, as for eigh.
        spd = unit_min > 2.0 * EPS
        if not spd.all():
            raise _not_spd(int(np.argmin(spd)))
        entries = planar_gains(a, b, c, lam_max, unit_min, scaled, velocity_cost, np)
    both = np.array(entries).reshape(2, 2, 2, -1).transpose(0, 3, 1, 2)
    return _check_finite(np.ascontiguousarray(both))


# --------------------------------------------------------------------------------
# Precisions in, the public closed form
# --------------------------------------------------------------------------------


def cost_similarity(r_chol: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(L^{-T}, L^T)`` for ``R = L L^T``, used by :func:`gains_from_eig`."""
    lt = r_chol.T
    return linalg.solve_triangular(lt, np.eye(lt.shape[0]), lower=False), lt


def control_cost_factor(control_cost, n_dims: int, velocity_cost: float):
    """Split ``control_cost`` into a scalar ``r`` and an optional Cholesky factor.

    A matrix ``R`` is written ``r L L^T`` with ``r`` a power of four and the
    largest diagonal entry of ``L L^T`` in ``[0.5, 2)`` (exact: the factor is
    scaled by a power of two), so ``L^T Sigma L`` is as well scaled as ``Sigma``.

    Returns
    -------
    r : float
    chol : ndarray of shape (D, D) or None
        ``L`` (lower); None for a scalar control cost.
    """
    r = as_real_array(control_cost, "control_cost")
    if r.ndim == 0:
        return check_real(float(r), "control_cost", low=0.0, strict=True), None
    cost_matrix(r, n_dims, "control_cost", definite=True)
    if velocity_cost != 0.0:
        raise ValueError(
            "velocity_cost must be 0 when control_cost is a matrix: the closed form "
            "needs a velocity cost that commutes with the transformed position "
            "cost; use solve_continuous_are for the general case."
        )
    k = int(power_of_four(float(np.diagonal(r).max()), math))
    return math.ldexp(1.0, 2 * k), spd_cholesky(np.ldexp(r, -2 * k), "control_cost")


def double_integrator_gains(
    position_cost: np.ndarray,
    control_cost: float | np.ndarray = 1.0,
    velocity_cost: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Infinite-horizon LQR gains of the double integrator in closed form.

    For ``x'' = u`` with cost ``x^T Q x + qv |x'|^2 + u^T R u`` the stabilizing ARE
    solution gives ``u = -Kp x - Kv x'`` with, for ``R = r I``,

    ``Kp = V D V^T``,  ``Kv = V (2 D + qv / r)^{1/2} V^T``,  ``D = (Lambda / r)^{1/2}``

    where ``Q = V Lambda V^T`` (eq. 5.2.10; the report's ``D`` holds the
    eigenvalues of ``Kp``, i.e. the square roots of those of ``Q / r``). With
    ``qv = 0`` this is ``Kv = (2 Kp)^{1/2}``, damping ratio ``1/sqrt(2)`` per
    eigen-direction. For a matrix ``R = L L^T`` the same holds in the coordinates
    ``z = L^T x``: ``Kp = L^{-T} (L^{-1} Q L^{-T})^{1/2} L^T`` (not symmetric) and
    still ``Kv = (2 Kp)^{1/2}`` as a primary matrix function. The formula follows
    from the block equations of the ARE, ``P2 R^{-1} P2^T = Q``,
    ``P3 R^{-1} P3 = P2 + P2^T + Qv``, ``P1 = P2 R^{-1} P3``, whose symmetric
    solution exists in closed form when ``Qv`` commutes with ``Q`` in those
    coordinates (here: ``Qv = qv I`` with scalar ``R``). Each ``Q`` is
    normalized by a power of four first (``Kp(s Q) = s^{1/2} Kp(Q)``), so any
    representable gains come out finite.

    Parameters
    ----------
    position_cost : array-like of shape (..., D, D)
        Symmetric positive semi-definite ``Q_t`` (a stack over time steps).
    control_cost : float or array-like of shape (D, D), default=1.0
        ``r > 0`` or a symmetric positive definite ``R``.
    velocity_cost : float, default=0.0
        ``qv >= 0``; must be 0 when ``control_cost`` is a matrix.

    Returns
    -------
    stiffness : ndarray of shape (..., D, D)
    damping : ndarray of shape (..., D, D)

    Raises
    ------
    ValueError
        On invalid costs, or when the gains are too large to be represented.

    Examples
    --------
    >>> from skpbd.control import double_integrator_gains
    >>> kp, kv = double_integrator_gains([[4.0]], control_cost=1.0)
    >>> round(float(kp[0, 0]), 12), round(float(kv[0, 0]), 12)
    (2.0, 2.0)
    """
    q = as_real_array(position_cost, "position_cost")
    if q.ndim < 2 or q.shape[-1] != q.shape[-2] or q.shape[-1] == 0:
        raise ValueError(
            "position_cost must have shape (..., D, D) with D >= 1; "
            f"got shape {q.shape}."
        )
    q = check_psd(q, "position_cost")
    shape, n_dims = q.shape, q.shape[-1]
    qv = check_real(velocity_cost, "velocity_cost", low=0.0)
    r, r_chol = control_cost_factor(control_cost, n_dims, qv)
    velocity = qv / r
    if not math.isfinite(velocity):
        raise _unrepresentable()
    q = q.reshape(-1, n_dims, n_dims)
    if r_chol is not None:
        # M = L^{-1} Q L^{-T}
        half = np.linalg.solve(r_chol, q)
        q = np.linalg.solve(r_chol, np.swapaxes(half, -1, -2))
        q = 0.5 * (q + np.swapaxes(q, -1, -2))
    # Q = 4^k Q' (Q = 0 stays 0); kp_i = 2^k sqrt(lambda_i' / r).
    peak = q.diagonal(axis1=-2, axis2=-1).max(axis=-1)
    k = power_of_four(np.where(peak > 0.0, peak, 1.0))
    eigval, eigvec = np.linalg.eigh(np.ldexp(q, (-2 * k)[:, None, None]))
    similarity = None if r_chol is None else cost_similarity(r_chol)
    with np.errstate(over="ignore", invalid="ignore"):  # checked below
        root = np.sqrt(np.maximum(eigval, 0.0)) / math.sqrt(r)
        kp_eig = np.ldexp(root, k[:, None])
        roots = np.sqrt([kp_eig, np.sqrt(2.0 * kp_eig + velocity)])
        both = _check_finite(gains_from_eig(eigvec, roots[..., None, :], similarity))
    return both[0].reshape(shape), both[1].reshape(shape)
