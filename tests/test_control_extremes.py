"""LQR gains at extreme scales (issue 11, families 4, 5 and 6).

Oracles: ``scipy.linalg.solve_continuous_are`` on covariances of ordinary size,
carried to any scale by the scaling law of eq. 5.2.10 (``Kp(s Sigma) =
s^{-1/2} Kp(Sigma)``, ``Kv(s Sigma) = (2 Kp(s Sigma) + qv / r)^{1/2}``), applied
with ``scipy.linalg.sqrtm``; the one-row and the batch lanes are also held equal
to each other. For the finite horizon: the feedback of a zero reference, and the
linearity of the feedforward in the reference.
"""

import numpy as np
import pytest
from scipy import linalg

from skpbd.control import (
    LQRImpedance,
    double_integrator,
    double_integrator_gains,
    solve_finite_horizon_lqr,
)

# Powers of two 2^e applied to ordinary covariances: subnormal (e = -1040, the
# entries about 1e-314), 1e-301, 1e-211, 1e-151, 1, 1e151, 1e211, 1e301.
EXPONENTS = [-1040, -1000, -700, -500, 0, 500, 700, 1000]


def _spd(rng, d, n, kappa=30.0):
    """``n`` SPD matrices with eigenvalues in [1/kappa, 1]."""
    q, _ = np.linalg.qr(rng.normal(size=(n, d, d)))
    lam = np.exp(rng.uniform(-np.log(kappa), 0.0, size=(n, 1, d)))
    cov = (q * lam) @ np.swapaxes(q, 1, 2)
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


def _rows(cov):
    n, d, _ = cov.shape
    return np.hstack([np.zeros((n, d)), cov.reshape(n, -1)])


def _scipy_gains(cov, r, state_cost, qv):
    d = len(cov)
    a, b = double_integrator(d)
    q = linalg.block_diag(state_cost * np.linalg.inv(cov), qv * np.eye(d))
    k = b.T @ linalg.solve_continuous_are(a, b, q, r * np.eye(d)) / r
    return k[:, :d], k[:, d:]


