"""Tests of skpbd.control._dynamics and the DS-GMR AttractorTransformer.

Oracles: the analytic step response of a damped oscillator, the inverse
relation of eq. 4.0.1 / 4.0.2, superposition (the closed loop is linear), the
Lyapunov derivative of eq. 5.1.19, and a zero-order-hold rollout built with
``scipy.signal.cont2discrete``.
"""

import numpy as np
import pytest
from scipy import linalg, signal
from sklearn.utils.estimator_checks import parametrize_with_checks

from skpbd.control import (
    AttractorTransformer,
    attractor_path,
    double_integrator,
    simulate,
    solve_continuous_are,
    solve_finite_horizon_lqr,
)


def _spd_stack(rng, n, d, low=5.0):
    x = rng.normal(size=(n, d, d))
    return x @ np.swapaxes(x, 1, 2) + low * np.eye(d)


def _smooth_path(n, d, dt):
    t = np.arange(n) * dt
    return np.column_stack([np.sin((k + 1) * t) + 0.3 * k for k in range(d)])


# ---------------------------------------------------------------- attractor path


@pytest.mark.parametrize("method", ["zoh", "exact"])
def test_attractor_recovered_from_simulated_motion(method):
    """Eq. 4.0.2 inverts eq. 4.0.1 sample by sample, time-varying full gains."""
    rng = np.random.default_rng(0)
    n, d, dt = 300, 3, 0.01
    kp = _spd_stack(rng, n, d, 20.0)
    kv = _spd_stack(rng, n, d, 2.0) * 0.3
    ref = _smooth_path(n, d, dt)
    traj = simulate(ref, kp, kv, dt=dt, x0=np.zeros(d), dx0=np.ones(d), method=method)
    rec = attractor_path(*traj, kp, kv)
    np.testing.assert_allclose(rec, ref, rtol=0, atol=1e-10 * np.abs(ref).max())


def _step_response(t, kp, kv, target, x0):
    """Analytic x(t) of x'' = kp (target - x) - kv x', x(0) = x0, x'(0) = 0
    (underdamped)."""
    wn = np.sqrt(kp)
    zeta = kv / (2 * wn)
    wd = wn * np.sqrt(1 - zeta**2)
    e0 = x0 - target
    env = np.exp(-zeta * wn * t)
    x = target + e0 * env * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    v = -e0 * env * (wn**2 / wd) * np.sin(wd * t)
    return x, v


def test_exact_method_matches_analytic_step_response():
    kp, kv, dt, n = 40.0, 4.0, 0.01, 400
    ref = np.full((n, 1), 0.7)
    traj = simulate(ref, kp, kv, dt=dt, x0=[-0.5], method="exact")
    x, v = _step_response(np.arange(n) * dt, kp, kv, 0.7, -0.5)
    np.testing.assert_allclose(traj.position[:, 0], x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.velocity[:, 0], v, rtol=0, atol=1e-11)


def test_zoh_converges_to_continuous_at_first_order():
    kp, kv = 40.0, 4.0
    errors = []
    for dt in (2e-3, 1e-3):
        n = int(round(2.0 / dt))
        traj = simulate(np.full((n, 1), 0.7), kp, kv, dt=dt, x0=[-0.5])
        x, _ = _step_response(np.arange(n) * dt, kp, kv, 0.7, -0.5)
        errors.append(np.abs(traj.position[:, 0] - x).max())
    np.testing.assert_allclose(errors[0] / errors[1], 2.0, rtol=0.05)


def test_attractor_from_sampled_positions_second_order():
    """(x', x'') by central differences of the positions only: the recovered
    attractor is exact to O(dt^2) (a constant attractor keeps x(t) smooth)."""
    rng = np.random.default_rng(1)
    d = 2
    kp = _spd_stack(rng, 1, d, 20.0)[0]
    kv = linalg.sqrtm(2 * kp).real
    target = np.array([0.4, -0.2])
    errors = []
    for dt in (4e-3, 2e-3):
        n = int(round(1.0 / dt))
        traj = simulate(
            np.tile(target, (n, 1)), kp, kv, dt=dt, x0=np.zeros(d), method="exact"
        )
        vel = np.gradient(traj.position, dt, axis=0)
        acc = (traj.position[2:] - 2 * traj.position[1:-1] + traj.position[:-2]) / dt**2
        rec = attractor_path(traj.position[1:-1], vel[1:-1], acc, kp, kv)
        errors.append(np.abs(rec - target).max())
    assert errors[1] < 1e-3
    np.testing.assert_allclose(errors[0] / errors[1], 4.0, rtol=0.1)


