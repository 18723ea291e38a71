"""Spring-damper dynamics around a moving attractor (report sections 4 and 5).

``x'' = Kp_t (x_hat_t - x) - Kv_t x' + F_t`` (eq. 4.0.1, 5.0.1, 5.1.31): the
attractor path ``x_hat`` recovered from observed motion (eq. 4.0.2-4.0.3) and the
forward simulation of the same system.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import linalg

from .._validation import check_real
from ._checks import as_real_array

__all__ = ["Trajectory", "attractor_path", "simulate"]


class Trajectory(NamedTuple):
    """Sampled motion; row ``t`` is the state at time ``t dt``.

    Attributes
    ----------
    position : ndarray of shape (T, D)
    velocity : ndarray of shape (T, D)
    acceleration : ndarray of shape (T, D)
        Acceleration at the sample time (the command of the step, plus the
        perturbation).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def gain_stack(value, n_steps: int, n_dims: int, name: str) -> np.ndarray:
    """A gain given as a scalar, a ``(D, D)`` matrix or a ``(T, D, D)`` stack."""
    arr = as_real_array(value, name)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n_dims)
    if arr.shape == (n_dims, n_dims):
        return np.broadcast_to(arr, (n_steps, n_dims, n_dims))
    if arr.shape != (n_steps, n_dims, n_dims):
        raise ValueError(
            f"{name} must be a scalar or have shape ({n_dims}, {n_dims}) or "
            f"({n_steps}, {n_dims}, {n_dims}); got shape {arr.shape}."
        )
    return arr


def _rows(value, shape: tuple, name: str) -> np.ndarray:
    arr = as_real_array(value, name)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}; got shape {arr.shape}.")
    return arr


def attractor_path(
    position: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    stiffness: np.ndarray | float,
    damping: np.ndarray | float,
) -> np.ndarray:
    """Virtual attractor that explains the observed motion (eq. 4.0.2-4.0.3).

    ``x_hat_t = x_t + Kp_t^{-1} (x''_t + Kv_t x'_t)``, the inverse of the
    spring-damper ``x'' = Kp (x_hat - x) - Kv x'`` (eq. 4.0.1).

    Parameters
    ----------
    position, velocity, acceleration : array-like of shape (N, D)
    stiffness : float or array-like of shape (D, D) or (N, D, D)
        Invertible ``Kp_t``.
    damping : float or array-like of shape (D, D) or (N, D, D)

    Returns
    -------
    ndarray of shape (N, D)

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.control import attractor_path
    >>> x, v, a = np.array([[0.0]]), np.array([[1.0]]), np.array([[-2.0]])
    >>> attractor_path(x, v, a, stiffness=4.0, damping=2.0)  # x + (a + kv v) / kp
    array([[0.]])
    """
    x = as_real_array(position, "position")
    if x.ndim != 2 or x.shape[1] == 0:
        raise ValueError(f"position must have shape (N, D); got shape {x.shape}.")
    dx = _rows(velocity, x.shape, "velocity")
    ddx = _rows(acceleration, x.shape, "acceleration")
    n, d = x.shape
    kp = gain_stack(stiffness, n, d, "stiffness")
    kv = gain_stack(damping, n, d, "damping")
    # Singular or numerically singular stiffness has no inverse in eq. 4.0.2.
    sv = np.linalg.svd(kp, compute_uv=False)
    if (sv[..., -1] <= d * np.finfo(float).eps * sv[..., 0]).any():
        raise ValueError("stiffness must be invertible at every step.")
    rhs = ddx + np.einsum("nij,nj->ni", kv, dx)
    return x + np.linalg.solve(kp, rhs[..., None])[..., 0]


