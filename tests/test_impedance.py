"""Tests of skpbd.control.LQRImpedance.

Oracles: ``scipy.linalg.solve_continuous_are`` per row with ``Q = inv(cov)`` from
``numpy.linalg.inv``, ``solve_finite_horizon_lqr`` fed independently built costs
(itself checked against batch least squares in test_riccati.py), and
scikit-learn's estimator checks.
"""

import numpy as np
import pytest
from scipy import linalg
from sklearn.exceptions import NotFittedError
from sklearn.utils.estimator_checks import parametrize_with_checks

from skpbd.control import (
    LQRImpedance,
    double_integrator,
    solve_finite_horizon_lqr,
)


def _random_rows(rng, n, d, scale=0.01):
    x = rng.normal(size=(n, d, d))
    cov = scale * (x @ np.swapaxes(x, 1, 2) + 0.2 * np.eye(d))
    mean = rng.normal(size=(n, d))
    return np.hstack([mean, cov.reshape(n, -1)]), mean, cov


def _scipy_row_gains(cov, r, state_cost=1.0, q_vel=None):
    d = cov.shape[0]
    a, b = double_integrator(d)
    r = r * np.eye(d) if np.ndim(r) == 0 else np.asarray(r)
    q_vel = np.zeros((d, d)) if q_vel is None else q_vel
    q = linalg.block_diag(state_cost * np.linalg.inv(cov), q_vel)
    k = np.linalg.solve(r, b.T @ linalg.solve_continuous_are(a, b, q, r))
    return k[:, :d], k[:, d:]


def _assert_gains_close(got, want, rtol=1e-10):
    np.testing.assert_allclose(got, want, rtol=0, atol=rtol * np.abs(want).max())


# ------------------------------------------------------------- infinite horizon


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize(
    "params",
    [
        {"control_cost": 0.01},
        {"control_cost": 0.5, "state_cost": 3.0},
        {"control_cost": 0.1, "velocity_cost": 2.0},
    ],
)
def test_infinite_horizon_matches_scipy(d, params):
    rng = np.random.default_rng(d)
    X, _, cov = _random_rows(rng, 15, d)
    est = LQRImpedance(**params).fit(X)
    kp, kv, ff = est.gains(X)
    assert kp.shape == kv.shape == (15, d, d)
    assert ff is None
    qv = params.get("velocity_cost", 0.0) * np.eye(d)
    for i in range(15):
        kp_ref, kv_ref = _scipy_row_gains(
            cov[i], params["control_cost"], params.get("state_cost", 1.0), qv
        )
        _assert_gains_close(kp[i], kp_ref)
        _assert_gains_close(kv[i], kv_ref)


@pytest.mark.parametrize("velocity", [0.0, 0.3, "matrix"])
def test_matrix_costs_match_scipy(velocity):
    """Matrix R (closed form when qv = 0) and velocity costs without a closed
    form (one ARE per row)."""
    rng = np.random.default_rng(7)
    d = 3
    X, _, cov = _random_rows(rng, 6, d)
    e = rng.normal(size=(d, d))
    r = 0.05 * (e @ e.T + np.eye(d))
    qv = np.diag([0.5, 1.0, 2.0]) if velocity == "matrix" else velocity
    est = LQRImpedance(control_cost=r, velocity_cost=qv).fit(X)
    kp, kv, _ = est.gains(X)
    q_vel = qv if velocity == "matrix" else velocity * np.eye(d)
    for i in range(6):
        kp_ref, kv_ref = _scipy_row_gains(cov[i], r, 1.0, q_vel)
        _assert_gains_close(kp[i], kp_ref, 1e-9)
        _assert_gains_close(kv[i], kv_ref, 1e-9)
    # the one-row lane gives the same answer
    kp1, kv1, _ = est.gains(X[2:3])
    _assert_gains_close(kp1[0], kp[2], 1e-12)
    _assert_gains_close(kv1[0], kv[2], 1e-12)


