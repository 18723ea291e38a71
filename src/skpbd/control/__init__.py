"""Minimal-intervention control (report sections 4 and 5).

Sections 4-5 of S. Calinon's technical report *A Programming by Demonstration Model
combining Statistics, Dynamical Systems and Optimal Control* (see :mod:`skpbd`).

Riccati solvers (:func:`solve_continuous_are`, :func:`solve_finite_horizon_lqr`,
:func:`double_integrator_gains`), the :class:`LQRImpedance` transformer that turns
GMR means and covariances into stiffness and damping, and the spring-damper
dynamics around an attractor path (:func:`attractor_path`, :func:`simulate`,
:class:`AttractorTransformer`).
"""

from ._attractor import AttractorTransformer
from ._double_integrator import double_integrator, double_integrator_gains
from ._dynamics import Trajectory, attractor_path, simulate
from ._impedance import ImpedanceGains, LQRImpedance
from ._riccati import (
    FiniteHorizonSolution,
    solve_continuous_are,
    solve_finite_horizon_lqr,
)

__all__ = [
    "AttractorTransformer",
    "FiniteHorizonSolution",
    "ImpedanceGains",
    "LQRImpedance",
    "Trajectory",
    "attractor_path",
    "double_integrator",
    "double_integrator_gains",
    "simulate",
    "solve_continuous_are",
    "solve_finite_horizon_lqr",
]
