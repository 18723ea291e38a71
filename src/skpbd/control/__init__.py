"""Minimal-intervention control (report sections 4 and 5)."""

from ._riccati import (
    FiniteHorizonSolution,
    double_integrator,
    double_integrator_gains,
    solve_continuous_are,
    solve_finite_horizon_lqr,
)

__all__ = [
    "FiniteHorizonSolution",
    "double_integrator",
    "double_integrator_gains",
    "solve_continuous_are",
    "solve_finite_horizon_lqr",
]