@pytest.mark.parametrize("d", [1, 2, 3, 4])
def test_one_row_lane_equals_batch(d):
    rng = np.random.default_rng(10 + d)
    X, _, _ = _random_rows(rng, 8, d)
    est = LQRImpedance(control_cost=0.02, velocity_cost=0.1).fit(X)
    kp, kv, _ = est.gains(X)
    for i in range(8):
        kp1, kv1, _ = est.gains(X[i : i + 1])
        _assert_gains_close(kp1[0], kp[i], 1e-13)
        _assert_gains_close(kv1[0], kv[i], 1e-13)
    # lists take the validate_data lane and agree too
    kp_list, _, _ = est.gains(X[:1].tolist())
    _assert_gains_close(kp_list[0], kp[0], 1e-13)


@pytest.mark.parametrize("d", [2, 3])
def test_one_row_lane_tolerates_rounding_asymmetry(d):
    """A block that is symmetric only to rounding (1e-12 relative, under the
    1e-8 tolerance) skips the bitwise fast path and gives the gains of its lower
    triangle, as the batch does; feedforward rows are zeros of shape (1, D)."""
    rng = np.random.default_rng(40 + d)
    X, _, _ = _random_rows(rng, 3, d)
    est = LQRImpedance(control_cost=0.05, feedforward=True).fit(X)
    row = X[1:2].copy()
    cov = row[0, d:].reshape(d, d)
    cov[0, -1] *= 1.0 + 1e-12
    assert cov.tobytes() != cov.T.tobytes()
    kp1, kv1, ff1 = est.gains(row)
    kp, kv, _ = est.gains(np.vstack([row, X[:1]]))
    _assert_gains_close(kp1[0], kp[0], 1e-13)
    _assert_gains_close(kv1[0], kv[0], 1e-13)
    assert ff1.shape == (1, d) and not ff1.any()
    cov[0, -1] *= 1.0 + 1e-6
    with pytest.raises(ValueError, match="row 0: the covariance block is not sym"):
        est.gains(row)


@pytest.mark.parametrize("scale", [1e-150, 1.0, 1e150])
@pytest.mark.parametrize("kappa", [1.0, 1e3, 1e6, 1e12])
def test_planar_lane_matches_the_eigensolver(scale, kappa):
    """D = 2 with a scalar control cost takes the 2 x 2 closed form (no
    eigensolver) in both lanes; it agrees with eq. 5.2.10 evaluated through
    ``numpy.linalg.eigh`` (on the unscaled matrix, then the scaling law) to a
    few eps times the condition number, and refuses the blocks the eigensolver
    refuses."""
    rot = np.array([[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]])
    unit = rot @ np.diag([1.0, 1.0 / kappa]) @ rot.T
    unit = np.triu(unit) + np.triu(unit, 1).T  # exactly symmetric
    cov = unit * scale
    row = np.r_[0.0, 0.0, cov.ravel()][None]
    est = LQRImpedance(control_cost=0.01, velocity_cost=0.5).fit(row)
    lam, vec = np.linalg.eigh(unit)
    kp_eig = np.sqrt(1.0 / (0.01 * lam * scale))
    kp_ref = (vec * kp_eig) @ vec.T
    kv_ref = (vec * np.sqrt(2.0 * kp_eig + 0.5 / 0.01)) @ vec.T
    kp1, kv1, _ = est.gains(row)
    kp, kv, _ = est.gains(np.vstack([row, row]))
    for got_kp, got_kv in ((kp1[0], kv1[0]), (kp[0], kv[0])):
        assert np.isfinite(got_kp).all() and np.isfinite(got_kv).all()
        _assert_gains_close(got_kp, kp_ref, 20 * np.finfo(float).eps * kappa)
        _assert_gains_close(got_kv, kv_ref, 20 * np.finfo(float).eps * kappa)
    _assert_gains_close(kp1[0], kp[0], 4 * np.finfo(float).eps)
    singular = np.r_[0.0, 0.0, (scale * np.ones((2, 2))).ravel()][None]
    for X in (singular, np.vstack([row, singular])):
        with pytest.raises(ValueError, match="row .: .*not symmetric positive defin"):
            est.gains(X)