# ---------------------------------------------------------------- closed loop


def test_lyapunov_function_decreases_along_closed_loop():
    """Section 5.1.1: v = xi^T P xi with the ARE solution decreases, at the rate
    v' = -xi^T (Q + P G P) xi (eq. 5.1.19), along the continuous closed loop."""
    rng = np.random.default_rng(2)
    d, r, dt, n = 2, 0.05, 1e-3, 3000
    cov = np.linalg.inv(_spd_stack(rng, 1, d, 1.0)[0])
    a, b = double_integrator(d)
    q = linalg.block_diag(np.linalg.inv(cov), np.zeros((d, d)))
    p = solve_continuous_are(a, b, q, r)
    k = b.T @ p / r
    traj = simulate(
        np.zeros((n, d)), k[:, :d], k[:, d:], dt=dt, x0=[1.0, -0.5], method="exact"
    )
    xi = np.hstack([traj.position, traj.velocity])
    v = np.einsum("ti,ij,tj->t", xi, p, xi)
    assert np.all(np.diff(v) < 0)
    g = b @ b.T / r
    vdot = -np.einsum("ti,ij,tj->t", xi, q + p @ g @ p, xi)
    trapezoid = 0.5 * (vdot[1:] + vdot[:-1])
    np.testing.assert_allclose(np.diff(v) / dt, trapezoid, rtol=1e-5)
    assert v[-1] < 1e-3 * v[0]


@pytest.mark.parametrize("method", ["zoh", "exact"])
def test_perturbation_superposes_and_decays(method):
    rng = np.random.default_rng(3)
    n, d, dt = 600, 2, 0.005
    kp = _spd_stack(rng, n, d, 30.0)
    kv = np.array([linalg.sqrtm(2 * m).real for m in kp])
    ref = _smooth_path(n, d, dt)
    force = np.zeros((n, d))
    force[100:120] = [300.0, -200.0]  # a 0.1 s push
    base = simulate(ref, kp, kv, dt=dt, method=method)
    pushed = simulate(ref, kp, kv, dt=dt, perturbation=force, method=method)
    alone = simulate(np.zeros((n, d)), kp, kv, dt=dt, perturbation=force, method=method)
    np.testing.assert_allclose(
        pushed.position - base.position, alone.position, rtol=0, atol=1e-12
    )
    dev = np.linalg.norm(alone.position, axis=1)
    assert dev[120:200].max() > 0.1
    assert dev[-1] < 1e-3 * dev.max()


def test_lqr_tracker_rollout_equals_discrete_model():
    """Finite-horizon gains and feedforward through simulate('zoh') equal the
    rollout of the discretized model the recursion optimized."""
    rng = np.random.default_rng(4)
    n, d, dt = 150, 2, 0.01
    a, b = double_integrator(d)
    cov = np.linalg.inv(_spd_stack(rng, n, d, 1.0)) * 0.1
    q = np.zeros((n, 2 * d, 2 * d))
    q[:, :d, :d] = np.linalg.inv(cov)
    ref = _smooth_path(n, d, dt)
    ref_state = np.hstack([ref, np.zeros_like(ref)])
    sol = solve_finite_horizon_lqr(a, b, q, 1e-3, dt=dt, reference=ref_state)
    kp, kv = sol.gains[:, :, :d], sol.gains[:, :, d:]
    x0 = np.array([0.3, 0.5])
    traj = simulate(ref, kp, kv, dt=dt, x0=x0, feedforward=sol.feedforward)
    ad, bd, *_ = signal.cont2discrete(
        (a, b, np.eye(2 * d), np.zeros((2 * d, d))), dt, "zoh"
    )
    xi = np.r_[x0, 0.0, 0.0]
    for t in range(n):
        np.testing.assert_allclose(traj.position[t], xi[:d], rtol=0, atol=1e-10)
        u = sol.gains[t] @ (ref_state[t] - xi) + sol.feedforward[t]
        np.testing.assert_allclose(traj.acceleration[t], u, rtol=1e-10, atol=1e-10)
        xi = ad @ xi + bd @ u


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"reference": np.zeros(5)}, "reference must have shape"),
        ({"reference": np.full((5, 2), np.nan)}, "reference contains NaN"),
        ({"dt": 0.0}, "dt must be a finite positive"),
        ({"method": "rk4"}, "method must be"),
        ({"stiffness": np.ones((3, 3))}, "stiffness must be a scalar or have shape"),
        ({"damping": np.ones((4, 2, 2))}, "damping must be a scalar or have shape"),
        ({"x0": np.zeros(3)}, "x0 must have shape"),
        ({"dx0": [np.inf, 0.0]}, "dx0 contains NaN"),
        ({"feedforward": np.zeros((4, 2))}, "feedforward must have shape"),
        ({"perturbation": np.zeros((5, 1))}, "perturbation must have shape"),
    ],
)
def test_simulate_bad_input(kwargs, match):
    args = {
        "reference": np.zeros((5, 2)),
        "stiffness": 10.0,
        "damping": 1.0,
        "dt": 0.01,
    } | kwargs
    ref = args.pop("reference")
    with pytest.raises(ValueError, match=match):
        simulate(ref, **args)


