"""Tests of skpbd.control._riccati against scipy's solvers and brute force.

Oracles: ``scipy.linalg.solve_continuous_are`` / ``solve_discrete_are``, the
CAREX benchmark problems (Benner, Laub and Mehrmann, 1995), ``scipy.linalg.sqrtm``,
``scipy.signal.cont2discrete`` and a batch least-squares solution of the whole
discretized horizon.
"""

import numpy as np
import pytest
from scipy import linalg, signal

from skpbd.control import (
    double_integrator,
    double_integrator_gains,
    solve_continuous_are,
    solve_finite_horizon_lqr,
)

EPS = np.finfo(float).eps


def _as_r(r, m):
    return r * np.eye(m) if np.ndim(r) == 0 else np.asarray(r)


def _relative_residual(a, b, q, r, p):
    """Normwise backward error of ``p`` for the CARE, computed the same way for
    every solver: ``|Res|_1 / (|Q| + 2 |A| |P| + |P|^2 |G|)``."""
    r = _as_r(r, b.shape[1])
    pb = p @ b
    res = a.T @ p + p @ a + q - pb @ np.linalg.solve(r, pb.T)
    g = b @ np.linalg.solve(r, b.T)
    n1 = lambda x: np.linalg.norm(x, 1)  # noqa: E731
    return n1(res) / (n1(q) + 2 * n1(a) * n1(p) + n1(p) ** 2 * n1(g))