def test_scalar_rows_have_ideal_damping():
    """D = 1: kp = sqrt(state_cost / (r var)), kv = sqrt(2 kp) (report 5.2)."""
    var = np.array([0.25, 0.01, 4.0])
    X = np.column_stack([np.zeros(3), var])
    kp, kv, _ = LQRImpedance(control_cost=0.01, state_cost=2.0).fit(X).gains(X)
    np.testing.assert_allclose(kp[:, 0, 0], np.sqrt(2.0 / (0.01 * var)), rtol=1e-14)
    np.testing.assert_allclose(kv[:, 0, 0], np.sqrt(2 * kp[:, 0, 0]), rtol=1e-14)


def test_stiffer_where_demonstrations_agree():
    """Minimal intervention: stiffness is largest along the direction of least
    variance, and the eigenvectors of Kp are those of the covariance."""
    rot = np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])
    cov = rot @ np.diag([1.0, 0.01]) @ rot.T
    X = np.r_[0.0, 0.0, cov.ravel()][None]
    kp = LQRImpedance(control_cost=1.0).fit(X).gains(X).stiffness[0]
    eigval, eigvec = np.linalg.eigh(kp)
    np.testing.assert_allclose(eigval, [1.0, 10.0], rtol=1e-12)  # sqrt(1/var)
    np.testing.assert_allclose(np.abs(eigvec[:, 1] @ rot[:, 1]), 1.0, rtol=1e-12)


# ------------------------------------------------------------- output layout


def test_transform_layout_and_feature_names():
    rng = np.random.default_rng(3)
    d = 2
    X, _, _ = _random_rows(rng, 5, d)
    est = LQRImpedance(horizon="finite", feedforward=True, dt=0.05).fit(X)
    out = est.transform(X)
    kp, kv, ff = est.gains(X)
    assert out.shape == (5, 2 * d * d + d)
    np.testing.assert_array_equal(out[:, : d * d].reshape(5, d, d), kp)
    np.testing.assert_array_equal(out[:, d * d : 2 * d * d].reshape(5, d, d), kv)
    np.testing.assert_array_equal(out[:, 2 * d * d :], ff)
    names = est.get_feature_names_out()
    assert list(names) == [
        "stiffness_x0_x0",
        "stiffness_x0_x1",
        "stiffness_x1_x0",
        "stiffness_x1_x1",
        "damping_x0_x0",
        "damping_x0_x1",
        "damping_x1_x0",
        "damping_x1_x1",
        "feedforward_x0",
        "feedforward_x1",
    ]
    gmr_names = ["px", "py", "cov_px_px", "cov_px_py", "cov_py_px", "cov_py_py"]
    assert est.get_feature_names_out(gmr_names)[1] == "stiffness_px_py"
    with pytest.raises(ValueError, match="input_features must have 6 names"):
        est.get_feature_names_out(["a"])


def test_set_output_pandas():
    pd = pytest.importorskip("pandas")
    rng = np.random.default_rng(4)
    X, _, _ = _random_rows(rng, 4, 2)
    cols = ["px", "py", "cov_px_px", "cov_px_py", "cov_py_px", "cov_py_py"]
    frame = pd.DataFrame(X, columns=cols)
    est = LQRImpedance().set_output(transform="pandas").fit(frame)
    out = est.transform(frame)
    assert isinstance(out, pd.DataFrame)
    assert list(out.columns)[:2] == ["stiffness_px_px", "stiffness_px_py"]
    np.testing.assert_array_equal(out.to_numpy(), LQRImpedance().fit(X).transform(X))