def test_simulate_divergence_is_an_error_not_nan():
    with pytest.raises(ValueError, match="diverged"):
        simulate(np.ones((3000, 1)), -1e6, 0.0, dt=0.1, x0=[0.0])


def test_attractor_path_bad_input():
    x = np.zeros((4, 2))
    with pytest.raises(ValueError, match="stiffness must be invertible"):
        attractor_path(x, x, x, np.diag([1.0, 0.0]), 1.0)
    with pytest.raises(ValueError, match="velocity must have shape"):
        attractor_path(x, np.zeros((4, 3)), x, 1.0, 1.0)
    with pytest.raises(ValueError, match="acceleration contains NaN"):
        attractor_path(x, x, np.full((4, 2), np.nan), 1.0, 1.0)
    with pytest.raises(ValueError, match="position must have shape"):
        attractor_path(np.zeros(4), x, x, 1.0, 1.0)


# ---------------------------------------------------------------- DS-GMR transformer


def test_attractor_transformer_matches_attractor_path():
    rng = np.random.default_rng(5)
    d = 3
    kp = _spd_stack(rng, 1, d, 10.0)[0]
    kv = rng.normal(size=(d, d))
    rows = rng.normal(size=(20, 3 * d))
    est = AttractorTransformer(stiffness=kp, damping=kv).fit(rows)
    want = attractor_path(rows[:, :d], rows[:, d : 2 * d], rows[:, 2 * d :], kp, kv)
    np.testing.assert_allclose(est.transform(rows), want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(est.transform(rows[3:4]), want[3:4], rtol=1e-12)
    assert list(est.get_feature_names_out()) == [
        "attractor_x0",
        "attractor_x1",
        "attractor_x2",
    ]


def test_attractor_transformer_default_damping():
    kp = np.array([[20.0, 3.0], [3.0, 10.0]])
    est = AttractorTransformer(stiffness=kp).fit(np.zeros((1, 6)))
    np.testing.assert_allclose(est.damping_, linalg.sqrtm(2 * kp).real, rtol=1e-12)
    est = AttractorTransformer(stiffness=50.0).fit(np.zeros((1, 3)))
    np.testing.assert_allclose(est.damping_, [[10.0]], rtol=1e-14)


@pytest.mark.parametrize(
    ("params", "width", "match"),
    [
        ({}, 4, "X must have 3 D columns"),
        ({"stiffness": -1.0}, 3, "stiffness must be a finite positive"),
        ({"stiffness": np.diag([1.0, -1.0])}, 6, "stiffness must be symmetric pos"),
        ({"damping": np.ones((3, 3))}, 6, "damping must be a scalar or have shape"),
        ({"damping": np.nan}, 3, "damping contains NaN"),
    ],
)
def test_attractor_transformer_bad_input(params, width, match):
    with pytest.raises(ValueError, match=match):
        AttractorTransformer(**params).fit(np.zeros((2, width)))


# These checks fit random matrices 1, 2, 4, 5 or 10 columns wide; fit refuses
# them, as it must (rows are [x, x', x'']). The checks that use 3 columns pass.
_WIDTH = "random check data are not rows [x, x', x''] of width 3 D"
_EXPECTED = dict.fromkeys(
    [
        "check_dtype_object",
        "check_estimators_dtypes",
        "check_estimators_fit_returns_self",
        "check_estimators_overwrite_params",
        "check_fit2d_1sample",
        "check_fit_check_is_fitted",
        "check_fit_idempotent",
        "check_n_features_in",
        "check_n_features_in_after_fitting",
        "check_positive_only_tag_during_fit",
        "check_readonly_memmap_input",
    ],
    _WIDTH,
)


@parametrize_with_checks(
    [AttractorTransformer()], expected_failed_checks=lambda est: _EXPECTED
)
def test_attractor_transformer_sklearn_compatible(estimator, check):
    check(estimator)