def _carex():
    """CAREX examples 1-5, 7-14, 16, 17 with their default parameters."""
    bd = linalg.block_diag
    v = np.array([[1.0, -2, -2], [-2, 1, -2], [-2, -2, 1]])
    a4 = (
        np.diag([-0.991, -1.051, -1.118, -1.548, -1.64, -1.721, -1.823, -1.943])
        + np.diag([0.529, 0.596, 0.596, 0.718, 0.799, 0.901, 1.021], 1)
        + np.diag([0.522, 0.522, 0.522, 0.922, 0.922, 0.922, 0.922], -1)
    )
    b4 = (
        np.array(
            [
                [3.84, 4.00, 37.60, 3.08, 2.36, 2.88, 3.08, 3.00],
                [-2.88, -3.04, -2.80, -2.32, -3.32, -3.82, -4.12, -3.96],
            ]
        ).T
        * 0.001
    )
    q4 = np.eye(8) * np.array([1, 1, 1, 1, 0.1, 0.1, 0.1, 0.1])
    for i, j, val in [(0, 4, 0.5), (0, 7, 0.1), (1, 4, 0.1), (2, 5, 0.5)]:
        q4[i, j] = q4[j, i] = val
    a5 = np.zeros((9, 9))
    a5[:5, [0, 1, 2, 3, 4, 8]] = [
        [-4.019, 5.120, 0, 0, -2.082, 0.870],
        [-0.346, 0.986, 0, 0, -2.340, 0.970],
        [-7.909, 15.407, -4.069, 0, -6.450, 2.680],
        [-21.816, 35.606, -0.339, -3.870, -17.800, 7.390],
        [-60.196, 98.188, -7.907, 0.340, -53.008, 20.400],
    ]
    a5[5, [4, 5, 7]] = [94.0, -147.2, 53.2]
    a5[6, [5, 6]] = [94.0, -147.2]
    a5[7, [5, 7]] = [12.8, -31.6]
    a5[8, [4, 7, 8]] = [12.8, 18.8, -31.6]
    b5 = np.zeros((9, 3))
    b5[:5] = [
        [0.010, -0.011, -0.151],
        [0.003, -0.021, 0.0],
        [0.009, -0.059, 0.0],
        [0.024, -0.162, 0.0],
        [0.068, -0.445, 0.0],
    ]
    a16 = (
        np.eye(64, k=-1)
        - 2 * np.eye(64)
        + np.eye(64, k=1)
        + np.rot90(bd(1.0, np.zeros((62, 62)), 1.0))
    )
    return {
        1: (np.diag([1.0], 1), np.array([[0.0], [1]]), bd(1.0, 2.0), 1.0),
        2: (
            np.array([[4, 3], [-4.5, -3.5]]),
            np.array([[1.0], [-1]]),
            np.array([[9, 6], [6, 4.0]]),
            1.0,
        ),
        3: (
            np.array(
                [
                    [0, 1, 0, 0],
                    [0, -1.89, 0.39, -5.53],
                    [0, -0.034, -2.98, 2.43],
                    [0.034, -0.0011, -0.99, -0.21],
                ]
            ),
            np.array([[0, 0], [0.36, -1.6], [-0.95, -0.032], [0.03, 0]]),
            np.array(
                [
                    [2.313, 2.727, 0.688, 0.023],
                    [2.727, 4.271, 1.148, 0.323],
                    [0.688, 1.148, 0.313, 0.102],
                    [0.023, 0.323, 0.102, 0.083],
                ]
            ),
            np.eye(2),
        ),
        4: (a4, b4, q4, np.eye(2)),
        5: (a5, b5, np.eye(9), np.eye(3)),
        7: (bd(1.0, -2.0), np.array([[1e-6], [0]]), np.ones((2, 2)), 1.0),
        8: (
            bd(-0.1, -0.02),
            np.array([[0.1, 0], [0.001, 0.01]]),
            np.array([[100, 1000], [1000, 10000.0]]),
            np.ones((2, 2)) + bd(1e-6, 0),
        ),
        9: (np.array([[0, 1e6], [0, 0]]), np.array([[0], [1.0]]), np.eye(2), 1.0),
        10: (np.array([[1 + 1e-7, 1], [1, 1 + 1e-7]]), np.eye(2), np.eye(2), np.eye(2)),
        11: (
            np.array([[3, 1.0], [4, 2]]),
            np.array([[1.0], [1]]),
            np.array([[-11, -5], [-5, -2.0]]),
            1.0,
        ),
        12: (
            np.array([[7e6, 2e6, 0], [2e6, 6e6, -2e6], [0, -2e6, 5e6]]) / 3,
            np.eye(3),
            v @ np.diag([1e-6, 1, 1e6]) @ v / 9,
            1e6 * np.eye(3),
        ),
        13: (
            np.array(
                [
                    [0, 0.4, 0, 0],
                    [0, 0, 0.345, 0],
                    [0, -0.524e6, -0.465e6, 0.262e6],
                    [0, 0, 0, -1e6],
                ]
            ),
            np.array([[0, 0, 0, 1e6]]).T,
            np.diag([1.0, 0, 1, 0]),
            1.0,
        ),
        14: (
            np.array(
                [
                    [-1e-6, 1, 0, 0],
                    [-1, -1e-6, 0, 0],
                    [0, 0, 1e-6, 1],
                    [0, 0, -1, 1e-6],
                ]
            ),
            np.ones((4, 1)),
            np.ones((4, 4)),
            1.0,
        ),
        16: (a16, np.eye(64), np.eye(64), np.eye(64)),
        17: (
            np.diag(np.ones(20), 1),
            np.flipud(np.eye(21, 1)),
            np.diag(np.r_[1.0, np.zeros(20)]),
            1.0,
        ),
    }


CAREX = _carex()


# ---------------------------------------------------------------- ARE accuracy


@pytest.mark.parametrize("method", ["schur", "eigen"])
@pytest.mark.parametrize("number", sorted(CAREX))
def test_carex_residual_matches_scipy(number, method):
    """Backward error no worse than scipy's (or at rounding level) on CAREX."""
    a, b, q, r = CAREX[number]
    p = solve_continuous_are(a, b, q, r, method=method)
    p_ref = linalg.solve_continuous_are(a, b, q, _as_r(r, b.shape[1]))
    ours = _relative_residual(a, b, q, r, p)
    theirs = _relative_residual(a, b, q, r, p_ref)
    assert ours <= max(theirs, 1e-14), (ours, theirs)
    np.testing.assert_array_equal(p, p.T)


def test_balancing_and_refinement_are_needed():
    """CAREX 7 (a barely controllable unstable mode): the plain Schur method
    misses by many orders; the default (balanced, refined) reaches rounding."""
    a, b, q, r = CAREX[7]
    plain = solve_continuous_are(a, b, q, r, balance=False, refine=False)
    default = solve_continuous_are(a, b, q, r)
    assert _relative_residual(a, b, q, r, plain) > 1e-8
    assert _relative_residual(a, b, q, r, default) < 1e-15