@pytest.mark.parametrize("feedforward", [False, True])
def test_one_row_transform_layout_and_global_pandas_output(feedforward):
    """The one-row transform (a view of the gain stack) is [vec Kp, vec Kv, F];
    with scikit-learn's global ``transform_output="pandas"`` it is a DataFrame
    (the lean dispatcher steps aside)."""
    pd = pytest.importorskip("pandas")
    from sklearn import config_context

    rng = np.random.default_rng(5)
    d = 3
    X, _, _ = _random_rows(rng, 3, d)
    est = LQRImpedance(control_cost=0.1, feedforward=feedforward).fit(X)
    row = X[1:2].copy()
    out = est.transform(row)
    kp, kv, ff = est.gains(row)
    width = 2 * d * d + (d if feedforward else 0)
    assert out.shape == (1, width)
    np.testing.assert_array_equal(out[0, : d * d], kp.ravel())
    np.testing.assert_array_equal(out[0, d * d : 2 * d * d], kv.ravel())
    if feedforward:
        np.testing.assert_array_equal(out[0, 2 * d * d :], ff.ravel())
    with config_context(transform_output="pandas"):
        frame = est.transform(row)
    assert isinstance(frame, pd.DataFrame)
    assert list(frame.columns) == list(est.get_feature_names_out())
    np.testing.assert_array_equal(frame.to_numpy(), out)


# ------------------------------------------------------------- finite horizon


def test_finite_horizon_equals_recursion_on_independent_costs():
    rng = np.random.default_rng(5)
    d, n, dt = 2, 30, 0.02
    X, mean, cov = _random_rows(rng, n, d)
    est = LQRImpedance(
        horizon="finite",
        dt=dt,
        control_cost=0.01,
        state_cost=2.0,
        velocity_cost=0.5,
        terminal_cost=3.0,
        feedforward=True,
    ).fit(X)
    kp, kv, ff = est.gains(X)
    a, b = double_integrator(d)
    q = np.array(
        [linalg.block_diag(2.0 * np.linalg.inv(c), 0.5 * np.eye(d)) for c in cov]
    )
    ref = np.hstack([mean, np.zeros_like(mean)])
    sol = solve_finite_horizon_lqr(
        a, b, q, 0.01, dt=dt, reference=ref, terminal_cost=3.0 * q[-1]
    )
    _assert_gains_close(kp, sol.gains[:, :, :d], 1e-10)
    _assert_gains_close(kv, sol.gains[:, :, d:], 1e-10)
    _assert_gains_close(ff, sol.feedforward, 1e-10)


