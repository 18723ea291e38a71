"""Riccati solvers: algebraic (infinite horizon) and finite-horizon tracking
(report section 5). The closed form of the double integrator is in
``_double_integrator``.

Notation follows the report: the system is ``xi' = A xi + B u``, the stage cost is
``(xi_hat - xi)^T Q (xi_hat - xi) + u^T R u`` and ``G = B R^{-1} B^T``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import linalg
from scipy.linalg import lapack
from scipy.sparse.csgraph import connected_components

from .._numeric import EPS
from .._validation import check_real
from ._checks import (
    as_real_array,
    check_symmetric,
    cost_matrix,
    spd_cholesky,
)

__all__ = [
    "FiniteHorizonSolution",
    "solve_continuous_are",
    "solve_finite_horizon_lqr",
]

_MAX_NEWTON_STEPS = 8


# --------------------------------------------------------------------------------
# Algebraic Riccati equation (eq. 5.2.1-5.2.7)
# --------------------------------------------------------------------------------


def _check_system(a, b) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (n, n) and ``B`` (n, m) as float arrays, or a ValueError naming them."""
    a = as_real_array(a, "a")
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise ValueError(f"a must be a non-empty square matrix; got shape {a.shape}.")
    n = a.shape[0]
    b = as_real_array(b, "b")
    if b.ndim != 2 or b.shape[0] != n or b.shape[1] == 0:
        raise ValueError(
            f"b must have shape (n, m) = ({n}, m) with m >= 1; got shape {b.shape}."
        )
    return a, b


def _check_are_args(a, b, q, r):
    """Validate the ARE data; return ``A, B, Q`` and the Cholesky factor of ``R``."""
    a, b = _check_system(a, b)
    n, m = b.shape
    q = as_real_array(q, "q")
    if q.shape != (n, n):
        raise ValueError(f"q must have shape ({n}, {n}); got shape {q.shape}.")
    q = check_symmetric(q, "q")
    r = as_real_array(r, "r")
    if r.ndim == 0:
        r = check_real(float(r), "r", low=0.0, strict=True) * np.eye(m)
    if r.shape != (m, m):
        raise ValueError(
            f"r must be a positive scalar or have shape ({m}, {m}); "
            f"got shape {r.shape}."
        )
    return a, b, q, spd_cholesky(r, "r")


def _are_residual(a: np.ndarray, g: np.ndarray, q: np.ndarray, p: np.ndarray):
    """``A^T P + P A - P G P + Q`` (eq. 5.2.1), symmetrized."""
    ap = a.T @ p
    res = ap + ap.T - p @ g @ p + q
    return 0.5 * (res + res.T)


def _symplectic_scaling(a: np.ndarray, g: np.ndarray, q: np.ndarray):
    """Scaling that keeps the Hamiltonian structure and balances its entries.

    Two changes of variables leave the ARE's form intact:

    * ``P = alpha P1`` turns ``(A, G, Q)`` into ``(A, alpha G, Q / alpha)``; with
      ``alpha = sqrt(|Q| / |G|)`` both blocks get the same norm.
    * ``x = D x'`` with ``D`` diagonal turns them into ``(D^{-1} A D,
      D^{-1} G D^{-1}, D Q D)`` and ``P1 = D^{-1} P2 D^{-1}``; this is the
      similarity ``diag(D, D^{-1})^{-1} H diag(D, D^{-1})`` of the Hamiltonian, the
      symplectic part of a diagonal balancing of ``|H|``.

    Returns
    -------
    alpha : float
    d : ndarray of shape (n,)
        Powers of two, so scaling adds no rounding error.
    """
    n = a.shape[0]
    norm_q = np.linalg.norm(q, 1)
    norm_g = np.linalg.norm(g, 1)
    alpha = float(np.sqrt(norm_q / norm_g)) if norm_q > 0 and norm_g > 0 else 1.0
    ham = np.block([[a, -alpha * g], [-q / alpha, -a.T]])
    mag = np.abs(ham)
    np.fill_diagonal(mag, 0.0)
    _, (scale, _) = linalg.matrix_balance(mag, permute=False, separate=True)
    # Closest diag(D, D^{-1}) to diag(scale): D_i^2 = scale_i / scale_{n+i}.
    log_d = np.round(0.5 * (np.log2(scale[:n]) - np.log2(scale[n:])))
    return alpha, np.exp2(log_d)