def test_defective_hamiltonian_eigen_method():
    """CAREX 1 has a double closed-loop pole at -1 (defective Hamiltonian): the
    eigenvector basis is singular, the generalized eigenspace is not."""
    a, b, q, r = CAREX[1]
    ham_eig = np.linalg.eigvals(np.block([[a, -b @ b.T], [-q, -a.T]]))
    assert np.sum(np.abs(ham_eig + 1) < 1e-6) == 2
    p = solve_continuous_are(a, b, q, r, method="eigen", refine=False)
    np.testing.assert_allclose(p, linalg.solve_continuous_are(a, b, q, [[r]]), 1e-7)


def _random_stabilizable(rng, n, m):
    a = rng.normal(size=(n, n))  # typically unstable
    b = rng.normal(size=(n, m))  # controllable with probability one
    c = rng.normal(size=(n, n))
    q = c @ c.T / n
    e = rng.normal(size=(m, m))
    r = e @ e.T + 0.5 * np.eye(m)
    return a, b, q, r


@pytest.mark.parametrize("method", ["schur", "eigen"])
@pytest.mark.parametrize("seed", range(8))
def test_random_systems_agree_with_scipy(seed, method):
    rng = np.random.default_rng(seed)
    n, m = [(2, 1), (3, 2), (4, 1), (6, 3)][seed % 4]
    a, b, q, r = _random_stabilizable(rng, n, m)
    p = solve_continuous_are(a, b, q, r, method=method)
    p_ref = linalg.solve_continuous_are(a, b, q, r)
    np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-9 * np.abs(p_ref).max())
    assert _relative_residual(a, b, q, r, p) < 1e-14
    closed = np.linalg.eigvals(a - b @ np.linalg.solve(r, b.T @ p))
    assert closed.real.max() < 0
    assert np.linalg.eigvalsh(p).min() > 0  # Q > 0 here, so P > 0


def test_scalar_r_means_identity():
    rng = np.random.default_rng(1)
    a, b, q, _ = _random_stabilizable(rng, 4, 2)
    np.testing.assert_allclose(
        solve_continuous_are(a, b, q, 0.3),
        linalg.solve_continuous_are(a, b, q, 0.3 * np.eye(2)),
        rtol=1e-10,
    )


# ---------------------------------------------------------------- ARE errors


def _di():
    a, b = double_integrator(1)
    return a, b, np.diag([1.0, 0.0]), 1.0


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"a": np.zeros((2, 3))}, "a must be a non-empty square"),
        ({"b": np.zeros((3, 1))}, "b must have shape"),
        ({"q": np.array([[1.0, 1.0], [0.0, 1.0]])}, "q must be symmetric"),
        ({"q": np.eye(3)}, "q must have shape"),
        ({"r": 0.0}, "r must be a finite positive"),
        ({"r": -1.0}, "r must be a finite positive"),
        ({"r": np.array([[1.0, 2.0], [2.0, 1.0]])}, "r must be a positive scalar"),
        ({"a": np.array([[np.nan, 1.0], [0.0, 0.0]])}, "a contains NaN"),
        ({"q": np.array([[1.0, 0], [0, np.inf]])}, "q contains NaN"),
        ({"b": np.array([[0.0], [1j]])}, "b must be real"),
    ],
)
def test_are_bad_input(change, match):
    args = dict(zip("abqr", _di(), strict=True)) | change
    with pytest.raises(ValueError, match=match):
        solve_continuous_are(**args)


def test_are_r_not_positive_definite():
    a = np.zeros((2, 2))
    b = np.eye(2)
    with pytest.raises(ValueError, match="r must be symmetric positive definite"):
        solve_continuous_are(a, b, np.eye(2), np.diag([1.0, -1.0]))
    with pytest.raises(ValueError, match="r must be symmetric"):
        solve_continuous_are(a, b, np.eye(2), np.array([[1.0, 0.5], [0.0, 1.0]]))