def test_finite_horizon_approaches_infinite_far_from_the_end():
    """Constant covariance, 4 s horizon: early gains equal the ARE's to O(dt),
    the last gains vanish (zero terminal cost)."""
    rng = np.random.default_rng(6)
    d, dt = 3, 1e-3
    row, _, _ = _random_rows(rng, 1, d, scale=0.05)
    X = np.repeat(row, 4000, axis=0)
    fin = LQRImpedance(horizon="finite", dt=dt, control_cost=0.01).fit(X).gains(X)
    inf = LQRImpedance(control_cost=0.01).fit(X).gains(X[:1])
    rel = (
        np.abs(fin.stiffness[0] - inf.stiffness[0]).max()
        / np.abs(inf.stiffness[0]).max()
    )
    assert rel < 0.02
    assert (
        np.abs(fin.damping[0] - inf.damping[0]).max()
        < 0.02 * np.abs(inf.damping[0]).max()
    )
    np.testing.assert_array_equal(fin.stiffness[-1], 0.0)
    # stationary far from the end: 2 s before the end the gains no longer move
    drift = np.abs(fin.stiffness[len(X) // 2] - fin.stiffness[0]).max()
    assert drift < 1e-4 * np.abs(fin.stiffness[0]).max()


def test_infinite_feedforward_columns_are_zero():
    rng = np.random.default_rng(8)
    X, _, _ = _random_rows(rng, 5, 2)
    out = LQRImpedance(feedforward=True).fit(X).transform(X)
    assert out.shape == (5, 10)
    np.testing.assert_array_equal(out[:, 8:], 0.0)


# ------------------------------------------------------------- bad input


def _rows_1d():
    return np.array([[0.0, 1.0], [1.0, 0.5]])


@pytest.mark.parametrize("width", [1, 3, 4, 5, 7, 13])
def test_wrong_width_refused(width):
    with pytest.raises(ValueError, match="D \\+ D\\*\\*2 columns"):
        LQRImpedance().fit(np.ones((3, width)))


def test_width_must_match_fit():
    est = LQRImpedance().fit(_rows_1d())
    with pytest.raises(ValueError, match="features"):
        est.transform(np.ones((2, 6)))


def test_unfitted():
    with pytest.raises(NotFittedError):
        LQRImpedance().transform(_rows_1d())


@pytest.mark.parametrize("n_rows", [1, 3])
@pytest.mark.parametrize(
    ("cov", "match"),
    [
        (np.array([[1.0, 0.0], [0.0, -1.0]]), "row 1: the covariance block is not sym"),
        (np.array([[1.0, 2.0], [2.0, 1.0]]), "row 1: .*not symmetric positive def"),
        (np.zeros((2, 2)), "row 1: .*not symmetric positive definite"),
        (np.array([[1.0, 0.5], [0.0, 1.0]]), "row 1: the covariance block is not sym"),
    ],
)
@pytest.mark.parametrize("horizon", ["infinite", "finite"])
def test_bad_covariance_rows_refused(cov, match, n_rows, horizon):
    good = np.r_[0.0, 0.0, np.eye(2).ravel()]
    bad = np.r_[1.0, 1.0, cov.ravel()]
    X = np.vstack([good, bad, good])[:n_rows] if n_rows == 3 else bad[None]
    match = match.replace("row 1", "row 0") if n_rows == 1 else match
    est = LQRImpedance(horizon=horizon).fit(np.vstack([good, good]))
    with pytest.raises(ValueError, match=match):
        est.gains(X)


@pytest.mark.parametrize("horizon", ["infinite", "finite"])
def test_nan_refused(horizon):
    est = LQRImpedance(horizon=horizon).fit(_rows_1d())
    for X in (np.array([[0.0, np.nan]]), np.array([[np.inf, 1.0], [0, 1]])):
        with pytest.raises(ValueError, match="NaN|infinity"):
            est.gains(X)
        with pytest.raises(ValueError, match="NaN|infinity"):
            est.transform(X.tolist())


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"control_cost": 0.0}, "control_cost must be a finite positive"),
        ({"control_cost": -1.0}, "control_cost must be a finite positive"),
        ({"control_cost": np.array([[1.0, 0], [0, -1]])}, "control_cost must be sym"),
        ({"control_cost": np.eye(3)}, "control_cost must be a scalar or an array"),
        ({"state_cost": 0.0}, "state_cost must be a finite positive"),
        ({"velocity_cost": -0.1}, "velocity_cost must be a finite non-negative"),
        ({"velocity_cost": -np.eye(2)}, "velocity_cost must be symmetric positive"),
        ({"horizon": "long"}, "horizon must be one of"),
        ({"dt": 0.0}, "dt must be a finite positive"),
        ({"terminal_cost": -1.0}, "terminal_cost must be a finite non-negative"),
        ({"feedforward": "yes"}, "feedforward must be a bool"),
        ({"control_cost": np.nan}, "control_cost contains NaN"),
    ],
)
def test_bad_parameters_refused_at_fit(params, match):
    X = np.r_[0.0, 0.0, np.eye(2).ravel()][None]
    with pytest.raises(ValueError, match=match):
        LQRImpedance(**params).fit(X)


def test_degenerate_but_legal_covariance_gives_finite_gains():
    """Condition number 1e12: huge but finite stiffness, never NaN."""
    cov = np.diag([1.0, 1e-12])
    X = np.r_[0.0, 0.0, cov.ravel()][None]
    for horizon in ("infinite", "finite"):
        out = LQRImpedance(horizon=horizon).fit(X).transform(np.repeat(X, 3, 0))
        assert np.isfinite(out).all()
    kp = LQRImpedance().fit(X).gains(X).stiffness[0]
    np.testing.assert_allclose(np.diag(kp), [1.0, 1e6], rtol=1e-10)