def simulate(
    reference: np.ndarray,
    stiffness: np.ndarray | float,
    damping: np.ndarray | float,
    *,
    dt: float,
    x0: np.ndarray | None = None,
    dx0: np.ndarray | None = None,
    feedforward: np.ndarray | None = None,
    perturbation: np.ndarray | None = None,
    method: str = "zoh",
) -> Trajectory:
    """Roll out ``x'' = Kp_t (x_hat_t - x) - Kv_t x' + F_t + f_t`` from ``(x0, dx0)``.

    The spring-damper of eq. 4.0.1 / the tracker of eq. 5.0.1 and 5.1.31, with an
    optional perturbation ``f_t`` (an external force per unit mass). Gains,
    attractor, feedforward and perturbation are held constant over each step.

    Parameters
    ----------
    reference : array-like of shape (T, D)
        Attractor / reference path ``x_hat_t``.
    stiffness, damping : float or array-like of shape (D, D) or (T, D, D)
    dt : float
        Step, > 0.
    x0, dx0 : array-like of shape (D,), optional
        Initial state; default ``reference[0]`` and zero velocity.
    feedforward : array-like of shape (T, D), optional
        ``F_t``, e.g. ``LQRImpedance`` with ``feedforward=True``.
    perturbation : array-like of shape (T, D), optional
        ``f_t``, added to the acceleration.
    method : {"zoh", "exact"}, default="zoh"
        ``"zoh"``: a sampled-data controller. The acceleration is computed from the
        state at the start of each step and held; position and velocity are then
        advanced exactly (``x += dt x' + dt^2/2 a``, ``x' += dt a``). This is the
        discretization ``solve_finite_horizon_lqr`` optimizes.
        ``"exact"``: the continuous-time spring-damper, integrated exactly over
        each step with the matrix exponential of the closed loop.

    Returns
    -------
    Trajectory
        ``T`` samples, starting at ``(x0, dx0)``.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.control import simulate
    >>> reference = np.ones((500, 1))  # a step to 1
    >>> run = simulate(reference, stiffness=25.0, damping=10.0, dt=0.01,
    ...                x0=np.zeros(1))
    >>> run.position.shape, bool(abs(run.position[-1, 0] - 1.0) < 1e-3)
    ((500, 1), True)
    """
    ref = as_real_array(reference, "reference")
    if ref.ndim != 2 or ref.shape[0] == 0 or ref.shape[1] == 0:
        raise ValueError(f"reference must have shape (T, D); got shape {ref.shape}.")
    n_t, d = ref.shape
    dt = check_real(dt, "dt", low=0.0, strict=True)
    if method not in ("zoh", "exact"):
        raise ValueError(f"method must be 'zoh' or 'exact'; got {method!r}.")
    kp = gain_stack(stiffness, n_t, d, "stiffness")
    kv = gain_stack(damping, n_t, d, "damping")
    x = ref[0].copy() if x0 is None else _rows(x0, (d,), "x0").copy()
    v = np.zeros(d) if dx0 is None else _rows(dx0, (d,), "dx0").copy()
    # Constant part of the acceleration over each step: Kp x_hat + F + f.
    drive = np.einsum("tij,tj->ti", kp, ref)
    for arr, name in ((feedforward, "feedforward"), (perturbation, "perturbation")):
        if arr is not None:
            drive = drive + _rows(arr, (n_t, d), name)
    pos = np.empty((n_t, d))
    vel = np.empty((n_t, d))
    acc = np.empty((n_t, d))
    with np.errstate(over="ignore", invalid="ignore"):
        if method == "zoh":
            for t in range(n_t):  # sequential by nature: x_{t+1} needs x_t
                a = drive[t] - kp[t] @ x - kv[t] @ v
                pos[t], vel[t], acc[t] = x, v, a
                x = x + dt * v + 0.5 * dt * dt * a
                v = v + dt * a
        else:
            # z = [x, x', 1], z' = [[0, I, 0], [-Kp, -Kv, drive], [0, 0, 0]] z.
            gen = np.zeros((n_t, 2 * d + 1, 2 * d + 1))
            gen[:, :d, d : 2 * d] = np.eye(d)
            gen[:, d : 2 * d, :d] = -kp
            gen[:, d : 2 * d, d : 2 * d] = -kv
            gen[:, d : 2 * d, 2 * d] = drive
            phi = linalg.expm(gen * dt)[:, : 2 * d]
            z = np.concatenate([x, v, [1.0]])
            for t in range(n_t):
                pos[t], vel[t] = z[:d], z[d : 2 * d]
                z[: 2 * d] = phi[t] @ z
            acc[:] = (
                drive
                - np.einsum("tij,tj->ti", kp, pos)
                - np.einsum("tij,tj->ti", kv, vel)
            )
    if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
        raise ValueError("The simulation diverged; check the gains and dt.")
    return Trajectory(pos, vel, acc)