def _stable_subspace(ham: np.ndarray, method: str) -> np.ndarray:
    """Real basis ``[X1; X2]`` (2n x n) of the stable invariant subspace of ``H``."""
    n = ham.shape[0] // 2
    if method == "schur":
        # Ordered real Schur form, eq. 5.2.6: stable eigenvalues first.
        _, u, sdim = linalg.schur(ham, output="real", sort="lhp")
        if sdim != n:
            raise _no_stabilizing_solution(
                "the Hamiltonian has eigenvalues on the imaginary axis"
            )
        return u[:, :n]
    return _eigen_basis(ham)


def _eigen_basis(ham: np.ndarray) -> np.ndarray:
    """Stable subspace from the ordered eigendecomposition, eq. 5.2.4.

    ``H = V Lambda V^{-1}`` (the report's ``V^T`` is an erratum: ``H`` is not
    symmetric). A conjugate pair ``(v, conj v)`` spans the same real plane as
    ``(Re v, Im v)``. A defective Hamiltonian (e.g. a double pole of the optimal
    closed loop) returns ``k`` nearly parallel eigenvectors for an eigenvalue of
    multiplicity ``k``; such a group (eigenvalues within ``1e-4`` relative,
    eigenvectors parallel to ``sqrt(eps)``) is replaced by its generalized
    eigenspace ``null((H - lambda I)^k)``, taken from an SVD.
    """
    n = ham.shape[0] // 2
    eigval, eigvec = linalg.eig(ham)
    stable = eigval.real < 0
    if stable.sum() != n:
        raise _no_stabilizing_solution(
            "the Hamiltonian has eigenvalues on the imaginary axis"
        )
    vals = eigval[stable]
    vecs = eigvec[:, stable] / np.linalg.norm(eigvec[:, stable], axis=0)
    mag = np.maximum(np.abs(vals)[:, None], np.abs(vals)[None, :])
    linked = (np.abs(vals[:, None] - vals[None, :]) <= 1e-4 * mag) & (
        np.abs(vecs.conj().T @ vecs) >= 1.0 - np.sqrt(EPS)
    )
    _, label = connected_components(linked, directed=False)
    cols = []
    eye = np.eye(2 * n)
    for lab in np.unique(label):
        members = np.flatnonzero(label == lab)
        k = len(members)
        centre = vals[members].mean()
        if k == 1:
            block = vecs[:, members]
            real = centre.imag == 0
        else:
            # A real defective eigenvalue may come back as a conjugate pair.
            real = abs(centre.imag) <= 1e-4 * abs(centre)
            shift = centre.real if real else centre
            power = np.linalg.matrix_power(ham - shift * eye, k)
            block = np.linalg.svd(power)[2][-k:].conj().T
        if real:
            cols.append(block.real)
        elif centre.imag > 0:  # the conjugate group adds nothing new
            cols.extend([block.real, block.imag])
    basis = np.hstack(cols)
    if basis.shape[1] != n:
        raise _no_stabilizing_solution(
            "the stable eigenvalues are not in conjugate pairs"
        )
    # Unit columns keep X1 as well conditioned as the eigenvectors allow.
    return basis / np.linalg.norm(basis, axis=0)


def _no_stabilizing_solution(reason: str) -> ValueError:
    return ValueError(
        f"The Riccati equation has no stabilizing solution: {reason}. (A, B) must "
        "be stabilizable and (Q, A) must have no unobservable mode on the "
        "imaginary axis."
    )


def _newton_refine(a, g, q, p):
    """Newton's method with exact line search on the ARE residual.

    One step solves the Lyapunov equation ``A_k^T N + N A_k = -Res(P_k)`` with
    ``A_k = A - G P_k``; along ``P_k + t N`` the residual is exactly
    ``(1 - t) Res - t^2 N G N``, whose Frobenius norm is a quartic in ``t``
    minimized in closed form (Benner and Byers, 1998). Steps stop when the residual
    no longer shrinks; the best iterate is returned.
    """
    res = _are_residual(a, g, q, p)
    res_norm = np.linalg.norm(res)
    for _ in range(_MAX_NEWTON_STEPS):
        if res_norm == 0.0:
            break
        try:
            step = linalg.solve_continuous_lyapunov((a - g @ p).T, -res)
        except (np.linalg.LinAlgError, ValueError):
            break
        step = 0.5 * (step + step.T)
        if not np.isfinite(step).all():
            break
        t = _line_search(res, step @ g @ step)
        cand = p + t * step
        cand = 0.5 * (cand + cand.T)
        cand_res = _are_residual(a, g, q, cand)
        cand_norm = np.linalg.norm(cand_res)
        if not cand_norm < res_norm:
            break
        shrink = cand_norm / res_norm
        p, res, res_norm = cand, cand_res, cand_norm
        if shrink > 0.5:  # rounding floor reached
            break
    return p