def test_are_unknown_method():
    with pytest.raises(ValueError, match="method must be"):
        solve_continuous_are(*_di(), method="newton")


@pytest.mark.parametrize("method", ["schur", "eigen"])
def test_no_stabilizing_solution_uncontrollable(method):
    """An unstable mode that B cannot reach."""
    a = np.diag([1.0, -1.0])
    b = np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="no stabilizing solution"):
        solve_continuous_are(a, b, np.eye(2), 1.0, method=method)


@pytest.mark.parametrize("method", ["schur", "eigen"])
def test_no_stabilizing_solution_imaginary_axis(method):
    """An undamped oscillator with Q = 0: Hamiltonian eigenvalues +-i."""
    a = np.array([[0.0, 1.0], [-1.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="no stabilizing solution"):
        solve_continuous_are(a, b, np.zeros((2, 2)), 1.0, method=method)


# ---------------------------------------------------------------- double integrator


@pytest.mark.parametrize(("c1", "c2"), [(1.0, 1.0), (100.0, 0.01), (3e-4, 7.0)])
def test_scalar_double_integrator_ideal_damping(c1, c2):
    """Eq. 5.2.8-5.2.9: kv = sqrt(2 kp), damping ratio 1/sqrt(2), kp = sqrt(c1/c2)."""
    a, b = double_integrator(1)
    p = linalg.solve_continuous_are(a, b, np.diag([c1, 0.0]), [[c2]])
    kp_ref, kv_ref = (b.T @ p / c2)[0]
    kp, kv = double_integrator_gains([[c1]], c2)
    np.testing.assert_allclose([kp[0, 0], kv[0, 0]], [kp_ref, kv_ref], rtol=1e-12)
    np.testing.assert_allclose(kp[0, 0], np.sqrt(c1 / c2), rtol=1e-14)
    np.testing.assert_allclose(kv[0, 0], np.sqrt(2 * kp[0, 0]), rtol=1e-14)
    np.testing.assert_allclose(kv[0, 0] / (2 * np.sqrt(kp[0, 0])), 1 / np.sqrt(2))
    p_ours = solve_continuous_are(a, b, np.diag([c1, 0.0]), c2)
    np.testing.assert_allclose(b.T @ p_ours / c2, [[kp_ref, kv_ref]], rtol=1e-12)


def _random_spd(rng, n_mats, d, spread=1.0):
    x = rng.normal(size=(n_mats, d, d))
    scales = np.exp(spread * rng.normal(size=(n_mats, 1, d)))
    return x * scales @ np.swapaxes(x * scales, -1, -2) + 0.1 * np.eye(d)


def _scipy_gains(q_pos, r, q_vel):
    d = q_pos.shape[0]
    a, b = double_integrator(d)
    r = r * np.eye(d) if np.ndim(r) == 0 else np.asarray(r)
    p = linalg.solve_continuous_are(a, b, linalg.block_diag(q_pos, q_vel), r)
    k = np.linalg.solve(r, b.T @ p)
    return k[:, :d], k[:, d:]


@pytest.mark.parametrize("d", [1, 2, 3, 4])
def test_eq_5_2_10_on_random_spd(d):
    """Kp = V D V^T, Kv = V (2D)^{1/2} V^T, against scipy's ARE to 1e-10."""
    rng = np.random.default_rng(d)
    q = _random_spd(rng, 20, d)
    r = 0.05
    kp, kv = double_integrator_gains(q, r)
    for i in range(len(q)):
        kp_ref, kv_ref = _scipy_gains(q[i], r, np.zeros((d, d)))
        scale = np.abs(kv_ref).max() + np.abs(kp_ref).max()
        np.testing.assert_allclose(kp[i], kp_ref, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(kv[i], kv_ref, rtol=0, atol=1e-10 * scale)
        eigval, eigvec = np.linalg.eigh(kp_ref)
        np.testing.assert_allclose(
            kv[i], eigvec @ np.diag(np.sqrt(2 * eigval)) @ eigvec.T, atol=1e-10 * scale
        )
    np.testing.assert_array_equal(kp, np.swapaxes(kp, 1, 2))


def test_velocity_cost_scalar_against_scipy():
    rng = np.random.default_rng(5)
    q = _random_spd(rng, 10, 3)
    r, qv = 0.2, 0.7
    kp, kv = double_integrator_gains(q, r, velocity_cost=qv)
    for i in range(len(q)):
        kp_ref, kv_ref = _scipy_gains(q[i], r, qv * np.eye(3))
        scale = np.abs(kv_ref).max() + np.abs(kp_ref).max()
        np.testing.assert_allclose(kp[i], kp_ref, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(kv[i], kv_ref, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(
            kv[i], linalg.sqrtm(2 * kp[i] + qv / r * np.eye(3)), atol=1e-10 * scale
        )


def test_matrix_control_cost_against_scipy():
    """R = L L^T: Kp not symmetric, still Kv = (2 Kp)^{1/2} (principal root)."""
    rng = np.random.default_rng(6)
    q = _random_spd(rng, 10, 3)
    r = _random_spd(rng, 1, 3)[0] * 0.1
    kp, kv = double_integrator_gains(q, r)
    for i in range(len(q)):
        kp_ref, kv_ref = _scipy_gains(q[i], r, np.zeros((3, 3)))
        scale = np.abs(kv_ref).max() + np.abs(kp_ref).max()
        np.testing.assert_allclose(kp[i], kp_ref, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(kv[i], kv_ref, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(
            kv[i], linalg.sqrtm(2 * kp[i]).real, atol=1e-10 * scale
        )


def test_double_integrator_gains_bad_input():
    q = np.eye(2)[None]
    with pytest.raises(ValueError, match="velocity_cost must be 0"):
        double_integrator_gains(q, np.diag([1.0, 2.0]), velocity_cost=1.0)
    with pytest.raises(ValueError, match="position_cost must be symmetric positive"):
        double_integrator_gains(np.diag([1.0, -1.0]))
    with pytest.raises(ValueError, match="control_cost must be a finite positive"):
        double_integrator_gains(q, 0.0)
    with pytest.raises(ValueError, match="velocity_cost must be a finite non-neg"):
        double_integrator_gains(q, 1.0, velocity_cost=-1.0)
    with pytest.raises(ValueError, match="position_cost contains NaN"):
        double_integrator_gains(np.full((2, 2), np.nan))
    with pytest.raises(ValueError, match="position_cost must have shape"):
        double_integrator_gains(np.ones(3))
    with pytest.raises(ValueError, match="control_cost must be symmetric positive"):
        double_integrator_gains(q, -np.eye(2))


def test_double_integrator_layout():
    a, b = double_integrator(2)
    np.testing.assert_array_equal(a, [[0, 0, 1, 0], [0, 0, 0, 1], [0] * 4, [0] * 4])
    np.testing.assert_array_equal(b, [[0, 0], [0, 0], [1, 0], [0, 1]])
    with pytest.raises(ValueError, match="n_dims must be a positive integer"):
        double_integrator(0)


# ---------------------------------------------------------------- finite horizon


def _discretize(a, b, dt):
    """Zero-order hold by scipy.signal (independent of the code under test)."""
    n, m = b.shape
    ad, bd, *_ = signal.cont2discrete((a, b, np.eye(n), np.zeros((n, m))), dt, "zoh")
    return ad, bd


def _psd_sqrt(mat):
    w, v = np.linalg.eigh(mat)
    return (v * np.sqrt(np.maximum(w, 0))) @ v.T


def _batch_solution(ad, bd, q, r, ref, p_final, dt, t0):
    """Brute force: the tail problem from step t0 as one least-squares problem.

    Unknowns u_{t0..T-1}; xi_{t0+k} = Ad^k xi_{t0} + sum_j Ad^{k-1-j} Bd u_j.
    Returns K_{t0}, f_{t0}, P_{t0}, d_{t0} of the optimal affine law and the
    cost-to-go (the cost is exactly quadratic in xi_{t0}).
    """
    n_t, n = ref.shape
    m = bd.shape[1]
    h = n_t - t0  # number of controls
    powers = [np.linalg.matrix_power(ad, k) for k in range(h + 1)]
    sx = np.vstack(powers)  # states xi_{t0..T}, ((h+1) n, n)
    su = np.zeros(((h + 1) * n, h * m))
    for k in range(1, h + 1):
        for j in range(k):
            su[k * n : (k + 1) * n, j * m : (j + 1) * m] = powers[k - 1 - j] @ bd
    weights = [_psd_sqrt(q[t0 + k] * dt) for k in range(h)] + [_psd_sqrt(p_final)]
    lq = linalg.block_diag(*weights)
    lr = linalg.block_diag(*[_psd_sqrt(r[t0 + k] * dt) for k in range(h)])
    refs = np.concatenate([ref[t0:], ref[-1:]]).ravel()
    # residual(u, xi0) = [Lq (refs - Sx xi0 - Su u); Lr u] = b0 - E xi0 - A u
    mat = np.vstack([lq @ su, lr])
    e_mat = np.vstack([lq @ sx, np.zeros((h * m, n))])
    b0 = np.concatenate([lq @ refs, np.zeros(h * m)])
    pinv = np.linalg.pinv(mat)
    k_gain = (pinv @ e_mat)[:m]  # du/dxi0 = -A^+ E = -K
    ref0 = ref[t0]
    f = (pinv @ (b0 - e_mat @ ref0))[:m]
    proj = np.eye(len(b0)) - mat @ pinv
    p0 = e_mat.T @ proj @ e_mat
    d0 = e_mat.T @ proj @ (b0 - e_mat @ ref0)
    return k_gain, f, p0, d0


def test_finite_horizon_matches_batch_least_squares():
    """Time-varying Q_t, R_t, reference and terminal cost, to 1e-8."""
    rng = np.random.default_rng(0)
    n, m, n_t, dt = 4, 2, 25, 0.05
    a = rng.normal(size=(n, n))
    b = rng.normal(size=(n, m))
    c = rng.normal(size=(n_t, n, 2))
    q = c @ np.swapaxes(c, 1, 2)  # rank 2: only semi-definite
    r = _random_spd(rng, n_t, m)
    ref = np.cumsum(rng.normal(size=(n_t, n)), axis=0)
    p_final = _random_spd(rng, 1, n)[0]
    sol = solve_finite_horizon_lqr(
        a, b, q, r, dt=dt, reference=ref, terminal_cost=p_final
    )
    assert sol.gains.shape == (n_t, m, n)
    assert sol.feedforward.shape == (n_t, m)
    assert sol.riccati.shape == (n_t + 1, n, n)
    assert sol.offset.shape == (n_t + 1, n)
    ad, bd = _discretize(a, b, dt)
    for t0 in (0, 7, n_t - 2, n_t - 1):
        k_ref, f_ref, p_ref, d_ref = _batch_solution(ad, bd, q, r, ref, p_final, dt, t0)
        for got, want in [
            (sol.gains[t0], k_ref),
            (sol.feedforward[t0], f_ref),
            (sol.riccati[t0], p_ref),
            (sol.offset[t0], d_ref),
        ]:
            np.testing.assert_allclose(
                got, want, rtol=0, atol=1e-8 * max(np.abs(want).max(), 1.0)
            )


def test_finite_horizon_rollout_equals_batch_controls():
    """The controller u_t = K_t (ref_t - xi_t) + f_t reproduces the batch optimum."""
    rng = np.random.default_rng(1)
    d, n_t, dt = 2, 40, 0.02
    a, b = double_integrator(d)
    cov = _random_spd(rng, n_t, d) * 0.01
    q = np.zeros((n_t, 2 * d, 2 * d))
    q[:, :d, :d] = np.linalg.inv(cov)
    ref = np.zeros((n_t, 2 * d))
    ref[:, :d] = np.c_[np.sin(np.linspace(0, 3, n_t)), np.linspace(0, 1, n_t) ** 2]
    sol = solve_finite_horizon_lqr(a, b, q, 1e-3, dt=dt, reference=ref)
    ad, bd = _discretize(a, b, dt)
    xi = np.r_[0.5, -0.3, 0.0, 0.0]
    controls = []
    for t in range(n_t):
        u = sol.gains[t] @ (ref[t] - xi) + sol.feedforward[t]
        controls.append(u)
        xi = ad @ xi + bd @ u
    # Batch optimum from the same initial state: u* = A^+ (b0 - E xi0).
    r = np.broadcast_to(1e-3 * np.eye(d), (n_t, d, d))
    k0, f0, *_ = _batch_solution(ad, bd, q, r, ref, np.zeros((4, 4)), dt, 0)
    np.testing.assert_allclose(
        controls[0], k0 @ (ref[0] - np.r_[0.5, -0.3, 0, 0]) + f0, rtol=1e-8
    )
    for t0 in (5, 20, 38):
        # Re-derive the optimum of the tail from the state reached at t0.
        xi0 = np.r_[0.5, -0.3, 0.0, 0.0]
        for t in range(t0):
            xi0 = ad @ xi0 + bd @ controls[t]
        k_t, f_t, *_ = _batch_solution(ad, bd, q, r, ref, np.zeros((4, 4)), dt, t0)
        want = k_t @ (ref[t0] - xi0) + f_t
        np.testing.assert_allclose(
            controls[t0], want, rtol=0, atol=1e-8 * np.abs(want).max()
        )
    assert np.abs(controls[-1]).max() == 0.0  # zero terminal cost: zero last gain


def test_feedforward_is_zero_when_reference_is_an_equilibrium():
    """A constant position with zero velocity needs no feedforward with
    P_T = 0... except near the end where the gains fade; d_t = 0 throughout."""
    a, b = double_integrator(2)
    n_t = 50
    q = np.broadcast_to(np.diag([4.0, 1.0, 0.0, 0.0]), (n_t, 4, 4))
    ref = np.broadcast_to(np.r_[1.0, -2.0, 0.0, 0.0], (n_t, 4))
    sol = solve_finite_horizon_lqr(a, b, q, 0.1, dt=0.01, reference=ref)
    np.testing.assert_allclose(sol.feedforward, 0.0, atol=1e-12)
    np.testing.assert_allclose(sol.offset, 0.0, atol=1e-12)


def test_finite_horizon_converges_to_infinite_horizon():
    """Far from the end of a long horizon with constant Q the gains equal the
    discrete ARE's exactly and the continuous ARE's to first order in dt."""
    rng = np.random.default_rng(3)
    d, r = 2, 0.01
    a, b = double_integrator(d)
    cov = _random_spd(rng, 1, d)[0] * 0.05
    q = linalg.block_diag(np.linalg.inv(cov), np.zeros((d, d)))
    kp_c, kv_c = _scipy_gains(q[:d, :d], r, np.zeros((d, d)))
    k_cont = np.hstack([kp_c, kv_c])
    errors = []
    for dt in (2e-3, 1e-3):
        n_t = int(round(4.0 / dt))
        sol = solve_finite_horizon_lqr(a, b, q, r, dt=dt, n_steps=n_t)
        ad, bd = _discretize(a, b, dt)
        s = linalg.solve_discrete_are(ad, bd, q * dt, r * dt * np.eye(d))
        k_disc = np.linalg.solve(r * dt * np.eye(d) + bd.T @ s @ bd, bd.T @ s @ ad)
        np.testing.assert_allclose(sol.gains[0], k_disc, rtol=1e-8)
        np.testing.assert_allclose(sol.riccati[0], s, rtol=1e-8)
        np.testing.assert_array_equal(sol.gains[-1], 0.0)
        errors.append(np.abs(sol.gains[0] - k_cont).max() / np.abs(k_cont).max())
    assert errors[0] < 0.05
    np.testing.assert_allclose(errors[0] / errors[1], 2.0, rtol=0.05)  # O(dt)


def test_finite_horizon_value_decreases_by_stage_cost():
    """Discrete Lyapunov function V_t = xi^T P_t xi of the regulator (section
    5.1.1): along the optimal closed loop it drops by exactly the stage cost."""
    rng = np.random.default_rng(4)
    d, n_t, dt = 3, 200, 0.01
    a, b = double_integrator(d)
    cov = _random_spd(rng, n_t, d) * 0.02
    q = np.zeros((n_t, 2 * d, 2 * d))
    q[:, :d, :d] = np.linalg.inv(cov)
    sol = solve_finite_horizon_lqr(a, b, q, 0.05, dt=dt)
    ad, bd = _discretize(a, b, dt)
    xi = rng.normal(size=2 * d)
    values = []
    for t in range(n_t):
        u = -sol.gains[t] @ xi  # reference 0
        stage = (xi @ q[t] @ xi + 0.05 * u @ u) * dt
        v_now = xi @ sol.riccati[t] @ xi
        xi = ad @ xi + bd @ u
        v_next = xi @ sol.riccati[t + 1] @ xi
        np.testing.assert_allclose(v_now - v_next, stage, rtol=1e-9)
        values.append(v_now)
    assert np.all(np.diff(values) < 0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0}, "dt must be"),
        ({"dt": -1.0}, "dt must be"),
        ({"q": np.broadcast_to(-np.eye(2), (5, 2, 2))}, "q must be symmetric positive"),
        ({"r": np.zeros((5, 1, 1))}, "r must be symmetric positive definite"),
        ({"reference": np.zeros((4, 2))}, "Inconsistent horizon lengths"),
        ({"reference": np.zeros((5, 3))}, "reference must have shape"),
        ({"q": np.eye(2), "r": 1.0}, "horizon is undefined"),
        ({"terminal_cost": -np.eye(2)}, "terminal_cost must be symmetric positive"),
        ({"reference": np.full((5, 2), np.nan)}, "reference contains NaN"),
        ({"n_steps": 0}, "n_steps must be a positive integer"),
    ],
)
def test_finite_horizon_bad_input(kwargs, match):
    a, b = double_integrator(1)
    args = {
        "a": a,
        "b": b,
        "q": np.broadcast_to(np.eye(2), (5, 2, 2)),
        "r": 1.0,
        "dt": 0.1,
    } | kwargs
    with pytest.raises(ValueError, match=match):
        solve_finite_horizon_lqr(**args)


def _continuous_offsets(a, b, q, r, ref, ref_dot, dt, derivative=True):
    """Euler backward integration of the Riccati ODE (eq. 5.1.27) and of the
    feedforward ODE -d' = A^T d - P G d + P xi_hat' - P A xi_hat (eq. 5.1.28,
    corrected); ``derivative=False`` uses the printed ``P xi_hat`` instead."""
    g = b @ b.T / r
    p = np.zeros_like(q)
    d = np.zeros(len(q))
    out = [d]
    for k in range(len(ref) - 1, -1, -1):
        drive = ref_dot[k] if derivative else ref[k]
        d_new = d + dt * (a.T @ d - p @ g @ d + p @ drive - p @ a @ ref[k])
        p = p + dt * (a.T @ p + p @ a - p @ g @ p + q)
        d = d_new
        out.append(d)
    return np.array(out[::-1])


def test_feedforward_converges_to_the_corrected_ode():
    """Eq. 5.1.28 with B^T and the reference derivative is the dt -> 0 limit of
    the exact discrete offsets; the printed form (P xi_hat) is not."""
    a, b = double_integrator(1)
    q, r = np.diag([100.0, 0.0]), 0.1
    errors, printed = [], []
    for dt in (2e-3, 1e-3):
        t = np.arange(int(round(2.0 / dt))) * dt
        ref = np.column_stack([np.sin(2 * t), np.zeros_like(t)])
        ref_dot = np.column_stack([2 * np.cos(2 * t), np.zeros_like(t)])
        sol = solve_finite_horizon_lqr(a, b, q, r, dt=dt, reference=ref)
        cont = _continuous_offsets(a, b, q, r, ref, ref_dot, dt)
        wrong = _continuous_offsets(a, b, q, r, ref, ref_dot, dt, derivative=False)
        early = slice(0, len(t) // 2)  # away from the end of the horizon
        scale = np.abs(sol.offset[early]).max()
        errors.append(np.abs(sol.offset[early] - cont[early]).max() / scale)
        printed.append(np.abs(sol.offset[early] - wrong[early]).max() / scale)
    assert errors[1] < 0.01
    np.testing.assert_allclose(errors[0] / errors[1], 2.0, rtol=0.1)  # O(dt)
    assert min(printed) > 0.5