# ------------------------------------------------------------- sklearn checks

# Every check below feeds random matrices 3, 4, 5 or 10 columns wide: not
# D + D**2, so ``fit`` refuses them (and random blocks would not be SPD
# covariances anyway). Their substance is re-checked on valid rows in
# test_checks_on_valid_rows below. The checks that fit valid widths or only
# inspect parameters, tags and cloning run and pass.
_WIDTH = (
    "random check data are not rows [mean, vec(cov)] of width D + D**2 with SPD "
    "covariance blocks; re-checked on valid rows in test_checks_on_valid_rows"
)
EXPECTED_FAILED = dict.fromkeys(
    [
        "check_dict_unchanged",
        "check_dont_overwrite_parameters",
        "check_dtype_object",
        "check_estimators_dtypes",
        "check_estimators_nan_inf",
        "check_estimators_pickle",
        "check_f_contiguous_array_estimator",
        "check_fit2d_1sample",
        "check_fit2d_predict1d",
        "check_fit_score_takes_y",
        "check_methods_sample_order_invariance",
        "check_methods_subset_invariance",
        "check_n_features_in_after_fitting",
        "check_pipeline_consistency",
        "check_positive_only_tag_during_fit",
        "check_transformer_data_not_an_array",
        "check_transformer_general",
        "check_transformer_preserve_dtypes",
    ],
    _WIDTH,
)


def _expected_failed(estimator):
    return EXPECTED_FAILED


@parametrize_with_checks(
    [LQRImpedance(), LQRImpedance(horizon="finite", feedforward=True)],
    expected_failed_checks=_expected_failed,
)
def test_sklearn_compatible(estimator, check):
    check(estimator)


@pytest.mark.parametrize("horizon", ["infinite", "finite"])
def test_checks_on_valid_rows(horizon):
    """The substance of the checks listed above, on valid [mean, vec(cov)] rows."""
    import pickle

    from sklearn.base import clone
    from sklearn.pipeline import make_pipeline

    rng = np.random.default_rng(11)
    X, _, _ = _random_rows(rng, 20, 2)
    est = LQRImpedance(horizon=horizon, feedforward=True)
    params = est.get_params()
    est.fit(X)
    assert est.get_params() == params  # parameters not overwritten
    public = {k for k in vars(est) if not k.startswith("_")}
    assert public - set(params) == {"n_features_in_", "n_dims_"}
    out = est.transform(X)
    assert out.dtype == np.float64 and np.isfinite(out).all()
    before = dict(vars(est))
    est.transform(X)
    assert vars(est).keys() == before.keys()  # transform leaves the dict as is
    # pickle, F-ordered, read-only, float32, list and y-taking variants agree
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(est)).transform(X), out)
    np.testing.assert_array_equal(est.transform(np.asfortranarray(X)), out)
    ro = X.copy()
    ro.flags.writeable = False
    np.testing.assert_array_equal(est.transform(ro), out)
    np.testing.assert_allclose(
        est.transform(X.astype(np.float32)).astype(float),
        clone(est).fit(X.astype(np.float32)).transform(X.astype(np.float32)),
    )
    np.testing.assert_array_equal(est.transform(X.tolist()), out)
    np.testing.assert_array_equal(clone(est).fit(X, np.zeros(20)).transform(X), out)
    np.testing.assert_array_equal(clone(est).fit_transform(X), out)
    np.testing.assert_array_equal(make_pipeline(clone(est)).fit(X).transform(X), out)
    with pytest.raises(ValueError, match="Expected 2D array"):
        est.transform(X[0])
    with pytest.raises(ValueError, match="features"):
        est.transform(X[:, :4])
    if horizon == "infinite":  # rows are independent problems
        perm = rng.permutation(20)
        np.testing.assert_array_equal(est.transform(X[perm]), out[perm])
        np.testing.assert_allclose(est.transform(X[5:9]), out[5:9], rtol=1e-14)
    else:  # rows are consecutive time steps: order matters by design
        assert not np.allclose(est.transform(X[::-1]), out[::-1])