def _line_search(res: np.ndarray, v: np.ndarray) -> float:
    """Minimizer over ``t`` in [0, 2] of ``|(1 - t) res - t^2 v|_F^2``."""
    alpha = np.vdot(res, res)
    beta = np.vdot(res, v)
    gamma = np.vdot(v, v)
    # f(t) = alpha (1-t)^2 - 2 beta (1-t) t^2 + gamma t^4, so
    # f'(t) = 4 gamma t^3 + 6 beta t^2 + (2 alpha - 4 beta) t - 2 alpha.
    roots = np.roots([4.0 * gamma, 6.0 * beta, 2.0 * alpha - 4.0 * beta, -2.0 * alpha])
    cands = [1.0, 2.0] + [
        float(z.real) for z in roots if abs(z.imag) < 1e-12 and 0.0 < z.real < 2.0
    ]

    def f(t):
        return alpha * (1 - t) ** 2 - 2 * beta * (1 - t) * t**2 + gamma * t**4

    return min(cands, key=f)


def solve_continuous_are(
    a: np.ndarray,
    b: np.ndarray,
    q: np.ndarray,
    r: np.ndarray | float,
    *,
    method: str = "schur",
    balance: bool = True,
    refine: bool = True,
) -> np.ndarray:
    """Stabilizing solution of the continuous algebraic Riccati equation.

    Solves ``A^T P + P A - P B R^{-1} B^T P + Q = 0`` (report eq. 5.2.1) through the
    stable invariant subspace ``[U1; U21]`` of the Hamiltonian matrix
    ``H = [[A, -B R^{-1} B^T], [-Q, -A^T]]`` (eq. 5.2.3): ``P = U21 U1^{-1}``
    (eq. 5.2.5 / 5.2.7).

    Parameters
    ----------
    a : array-like of shape (n, n)
    b : array-like of shape (n, m)
    q : array-like of shape (n, n)
        Symmetric (it may be indefinite).
    r : float or array-like of shape (m, m)
        Symmetric positive definite; a scalar means ``r * I``.
    method : {"schur", "eigen"}, default="schur"
        ``"schur"``: ordered real Schur form (eq. 5.2.6), backward stable.
        ``"eigen"``: ordered eigendecomposition ``H = V Lambda V^{-1}`` (eq. 5.2.4;
        the report's ``V^T`` is an erratum, ``H`` is not symmetric), which loses
        accuracy when ``H`` is close to defective.
    balance : bool, default=True
        Scale the problem before the decomposition while keeping the Hamiltonian
        structure: ``P -> alpha P`` equalizes the norms of ``Q`` and ``G`` and a
        diagonal change of state variables by powers of two balances ``|H|``.
    refine : bool, default=True
        Polish the subspace solution with Newton's method on the residual (a
        Lyapunov solve per step, exact line search), stopping when the residual
        stops shrinking.

    Returns
    -------
    P : ndarray of shape (n, n)
        Symmetric; ``A - B R^{-1} B^T P`` is stable.

    Raises
    ------
    ValueError
        On non-square, non-finite or non-symmetric ``a``/``q``, mismatched ``b``,
        ``r`` not symmetric positive definite, or when no stabilizing solution
        exists (eigenvalues of ``H`` on the imaginary axis, an uncontrollable
        unstable mode, or a closed loop that is not stable).

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.control import solve_continuous_are
    >>> A = np.array([[0.0, 1.0], [0.0, 0.0]]); B = np.array([[0.0], [1.0]])
    >>> P = solve_continuous_are(A, B, np.diag([1.0, 0.0]), 1.0)
    >>> np.round(P, 6)
    array([[1.414214, 1.      ],
           [1.      , 1.414214]])
    """
    if method not in ("schur", "eigen"):
        raise ValueError(f"method must be 'schur' or 'eigen'; got {method!r}.")
    a, b, q, r_chol = _check_are_args(a, b, q, r)
    n = a.shape[0]
    # G = B R^{-1} B^T = W W^T with W = B L^{-T}, R = L L^T: symmetric PSD exactly.
    w = linalg.solve_triangular(r_chol, b.T, lower=True).T
    g = w @ w.T
    if balance:
        alpha, d = _symplectic_scaling(a, g, q)
    else:
        alpha, d = 1.0, np.ones(n)
    inv_d = 1.0 / d
    a_s = inv_d[:, None] * a * d[None, :]
    g_s = (alpha * inv_d[:, None] * inv_d[None, :]) * g
    q_s = (d[:, None] * d[None, :] / alpha) * q
    ham = np.block([[a_s, -g_s], [-q_s, -a_s.T]])
    if not np.isfinite(ham).all():
        raise ValueError("The Hamiltonian overflows; rescale a, b, q or r.")
    basis = _stable_subspace(ham, method)
    x1, x2 = basis[:n], basis[n:]
    if np.linalg.cond(x1) * EPS > 1.0:
        raise _no_stabilizing_solution(
            "the stable invariant subspace of the Hamiltonian is not the graph of a "
            "matrix (an unstable mode is not controllable)"
        )
    p_s = np.linalg.solve(x1.T, x2.T).T
    p_s = 0.5 * (p_s + p_s.T)
    if refine:
        p_s = _newton_refine(a_s, g_s, q_s, p_s)
    p = alpha * inv_d[:, None] * p_s * inv_d[None, :]
    closed_loop = np.linalg.eigvals(a - g @ p)
    if not np.isfinite(p).all() or closed_loop.real.max() >= 0.0:
        raise _no_stabilizing_solution("the closed loop A - G P is not stable")
    return p


