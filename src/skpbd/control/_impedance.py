"""``LQRImpedance``: stiffness and damping from a GMR reference (report section 5).

The rows produced by a mixture's ``transform`` hold the GMR mean and covariance
``[mu_t, vec(Sigma_t)]`` of ``D`` outputs at ``N`` time steps. The transformer
weights tracking errors with the precision ``Q_t = state_cost * Sigma_t^{-1}``
(minimal intervention: stiff where the demonstrations agree, compliant where they
vary) and returns the LQR gains of the double integrator ``x'' = u``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import linalg
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted, validate_data

from .._doc_link import DocLinkMixin
from .._validation import FastTransformMixin, check_choice, check_real, fast_rows
from ._checks import (
    SYMMETRY_RTOL,
    as_real_array,
    cost_matrix,
    leading_feature_names,
)
from ._double_integrator import (
    control_cost_factor,
    cost_similarity,
    covariance_gains,
    double_integrator,
    spd_eigh,
)
from ._riccati import solve_continuous_are, solve_finite_horizon_lqr

__all__ = ["ImpedanceGains", "LQRImpedance"]


class ImpedanceGains(NamedTuple):
    """Gains of ``u_t = Kp_t (x_hat_t - x_t) - Kv_t x'_t + F_t`` (eq. 5.1.31).

    Attributes
    ----------
    stiffness : ndarray of shape (N, D, D)
        ``Kp_t``.
    damping : ndarray of shape (N, D, D)
        ``Kv_t``.
    feedforward : ndarray of shape (N, D) or None
        ``F_t``; None unless the estimator was built with ``feedforward=True``.
    """

    stiffness: np.ndarray
    damping: np.ndarray
    feedforward: np.ndarray | None


def _n_dims_from_width(width: int) -> int:
    """``D`` such that ``D + D**2 == width``; ValueError otherwise."""
    d = int(round((np.sqrt(1 + 4 * width) - 1) / 2))
    if d < 1 or d + d * d != width:
        raise ValueError(
            "X must have D + D**2 columns (rows [mean, vec(cov)] as produced by a "
            f"mixture's transform: 2, 6, 12, 20, ...); got n_features = {width}."
        )
    return d


class LQRImpedance(DocLinkMixin, FastTransformMixin, BaseEstimator):
    """Minimal-intervention stiffness and damping from GMR means and covariances.

    Each input row ``[mu_t, vec(Sigma_t)]`` (``D + D**2`` columns, ``vec``
    row-major, as returned by the mixtures' ``transform``) defines the tracking
    cost ``(x_hat - x)^T Q_t (x_hat - x) + velocity_cost |x'|^2 + u^T R u`` of the
    double integrator ``x'' = u`` (eq. 5.0.2, 5.0.3, 5.1.1) with
    ``Q_t = state_cost * Sigma_t^{-1}`` and ``x_hat_t = mu_t``. The controller is
    ``u_t = Kp_t (mu_t - x) - Kv_t x' + F_t`` (eq. 5.1.31).

    Parameters
    ----------
    horizon : {"infinite", "finite"}, default="infinite"
        ``"infinite"``: every row is solved on its own through the algebraic
        Riccati equation (eq. 5.0.3), which assumes the current precision holds
        forever; batched in closed form (eq. 5.2.10) whenever the closed form
        exists (see ``velocity_cost``). ``"finite"``: the rows are consecutive time
        steps ``dt`` apart and the time-varying tracking problem (eq. 5.0.2) is
        solved by the backward Riccati recursion with feedforward
        (``solve_finite_horizon_lqr``); the gains anticipate changes in precision
        and fade to the terminal cost at the end.
    dt : float, default=0.01
        Time step between rows; used by the finite horizon only.
    control_cost : float or array-like of shape (D, D), default=1.0
        ``R``: ``r > 0`` (``r I``) or a symmetric positive definite matrix.
    state_cost : float, default=1.0
        Scale of the precision ``Q_t``. The gains depend on ``state_cost /
        control_cost`` only (stiffness grows as its square root).
    velocity_cost : float or array-like of shape (D, D), default=0.0
        Weight ``Qv`` on the velocity (its reference is zero, as in eq. 5.0.3); a
        scalar means ``qv I``. The infinite horizon stays in closed form for a
        scalar ``qv`` with a scalar ``control_cost`` (any ``Qv`` commuting with
        ``Q_t`` would do); other combinations solve one ARE per row.
    terminal_cost : float, default=0.0
        Finite horizon only: ``P_T = terminal_cost * diag(Q_{N-1}, Qv)``. Zero
        lets the gains vanish at the end (the compliant end state of section 5).
    feedforward : bool, default=False
        Append the feedforward ``F_t`` (``D`` columns). It is zero for the infinite
        horizon, whose cost holds the target fixed.

    Attributes
    ----------
    n_features_in_ : int
        ``D + D**2``.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Only when fitted on a DataFrame with string column names.
    n_dims_ : int
        ``D``.

    See Also
    --------
    skpbd.control.double_integrator_gains : the closed form on precisions.
    skpbd.control.simulate : roll out the resulting controller.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.control import LQRImpedance
    >>> rows = np.array([[0.0, 0.25], [1.0, 0.01]])  # D = 1: [mean, variance]
    >>> gains = LQRImpedance(control_cost=0.01).fit(rows).gains(rows)
    >>> gains.stiffness[:, 0, 0]
    array([ 20., 100.])
    >>> np.allclose(gains.damping, np.sqrt(2 * gains.stiffness))
    True
    """

    def __init__(
        self,
        horizon: str = "infinite",
        dt: float = 0.01,
        control_cost: float | np.ndarray = 1.0,
        state_cost: float = 1.0,
        velocity_cost: float | np.ndarray = 0.0,
        terminal_cost: float = 0.0,
        feedforward: bool = False,
    ):
        self.horizon = horizon
        self.dt = dt
        self.control_cost = control_cost
        self.state_cost = state_cost
        self.velocity_cost = velocity_cost
        self.terminal_cost = terminal_cost
        self.feedforward = feedforward

    # ------------------------------------------------------------------ fitting

    def fit(self, X, y=None):
        """Check the parameters and the width of ``X``; learn nothing else.

        Parameters
        ----------
        X : array-like of shape (N, D + D**2)
        y : ignored

        Returns
        -------
        self
        """
        X = validate_data(self, X, dtype=np.float64)
        d = _n_dims_from_width(X.shape[1])
        self._set_costs(d)
        self.n_dims_ = d
        return self

    def _set_costs(self, d: int) -> None:
        """Validate the hyper-parameters for ``D = d``; cache what transform needs."""
        check_choice(self.horizon, "horizon", ("infinite", "finite"))
        check_real(self.dt, "dt", low=0.0, strict=True)
        self._state_cost = check_real(
            self.state_cost, "state_cost", low=0.0, strict=True
        )
        check_real(self.terminal_cost, "terminal_cost", low=0.0)
        if not isinstance(self.feedforward, (bool, np.bool_)):
            raise ValueError(f"feedforward must be a bool; got {self.feedforward!r}.")
        r = as_real_array(self.control_cost, "control_cost")
        self._r_matrix = cost_matrix(r, d, "control_cost", definite=True)
        qv = as_real_array(self.velocity_cost, "velocity_cost")
        self._qv_matrix = cost_matrix(qv, d, "velocity_cost", definite=False)
        self._closed_form = qv.ndim == 0 and (r.ndim == 0 or float(qv) == 0.0)
        if not self._closed_form:
            return
        # Closed form: R = r L L^T (L = I for a scalar), gain = sqrt(state / r).
        r_scalar, r_chol = control_cost_factor(r, d, float(qv))
        self._cost_factor = (
            None if r_chol is None else (r_chol, cost_similarity(r_chol))
        )
        self._gain = math.sqrt(self._state_cost) / math.sqrt(r_scalar)
        self._velocity = float(qv) / r_scalar
        if not (math.isfinite(self._gain) and math.isfinite(self._velocity)):
            raise ValueError(
                "state_cost / control_cost and velocity_cost / control_cost must be "
                "representable in float64; rescale the costs."
            )

    # ---------------------------------------------------------------- transform

    def gains(self, X) -> ImpedanceGains:
        """Stiffness, damping (and feedforward) as stacked matrices.

        Parameters
        ----------
        X : array-like of shape (N, D + D**2)
            Rows ``[mean, vec(cov)]``; every covariance symmetric positive
            definite.

        Returns
        -------
        ImpedanceGains

        Raises
        ------
        ValueError
            Naming the row whose covariance block is not symmetric positive
            definite (or, where the finite horizon or the per-row Riccati equation
            needs it, whose precision overflows float64); or when the gains
            themselves are too large to be represented. Covariances of any
            magnitude, subnormal included, otherwise give finite gains (the
            scaling law of eq. 5.2.10, see ``_double_integrator``).
        """
        both, ff = self._gain_stack(X)
        return ImpedanceGains(both[0], both[1], ff)

    def transform(self, X) -> np.ndarray:
        """Gains as rows ``[vec(Kp_t), vec(Kv_t)(, F_t)]`` (row-major ``vec``).

        Parameters
        ----------
        X : array-like of shape (N, D + D**2)

        Returns
        -------
        ndarray of shape (N, 2 D**2) or (N, 2 D**2 + D)
            Column names from :meth:`get_feature_names_out`.
        """
        both, ff = self._gain_stack(X)
        # [Kp_t, Kv_t] per row; one row is a view of the stack, not a copy.
        out = both.swapaxes(0, 1).reshape(both.shape[1], -1)
        return out if ff is None else np.concatenate((out, ff), axis=1)

    def get_feature_names_out(self, input_features=None) -> np.ndarray:
        """``stiffness_i_j``, ``damping_i_j`` (and ``feedforward_i``) names.

        ``i``, ``j`` are the names of the first ``D`` input features (the GMR
        outputs of a preceding mixture) when known, else ``x0``, ``x1``, ...

        Parameters
        ----------
        input_features : array-like of str or None, default=None
            Names of the input columns; defaults to ``feature_names_in_`` when
            fitted on a DataFrame.

        Returns
        -------
        ndarray of str objects of shape (2 D^2,) or (2 D^2 + D,)
            Without / with ``feedforward``.
        """
        check_is_fitted(self)
        names = leading_feature_names(self, input_features, self.n_dims_)
        out = [f"stiffness_{a}_{b}" for a in names for b in names]
        out += [f"damping_{a}_{b}" for a in names for b in names]
        if self.feedforward:
            out += [f"feedforward_{a}" for a in names]
        return np.asarray(out, dtype=object)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64"]
        return tags

    # ----------------------------------------------------------------- helpers

    def _gain_stack(self, X) -> tuple[np.ndarray, np.ndarray | None]:
        """``[Kp, Kv]`` of shape (2, N, D, D) and the feedforward (N, D) or None."""
        if not hasattr(self, "n_dims_"):
            check_is_fitted(self)
        X = fast_rows(self, X, self.n_features_in_)
        d = self.n_dims_
        cov = X[:, d:].reshape(-1, d, d)
        # Blocks equal to their transpose bit for bit (as a mixture's transform
        # writes them) need no tolerance test.
        if cov.tobytes() != cov.swapaxes(1, 2).tobytes():
            self._check_near_symmetric(cov)
        if self.horizon == "finite":
            both, ff = self._finite(X[:, :d], cov)
        else:
            if self._closed_form:  # one row or many: the same kernel
                both = covariance_gains(
                    cov, self._gain, self._velocity, self._cost_factor
                )
            else:
                both = self._per_row_are(cov)
            ff = np.zeros((len(X), d)) if self.feedforward else None
        return both, ff

    @staticmethod
    def _check_near_symmetric(cov: np.ndarray) -> None:
        """Refuse covariance blocks that are not symmetric (naming the row).

        ``|C - C^T|_F <= 1e-8 |C|_F`` is accepted; the eigensolvers then read the
        lower triangle. Called for blocks that differ from their transpose.
        """
        # Relative to each block's magnitude, computed on blocks scaled to it
        # (squares of 1e-200 or 1e200 would under- or overflow).
        peak = np.abs(cov).max(axis=(1, 2), keepdims=True)
        unit = cov / np.where(peak > 0.0, peak, 1.0)
        diff = unit - unit.swapaxes(1, 2)
        bad = np.einsum("nij,nij->n", diff, diff) > SYMMETRY_RTOL**2 * np.einsum(
            "nij,nij->n", unit, unit
        )
        if bad.any():
            raise ValueError(
                f"X row {int(np.argmax(bad))}: the covariance block is not symmetric."
            )

    def _precisions(self, cov: np.ndarray) -> np.ndarray:
        """``Q_t = state_cost * Sigma_t^{-1}`` from the eigenpairs (no inverse).

        Computed on ``Sigma_t / 4^k`` and rescaled by ``4^-k``; a precision too
        large for float64 is refused.
        """
        eigval, eigvec, k = spd_eigh(cov)
        with np.errstate(over="ignore", invalid="ignore"):  # checked below
            scale = (math.sqrt(self._state_cost) * 2.0**-k) / np.sqrt(eigval)
            half = eigvec * scale[..., None, :]
            q = (half @ half.swapaxes(-1, -2)).reshape(cov.shape)
        bad = ~np.isfinite(q).all(axis=(1, 2))
        if bad.any():
            raise ValueError(
                f"X row {int(np.argmax(bad))}: the precision state_cost * "
                "inverse(covariance) overflows float64; the finite horizon and the "
                "per-row Riccati equation need it (the closed form of the infinite "
                "horizon does not)."
            )
        return q

    def _state_costs(self, cov: np.ndarray) -> np.ndarray:
        """``diag(Q_t, Qv)`` of the double-integrator state, shape (N, 2D, 2D)."""
        d = self.n_dims_
        q = np.zeros((len(cov), 2 * d, 2 * d))
        q[:, :d, :d] = self._precisions(cov)
        q[:, d:, d:] = self._qv_matrix
        return q

    def _per_row_are(self, cov: np.ndarray) -> np.ndarray:
        """One ARE per row (the velocity cost has no closed form): ``[Kp, Kv]``."""
        d = self.n_dims_
        a, b = double_integrator(d)
        q = self._state_costs(cov)
        both = np.empty((2, len(cov), d, d))
        r_factor = linalg.cho_factor(self._r_matrix)
        for t in range(len(cov)):
            p = solve_continuous_are(a, b, q[t], self._r_matrix)
            k = linalg.cho_solve(r_factor, b.T @ p)  # K = R^{-1} B^T P
            both[0, t], both[1, t] = k[:, :d], k[:, d:]
        return both

    def _finite(
        self, mean: np.ndarray, cov: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Backward recursion over the rows taken as consecutive time steps.

        The double integrator is invariant to a constant shift of the position
        (``A [c; 0] = 0``) and the cost depends on ``x_hat_t - x`` only, so the
        gains and the feedforward are those of the reference centred on the
        midpoint of its range: exact, and finite for any finite mean. Returns
        ``[Kp, Kv]`` of shape (2, N, D, D) and the feedforward (N, D) or None.
        """
        d = self.n_dims_
        a, b = double_integrator(d)
        q = self._state_costs(cov)
        centre = 0.5 * mean.min(axis=0) + 0.5 * mean.max(axis=0)
        ref = np.hstack([mean - centre, np.zeros_like(mean)])  # [x_hat_t, 0]
        sol = solve_finite_horizon_lqr(
            a,
            b,
            q,
            self._r_matrix,
            dt=self.dt,
            reference=ref,
            terminal_cost=self.terminal_cost * q[-1],
        )
        # K_t = [Kp_t, Kv_t] of shape (D, 2D) -> the stack (2, N, D, D).
        n = len(mean)
        both = sol.gains.reshape(n, d, 2, d).transpose(2, 0, 1, 3)
        ff = sol.feedforward if self.feedforward else None
        return np.ascontiguousarray(both), ff