def _law_gains(cov, exponent, r, state_cost, qv):
    """Gains of ``2^exponent cov`` (exponent even) by the scaling law."""
    kp, _ = _scipy_gains(cov, r, state_cost, qv)
    kp = np.ldexp(kp, -exponent // 2)
    kv = linalg.sqrtm(2.0 * kp + qv / r * np.eye(len(cov))).real
    return kp, kv


def _close(got, want, rtol):
    scale = np.abs(want).max()
    assert np.isfinite(got).all()
    assert np.abs(got - want).max() <= rtol * scale, np.abs(got - want).max() / scale


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("exponent", EXPONENTS)
@pytest.mark.parametrize("qv", [0.0, 0.3])
def test_both_lanes_follow_the_scaling_law(d, exponent, qv):
    """Families 4 and 5: finite, correct gains from subnormal to 1e301 in the
    one-row and in the batch lane, equal to each other."""
    rng = np.random.default_rng(100 + d)
    base = _spd(rng, d, 4)
    cov = np.ldexp(base, exponent)
    # A subnormal input has lost bits: the oracle takes the matrix actually
    # given, scaled up exactly.
    exact = np.ldexp(cov, -exponent)
    est = LQRImpedance(control_cost=0.02, state_cost=1.5, velocity_cost=qv)
    X = _rows(cov)
    est.fit(X)
    batch = est.gains(X)
    for i in range(len(X)):
        kp_ref, kv_ref = _law_gains(exact[i], exponent, 0.02, 1.5, qv)
        one = est.gains(X[i : i + 1])
        _close(one.stiffness[0], kp_ref, 1e-10)
        _close(one.damping[0], kv_ref, 1e-10)
        _close(batch.stiffness[i], kp_ref, 1e-10)
        _close(batch.damping[i], kv_ref, 1e-10)
        _close(one.stiffness[0], batch.stiffness[i], 1e-13)
        _close(one.damping[0], batch.damping[i], 1e-13)


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("scale", [1e-300, 1e-210, 1e210, 1e300])
def test_issue_reproductions_decimal_scales(d, scale):
    """``scale * I`` (the issue's 1e-210, 1e-300, 1e210): ``Kp = scale^{-1/2} I``
    and ``Kv = (2 Kp)^{1/2}`` in both lanes (the D = 2 one-row lane gave inf,
    a ZeroDivisionError and 0)."""
    row = np.r_[np.zeros(d), (scale * np.eye(d)).ravel()][None]
    est = LQRImpedance().fit(row)
    for X in (row, np.vstack([row, row])):
        kp, kv, _ = est.gains(X)
        _close(kp[0], np.eye(d) / np.sqrt(scale), 1e-14)
        _close(kv[0], np.sqrt(2.0 / np.sqrt(scale)) * np.eye(d), 1e-14)


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("qv", [0.0, 0.3])
def test_batch_mixing_ordinary_and_extreme_rows(d, qv):
    """One batch whose rows need no scaling and rows that do (subnormal, 1e-301,
    1e301): each row follows the scaling law and equals its one-row lane."""
    rng = np.random.default_rng(200 + d)
    base = _spd(rng, d, 5)
    exponents = [0, -1040, 0, -1000, 1000]
    cov = np.stack([np.ldexp(c, e) for c, e in zip(base, exponents, strict=True)])
    exact = np.stack([np.ldexp(c, -e) for c, e in zip(cov, exponents, strict=True)])
    est = LQRImpedance(control_cost=0.02, state_cost=1.5, velocity_cost=qv)
    X = _rows(cov)
    batch = est.fit(X).gains(X)
    for i, e in enumerate(exponents):
        kp_ref, kv_ref = _law_gains(exact[i], e, 0.02, 1.5, qv)
        _close(batch.stiffness[i], kp_ref, 1e-10)
        _close(batch.damping[i], kv_ref, 1e-10)
        one = est.gains(X[i : i + 1])
        _close(one.stiffness[0], batch.stiffness[i], 1e-13)
        _close(one.damping[0], batch.damping[i], 1e-13)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_subnormal_covariance(d):
    """Family 5: ``1e-310 I`` gives the finite ``1e155`` in both lanes."""
    var = 1e-310
    assert 0.0 < var < np.finfo(float).tiny
    row = np.r_[np.zeros(d), (var * np.eye(d)).ravel()][None]
    est = LQRImpedance().fit(row)
    want = 1.0 / np.sqrt(var)  # var is the subnormal actually stored
    for X in (row, np.vstack([row, row, row])):
        kp, kv, _ = est.gains(X)
        _close(kp[0], want * np.eye(d), 1e-14)
        _close(kv[0], np.sqrt(2.0 * want) * np.eye(d), 1e-14)
    kp, _, _ = LQRImpedance().fit([[0, 1.0]]).gains([[0, 1e-310]])
    np.testing.assert_allclose(kp[0, 0, 0], 1.0 / np.sqrt(1e-310), rtol=1e-14)


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("n_rows", [1, 3])
def test_unrepresentable_gains_are_refused(d, n_rows):
    """Gains above the float64 maximum: a ValueError that says so, never inf."""
    cov = 1e-300 * np.eye(d)
    X = np.repeat(np.r_[np.zeros(d), cov.ravel()][None], n_rows, axis=0)
    est = LQRImpedance(state_cost=1e200, control_cost=1e-200).fit(X)
    with pytest.raises(ValueError, match="too large to be represented"):
        est.gains(X)
    # the same costs on an ordinary covariance: 1e200 is representable
    X[:, d:] = np.eye(d).ravel()
    np.testing.assert_allclose(est.gains(X).stiffness[0], 1e200 * np.eye(d))


@pytest.mark.parametrize("exponent", [-1000, 0, 1000])
def test_matrix_control_cost_at_extreme_scales(exponent):
    """``R = 2^e R0``: ``Kp(R) = 2^{-e/2} Kp(R0)`` (the cost factor is
    normalized as the covariances are), both lanes."""
    rng = np.random.default_rng(7)
    d = 3
    cov = _spd(rng, d, 3)
    r0 = _spd(rng, d, 1)[0] + 0.1 * np.eye(d)
    X = _rows(cov)
    est = LQRImpedance(control_cost=np.ldexp(r0, exponent)).fit(X)
    batch = est.gains(X)
    a, b = double_integrator(d)
    for i in range(len(X)):
        q = linalg.block_diag(np.linalg.inv(cov[i]), np.zeros((d, d)))
        k = np.linalg.solve(r0, b.T @ linalg.solve_continuous_are(a, b, q, r0))
        kp_ref = np.ldexp(k[:, :d], -exponent // 2)
        kv_ref = np.ldexp(k[:, d:], -exponent // 4)
        one = est.gains(X[i : i + 1])
        for got in (one.stiffness[0], batch.stiffness[i]):
            _close(got, kp_ref, 1e-9)
        for got in (one.damping[0], batch.damping[i]):
            _close(got, kv_ref, 1e-9)


def test_double_integrator_gains_overflowing_ratio():
    """``Q / r`` = 1e600 overflows, its square root 1e300 does not."""
    kp, kv = double_integrator_gains([[1e300]], control_cost=1e-300)
    np.testing.assert_allclose(kp[0, 0], 1e300, rtol=1e-14)
    np.testing.assert_allclose(kv[0, 0], np.sqrt(2e300), rtol=1e-14)
    kp, kv = double_integrator_gains(np.diag([1e-310, 4e-310]))
    np.testing.assert_allclose(np.diag(kp), np.sqrt([1e-310, 4e-310]), rtol=1e-14)
    with pytest.raises(ValueError, match="too large to be represented"):
        double_integrator_gains([[1e300]], control_cost=1e-300, velocity_cost=1e10)


# ---------------------------------------------------------------- finite horizon


def _finite_problem(rng, n_t=20):
    d = 2
    a, b = double_integrator(d)
    cov = _spd(rng, d, n_t)
    q = np.zeros((n_t, 2 * d, 2 * d))
    q[:, :d, :d] = np.linalg.inv(cov)
    ref = np.hstack([rng.uniform(1.0, 2.0, size=(n_t, d)), np.zeros((n_t, d))])
    return a, b, q, ref


@pytest.mark.parametrize("magnitude", [1e154, 1e200, 1e300])
def test_finite_horizon_large_reference(magnitude):
    """Family 6: the feedback is bit for bit that of a zero reference; the
    feedforward and the offset are linear in the reference."""
    rng = np.random.default_rng(3)
    a, b, q, ref = _finite_problem(rng)
    kw = {"dt": 0.05, "terminal_cost": q[-1]}
    zero = solve_finite_horizon_lqr(a, b, q, 0.1, n_steps=len(q), **kw)
    unit = solve_finite_horizon_lqr(a, b, q, 0.1, reference=ref, **kw)
    big = solve_finite_horizon_lqr(a, b, q, 0.1, reference=magnitude * ref, **kw)
    np.testing.assert_array_equal(big.gains, zero.gains)
    np.testing.assert_array_equal(big.riccati, zero.riccati)
    _close(big.feedforward, magnitude * unit.feedforward, 1e-12)
    _close(big.offset, magnitude * unit.offset, 1e-12)


def test_finite_horizon_general_system_large_reference():
    """The same for a system that is not a double integrator."""
    rng = np.random.default_rng(4)
    a = rng.normal(size=(3, 3))
    b = rng.normal(size=(3, 2))
    ref = rng.normal(size=(15, 3))
    kw = {"dt": 0.1, "terminal_cost": np.eye(3)}
    zero = solve_finite_horizon_lqr(a, b, np.eye(3), 1.0, n_steps=15, **kw)
    unit = solve_finite_horizon_lqr(a, b, np.eye(3), 1.0, reference=ref, **kw)
    big = solve_finite_horizon_lqr(a, b, np.eye(3), 1.0, reference=1e200 * ref, **kw)
    np.testing.assert_array_equal(big.gains, zero.gains)
    _close(big.feedforward, 1e200 * unit.feedforward, 1e-12)


def test_finite_horizon_unrepresentable_feedforward():
    a, b = double_integrator(1)
    ref = np.array([[1e308, 0.0], [-1e308, 0.0]])
    with pytest.raises(ValueError, match="cannot be represented"):
        solve_finite_horizon_lqr(a, b, 1e10 * np.eye(2), 1.0, dt=0.1, reference=ref)


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("offset", [1e154, 1e200, 1e300])
def test_lqr_impedance_finite_large_means(d, offset):
    """``LQRImpedance(horizon="finite")`` with means of any size: the gains are
    those of zero means (bit for bit); the feedforward is invariant to shifting
    the means (double integrator) and linear in them."""
    rng = np.random.default_rng(20 + d)
    cov = _spd(rng, d, 12)
    X0 = _rows(cov)
    # multiples of 2^-20, so that a shift by 2^30 is exact
    X0[:, :d] = np.round(rng.uniform(1.0, 2.0, size=(12, d)) * 2**20) / 2**20
    est = LQRImpedance(horizon="finite", dt=0.05, feedforward=True).fit(X0)
    ref = est.gains(X0)
    Xz = X0.copy()
    Xz[:, :d] = 0.0
    zero = est.gains(Xz)
    big = X0.copy()
    big[:, :d] *= offset
    got = est.gains(big)
    np.testing.assert_array_equal(got.stiffness, zero.stiffness)
    np.testing.assert_array_equal(got.damping, zero.damping)
    _close(got.feedforward, offset * ref.feedforward, 1e-12)
    shifted = X0.copy()
    shifted[:, :d] += 2.0**30  # exact shift
    _close(est.gains(shifted).feedforward, ref.feedforward, 1e-12)


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize(
    "params", [{"horizon": "finite"}, {"velocity_cost": np.eye(3) * 0.1}]
)
def test_precision_overflow_refused(d, params):
    """The finite horizon and the per-row ARE need ``Q = Sigma^{-1}`` itself;
    when it overflows they say so (the closed form does not need it)."""
    if "velocity_cost" in params:
        params = {"velocity_cost": 0.1 * np.eye(d)}
    good = np.r_[np.zeros(d), np.eye(d).ravel()]
    bad = np.r_[np.zeros(d), (1e-310 * np.eye(d)).ravel()]
    X = np.vstack([good, bad, good])
    est = LQRImpedance(**params).fit(X)
    with pytest.raises(ValueError, match="X row 1: the precision .* overflows"):
        est.gains(X)


@pytest.mark.parametrize("scale", [1e-200, 1.0, 1e200])
@pytest.mark.parametrize("n_rows", [1, 2])
def test_asymmetry_refused_at_any_scale(scale, n_rows):
    """The symmetry test is relative to each block's magnitude (its squares
    no longer underflow at 1e-200 or overflow at 1e200)."""
    cov = scale * np.array([[1.0, 0.5, 0.0], [0.4, 1.0, 0.0], [0.0, 0.0, 1.0]])
    bad = np.r_[np.zeros(3), cov.ravel()]
    good = np.r_[np.zeros(3), np.eye(3).ravel()]
    X = np.vstack([good, bad])[-n_rows:]
    est = LQRImpedance().fit(X)
    with pytest.raises(ValueError, match=f"X row {n_rows - 1}: .* not symmetric"):
        est.gains(X)