# --------------------------------------------------------------------------------
# Finite horizon tracking (section 5.1.2)
# --------------------------------------------------------------------------------


class FiniteHorizonSolution(NamedTuple):
    """Time-varying tracking controller ``u_t = K_t (xi_hat_t - xi_t) + f_t``.

    Attributes
    ----------
    gains : ndarray of shape (T, m, n)
        Feedback ``K_t``; for the double integrator ``K_t = [Kp_t, Kv_t]``.
    feedforward : ndarray of shape (T, m)
        ``f_t`` (the ``F_t`` of eq. 5.1.31 when the reference velocity is 0).
    riccati : ndarray of shape (T + 1, n, n)
        ``P_t`` of the cost-to-go ``V_t(xi) = e^T P_t e + 2 d_t^T e + c_t`` with
        ``e = xi_hat_t - xi``; ``P_T`` is the terminal cost.
    offset : ndarray of shape (T + 1, n)
        ``d_t`` of the same cost-to-go (the report's feedforward term, eq. 5.1.24).
    """

    gains: np.ndarray
    feedforward: np.ndarray
    riccati: np.ndarray
    offset: np.ndarray


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization for a control held constant over each step."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a
    aug[:n, n:] = b
    phi = linalg.expm(aug * dt)
    return phi[:n, :n], phi[:n, n:]


def _time_stack(value, n_steps, shape, name):
    arr = np.asarray(value)
    if arr.ndim == len(shape):
        return np.broadcast_to(arr, (n_steps, *shape))
    if arr.shape != (n_steps, *shape):
        raise ValueError(
            f"{name} must have shape {shape} or {(n_steps, *shape)}; "
            f"got shape {arr.shape}."
        )
    return arr


def solve_finite_horizon_lqr(
    a: np.ndarray,
    b: np.ndarray,
    q: np.ndarray,
    r: float | np.ndarray,
    *,
    dt: float,
    reference: np.ndarray | None = None,
    terminal_cost: np.ndarray | None = None,
    n_steps: int | None = None,
) -> FiniteHorizonSolution:
    """Finite-horizon LQ tracking with time-varying weights and feedforward.

    The continuous system ``xi' = A xi + B u`` is sampled with a control held
    constant over each step of length ``dt`` (exact zero-order-hold
    discretization ``xi_{t+1} = Ad xi_t + Bd u_t``), and the discretized cost of
    eq. 5.0.2 / 5.1.20

    ``sum_{t<T} [e_t^T Q_t e_t + u_t^T R_t u_t] dt + e_T^T P_T e_T``,
    ``e_t = xi_hat_t - xi_t``, ``xi_hat_T = xi_hat_{T-1}``

    is minimized exactly by dynamic programming. With ``V_t(xi) = xi^T S_t xi -
    2 s_t^T xi + c``, ``M_t = R_t dt + Bd^T S_{t+1} Bd``:

    ``K_t = M_t^{-1} Bd^T S_{t+1} Ad``,
    ``S_t = Q_t dt + Ad^T S_{t+1} Ad - Ad^T S_{t+1} Bd K_t``,
    ``s_t = Q_t dt xi_hat_t + (Ad - Bd K_t)^T s_{t+1}``,
    ``u_t = -K_t xi_t + M_t^{-1} Bd^T s_{t+1} = K_t e_t + f_t``.

    In the report's notation ``P_t = S_t`` and ``d_t = s_t - S_t xi_hat_t``. As
    ``dt -> 0`` the recursions become the Riccati ODE (eq. 5.1.27) and the
    feedforward ODE ``-d' = A^T d - P B R^{-1} B^T d + P xi_hat' - P A xi_hat``
    (eq. 5.1.28 with its errata corrected: ``B^T`` and the derivative of the
    reference), and the control becomes ``u = +R^{-1} B^T (P e + d)``: with
    ``lambda = -P e - d`` (eq. 5.1.24), ``u = -R^{-1} B^T lambda`` (eq. 5.1.21)
    has a plus sign, not the minus printed in eq. 5.1.30. (Eq. 5.1.25 as printed,
    ``-P xi' + P xi'``, should read ``-P xi_hat' + P xi'``.) The discrete solution
    is checked against a batch least-squares solution of the whole horizon in
    the tests.

    Parameters
    ----------
    a : array-like of shape (n, n)
    b : array-like of shape (n, m)
    q : array-like of shape (T, n, n) or (n, n)
        Symmetric positive semi-definite state costs ``Q_t``.
    r : float or array-like of shape (T, m, m) or (m, m)
        Symmetric positive definite control costs ``R_t``.
    dt : float
        Time step, > 0.
    reference : array-like of shape (T, n), optional
        ``xi_hat_t``; zero (regulation) when omitted.
    terminal_cost : array-like of shape (n, n), optional
        Symmetric positive semi-definite ``P_T``; zero by default, so the last
        gains vanish (the compliant end state of report section 5).
    n_steps : int, optional
        ``T`` when none of ``q``, ``r``, ``reference`` has a time axis.

    Returns
    -------
    FiniteHorizonSolution

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.control import double_integrator, solve_finite_horizon_lqr
    >>> a, b = double_integrator(1)
    >>> sol = solve_finite_horizon_lqr(a, b, np.diag([1.0, 0.0]), 1.0, dt=0.01,
    ...                                n_steps=2000)
    >>> sol.gains.shape
    (2000, 1, 2)
    >>> sol.gains[0].round(1)  # far from the end: the infinite-horizon [1, sqrt(2)]
    array([[1. , 1.4]])
    """
    dt = check_real(dt, "dt", low=0.0, strict=True)
    a, b = _check_system(a, b)
    n, m = b.shape
    q = cost_matrix(q, n, "q", definite=False, batch=True)
    r = cost_matrix(r, m, "r", definite=True, batch=True)
    if reference is not None:
        reference = as_real_array(reference, "reference")
        if reference.ndim != 2 or reference.shape[1] != n:
            raise ValueError(
                f"reference must have shape (T, {n}); got shape {reference.shape}."
            )
    lengths = {
        name: arr.shape[0]
        for name, arr, nd in (("q", q, 3), ("r", r, 3), ("reference", reference, 2))
        if arr is not None and arr.ndim == nd
    }
    if n_steps is not None:
        if (
            isinstance(n_steps, bool)
            or not isinstance(n_steps, (int, np.integer))
            or (n_steps < 1)
        ):
            raise ValueError(f"n_steps must be a positive integer; got {n_steps!r}.")
        lengths["n_steps"] = int(n_steps)
    if not lengths:
        raise ValueError(
            "The horizon is undefined: give q, r or reference with a time axis, "
            "or n_steps."
        )
    if len(set(lengths.values())) != 1 or min(lengths.values()) < 1:
        raise ValueError(f"Inconsistent horizon lengths: {lengths}.")
    n_t = next(iter(lengths.values()))
    q = _time_stack(q, n_t, (n, n), "q") * dt
    r = _time_stack(r, n_t, (m, m), "r") * dt
    ref = np.zeros((n_t, n)) if reference is None else reference
    p_final = (
        np.zeros((n, n))
        if terminal_cost is None
        else cost_matrix(terminal_cost, n, "terminal_cost", definite=False)
    )
    ad, bd = _zoh(a, b, dt)
    return _backward_pass(ad, bd, q, r, ref, p_final)


def _backward_pass(ad, bd, q, r, ref, p_final) -> FiniteHorizonSolution:
    """Dynamic-programming recursion of ``solve_finite_horizon_lqr``.

    The affine tracking problem is a regulator of the augmented state
    ``[xi; 1]``: ``[[Ad, 0], [0, 1]]``, ``[Bd; 0]`` and the stage cost
    ``[[Q, -Q xi_hat], [-xi_hat^T Q, xi_hat^T Q xi_hat]] dt``, whose value matrix
    is ``[[S_t, -s_t], [-s_t^T, c_t]]`` and whose gain is ``[K_t, -k_t]``. The
    zero blocks are exact, so ``S_t`` and ``K_t`` are untouched by the constant.
    This halves the number of small-matrix calls per step (their overhead, not
    their flops, dominates); a loop over time is intrinsic, ``S_t`` needs
    ``S_{t+1}``. Per step: ``G = B^T S A``, ``M K = G`` by one Cholesky solve,
    ``S_t = Q_t dt + A^T S A - G^T K`` (symmetrized).

    The feedforward and the offset are linear in the reference, the feedback does
    not depend on it: the recursion runs on ``xi_hat / 2^j`` (its largest entry
    in ``[0.5, 1)``, exact) and ``f_t``, ``d_t`` are scaled back by ``2^j``, so a
    reference of any finite size leaves the feedback bit for bit that of a zero
    reference (``xi_hat^T Q xi_hat`` would overflow from about 1e154 on).
    """
    n_t, n = ref.shape
    m = bd.shape[1]
    peak = float(np.abs(ref).max())
    ref_exp = math.frexp(peak)[1] if peak > 0.0 else 0
    ref = np.ldexp(ref, -ref_exp)
    a_aug = np.eye(n + 1)
    a_aug[:n, :n] = ad
    b_aug = np.zeros((n + 1, m))
    b_aug[:n] = bd
    q_ref = np.einsum("tij,tj->ti", q, ref)
    q_aug = np.empty((n_t, n + 1, n + 1))
    q_aug[:, :n, :n] = q
    q_aug[:, :n, n] = -q_ref
    q_aug[:, n, :n] = -q_ref
    q_aug[:, n, n] = np.einsum("ti,ti->t", ref, q_ref)
    p_ref = p_final @ ref[-1]
    s_aug = np.empty((n_t + 1, n + 1, n + 1))
    s_aug[n_t] = np.block([[p_final, -p_ref[:, None]], [-p_ref, ref[-1] @ p_ref]])
    gains = np.empty((n_t, m, n + 1))
    s = s_aug[n_t]
    a_t, b_t = a_aug.T, b_aug.T
    for t in range(n_t - 1, -1, -1):
        sb = s @ b_aug
        g = sb.T @ a_aug
        _, k_aug, info = lapack.dposv(r[t] + b_t @ sb, g)
        if info != 0:
            raise ValueError(
                f"R_t dt + Bd^T P_{{t+1}} Bd is not positive definite at step {t}; "
                "the costs are too ill-conditioned."
            )
        s = q_aug[t] + a_t @ s @ a_aug - g.T @ k_aug
        s = 0.5 * (s + s.T)
        gains[t] = k_aug
        s_aug[t] = s
    k_fb = gains[:, :, :n]
    feedforward = -gains[:, :, n] - np.einsum("tij,tj->ti", k_fb, ref)
    s_mat = s_aug[:, :n, :n]
    ref_ext = np.vstack([ref, ref[-1:]])
    offset = -s_aug[:, :n, n] - np.einsum("tij,tj->ti", s_mat, ref_ext)
    with np.errstate(over="ignore"):  # checked below
        feedforward = np.ldexp(feedforward, ref_exp)
        offset = np.ldexp(offset, ref_exp)
    for name, arr in (
        ("feedback gains", k_fb),
        ("Riccati matrices", s_mat),
        ("feedforward", feedforward),
        ("offsets", offset),
    ):
        if not np.isfinite(arr).all():
            raise ValueError(
                f"The finite-horizon {name} overflow float64: the result cannot be "
                "represented; rescale q, r or the reference."
            )
    return FiniteHorizonSolution(
        np.ascontiguousarray(k_fb), feedforward, np.ascontiguousarray(s_mat), offset
    )
