"""Tests of TPGMM: EM of eq. 6.0.1-6.0.4, the product of eq. 6.0.5-6.0.7, GMR."""

import copy
import warnings

import numpy as np
import pytest
from scipy.stats import multivariate_normal
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.estimator_checks import parametrize_with_checks

from skpbd.datasets import make_tp_demonstrations
from skpbd.frames import from_affine, project
from skpbd.mixture import GMM, TPGMM


@parametrize_with_checks(
    [TPGMM(), TPGMM(n_components=2, init_params="kmeans", reg_covar=1e-4)]
)
def test_sklearn_compatible(estimator, check):
    check(estimator)


@pytest.fixture(scope="module")
def task_data():
    data = make_tp_demonstrations(n_demos=6, n_steps=80, random_state=0)
    data.local = project(data.y, data.frames)
    return data


@pytest.fixture(scope="module")
def fitted(task_data):
    return TPGMM(n_components=4, random_state=0).fit(task_data.X, task_data.local)


# Non-orthogonal, non-isotropic maps used throughout.
A_SHEAR = np.array([[1.4, 0.7], [-0.3, 0.6]])
G = from_affine(np.array([[0.8, -1.1], [0.5, 1.6]]), np.array([2.0, -1.5]))


def _situation():
    return np.stack(
        [
            from_affine(A_SHEAR, np.array([-0.2, 0.3])),
            from_affine(np.array([[0.9, -0.5], [0.6, 1.2]]), np.array([2.4, 0.8])),
        ]
    )


# --------------------------------------------------------------- one frame
@pytest.mark.parametrize("init_params", ["time", "kmeans"])
def test_one_identity_frame_is_a_gmm(init_params):
    data = make_tp_demonstrations(n_demos=4, n_steps=60, random_state=1)
    X, y = data.X, data.y
    tp = TPGMM(n_components=3, init_params=init_params, random_state=0).fit(X, y)
    gmm = GMM(n_components=3, init_params=init_params, random_state=0).fit(X, y)
    assert tp.n_frames_ == 1 and tp.n_iter_ == gmm.n_iter_
    assert tp.means_.shape == (3, 1, 3) and tp.covariances_.shape == (3, 1, 3, 3)
    np.testing.assert_allclose(tp.weights_, gmm.weights_, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tp.means_[:, 0], gmm.means_, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tp.covariances_[:, 0], gmm.covariances_, atol=1e-12)
    assert tp.lower_bound_ == pytest.approx(gmm.lower_bound_, rel=1e-12)
    t = np.linspace(0, 1, 37)[:, None]
    m_gmm, c_gmm = gmm.predict(t, return_cov=True)
    for frames in (None, np.eye(3)[None], np.broadcast_to(np.eye(3), (37, 1, 3, 3))):
        m, c = tp.predict(t, frames, return_cov=True)
        np.testing.assert_allclose(m, m_gmm, rtol=0, atol=1e-10)
        np.testing.assert_allclose(c, c_gmm, rtol=1e-9, atol=1e-14)
    assert tp.score(X, y) == pytest.approx(gmm.score(X, y), rel=1e-12)
    assert tp.score(X) == pytest.approx(gmm.score(X), rel=1e-12)
    assert tp.bic(X, y) == pytest.approx(gmm.bic(X, y), rel=1e-12)
    np.testing.assert_allclose(tp.transform(t), gmm.transform(t), atol=1e-10)
    np.testing.assert_allclose(tp.predict_proba(t), gmm.predict_proba(t), atol=1e-10)
    # A 3-D y with one frame is the same model.
    tp3 = TPGMM(n_components=3, init_params=init_params, random_state=0)
    tp3.fit(X, y[:, None, :])
    np.testing.assert_allclose(tp3.means_, tp.means_, rtol=0, atol=1e-12)


def test_one_frame_1d_output_predicts_1d():
    rng = np.random.default_rng(0)
    X = rng.uniform(size=(100, 1))
    y = np.sin(3 * X[:, 0]) + 0.01 * rng.normal(size=100)
    tp = TPGMM(n_components=3).fit(X, y)
    gmm = GMM(n_components=3, init_params="time").fit(X, y)
    assert tp.predict(X).shape == (100,)
    np.testing.assert_allclose(tp.predict(X), gmm.predict(X), atol=1e-10)


# --------------------------------------------------------------- EM (6.0.x)
def _brute_force_em_step(Z_frames, resp, reg):
    """Eq. 6.0.2-6.0.4 for every frame, with an explicit loop (and reg_covar)."""
    n, k = resp.shape
    p = Z_frames.shape[1]
    nk = resp.sum(0)
    weights = nk / n
    means = np.einsum("nk,npd->kpd", resp, Z_frames) / nk[:, None, None]
    covs = np.empty(means.shape + (means.shape[-1],))
    for i in range(k):
        for j in range(p):
            diff = Z_frames[:, j] - means[i, j]
            covs[i, j] = (resp[:, i, None] * diff).T @ diff / nk[i]
            covs[i, j] += reg * np.eye(diff.shape[1])
    return weights, means, covs


def _brute_force_resp(Z_frames, weights, means, covs):
    """Eq. 6.0.1 with scipy densities."""
    n, p, _ = Z_frames.shape
    log_p = np.log(weights)[None, :].repeat(n, 0)
    for i in range(len(weights)):
        for j in range(p):
            log_p[:, i] += multivariate_normal(means[i, j], covs[i, j]).logpdf(
                Z_frames[:, j]
            )
    log_norm = np.logaddexp.reduce(log_p, axis=1)
    return np.exp(log_p - log_norm[:, None]), log_norm


def test_em_iteration_matches_brute_force(task_data):
    X, local = task_data.X, task_data.local
    n, k = len(X), 3
    Z_frames = np.concatenate([np.repeat(X[:, None], 2, axis=1), local], axis=2)
    # 'time' init: K equal groups along t.
    labels = (np.arange(n)[np.argsort(np.argsort(X[:, 0], kind="stable"))] * k) // n
    resp = np.eye(k)[labels]
    params = _brute_force_em_step(Z_frames, resp, 1e-6)
    for _ in range(2):
        resp, log_norm = _brute_force_resp(Z_frames, *params)
        params = _brute_force_em_step(Z_frames, resp, 1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        tp = TPGMM(n_components=k, max_iter=2, tol=0.0).fit(X, local)
    np.testing.assert_allclose(tp.weights_, params[0], rtol=1e-9)
    np.testing.assert_allclose(tp.means_, params[1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tp.covariances_, params[2], rtol=1e-8, atol=1e-12)
    assert tp.lower_bound_ == pytest.approx(log_norm.mean(), rel=1e-10)
    # score_samples is the log-normalizer of eq. 6.0.1 at the fitted parameters.
    _, log_norm = _brute_force_resp(Z_frames, *params)
    np.testing.assert_allclose(tp.score_samples(X, local), log_norm, rtol=1e-9)


def test_em_step_recentres_tight_components_far_from_the_data_centre():
    """Two clusters 1 apart with spread 1e-5 in frame 2: the one-pass moments
    about the data centre would lose ~6 digits of the covariances (0.25 - 0.25);
    the M-step recomputes them from centred differences, so they still match the
    brute-force EM step to 1e-9."""
    rng = np.random.default_rng(5)
    n, k = 200, 2
    t = np.linspace(0, 1, n)
    side = (t >= 0.5).astype(float)
    first = np.column_stack([np.sin(3 * t), np.cos(3 * t)]) + 0.01 * rng.normal(
        size=(n, 2)
    )
    second = np.column_stack([side, -side]) + 1e-5 * rng.normal(size=(n, 2))
    X, local = t[:, None], np.stack([first, second], axis=1)
    Z_frames = np.concatenate([np.repeat(X[:, None], 2, axis=1), local], axis=2)
    resp = np.eye(k)[(np.arange(n) * k) // n]  # the 'time' init
    params = _brute_force_em_step(Z_frames, resp, 1e-12)
    for _ in range(2):
        resp, _ = _brute_force_resp(Z_frames, *params)
        params = _brute_force_em_step(Z_frames, resp, 1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        tp = TPGMM(n_components=k, max_iter=2, tol=0.0, reg_covar=1e-12).fit(X, local)
    np.testing.assert_allclose(tp.means_, params[1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tp.covariances_, params[2], rtol=1e-9, atol=1e-20)


def test_score_without_y_integrates_the_outputs_out(fitted, task_data):
    X = task_data.X[:50]
    q = 1
    expected = np.log(fitted.weights_)[None].repeat(50, 0)
    for i in range(fitted.n_components):
        for j in range(2):
            expected[:, i] += multivariate_normal(
                fitted.means_[i, j, :q], fitted.covariances_[i, j, :q, :q]
            ).logpdf(X)
    expected = np.logaddexp.reduce(expected, axis=1)
    np.testing.assert_allclose(fitted.score_samples(X), expected, rtol=1e-10)


def test_bic_counts_tp_parameters(fitted, task_data):
    k, p, dj = 4, 2, 3
    n_params = (k - 1) + k * p * (dj + dj * (dj + 1) // 2)
    X, local = task_data.X, task_data.local
    n = len(X)
    expected = -2 * fitted.score(X, local) * n + n_params * np.log(n)
    assert fitted.bic(X, local) == pytest.approx(expected, rel=1e-12)
    assert fitted.aic(X, local) == pytest.approx(
        -2 * fitted.score(X, local) * n + 2 * n_params, rel=1e-12
    )


# ------------------------------------------------------------ product (6.0.5)
def test_product_equals_brute_force_density_product(fitted):
    """Each component of to_gmm is proportional to prod_j N(A_j mu + b_j, ...)."""
    frames = _situation()
    gmm = fitted.to_gmm(frames)
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(0, 1, 40), rng.normal(1.0, 1.0, (40, 2))])
    for i in range(fitted.n_components):
        log_factors = np.zeros(40)
        for j in range(2):
            a = np.eye(3)
            a[1:, 1:] = frames[j, :2, :2]
            b = np.r_[0.0, frames[j, :2, 2]]
            mean = a @ fitted.means_[i, j] + b
            cov = a @ fitted.covariances_[i, j] @ a.T
            log_factors += multivariate_normal(mean, cov).logpdf(points)
        log_product = multivariate_normal(gmm.means_[i], gmm.covariances_[i]).logpdf(
            points
        )
        gap = log_product - log_factors
        # Constant up to rounding, relative to the size of the log-densities.
        scale = 1.0 + np.abs(log_factors)
        assert (np.abs(gap - gap[0]) <= 1e-12 * (scale + scale[0])).all()
    np.testing.assert_array_equal(gmm.weights_, fitted.weights_)


def _brute_force_gmr(weights, means, covs, t):
    """GMR on time with an explicit loop over components (eq. 3.0.3-3.0.14)."""
    k = len(weights)
    log_h = np.array(
        [
            np.log(weights[i])
            + multivariate_normal(means[i, 0], covs[i, 0, 0]).logpdf(t)
            for i in range(k)
        ]
    ).reshape(k, -1)
    h = np.exp(log_h - np.logaddexp.reduce(log_h, axis=0))
    mus, conds = [], []
    for i in range(k):
        slope = np.linalg.solve(covs[i, :1, :1], covs[i, :1, 1:]).T  # (D, 1)
        mus.append(means[i, 1:] + (t[:, None] - means[i, 0]) @ slope.T)
        conds.append(covs[i, 1:, 1:] - slope @ covs[i, :1, 1:])
    mus = np.array(mus)
    mean = np.einsum("kn,knd->nd", h, mus)
    cov = np.einsum("kn,kde->nde", h, np.array(conds))
    for i in range(k):
        dev = mus[i] - mean
        cov += h[i][:, None, None] * dev[:, :, None] * dev[:, None, :]
    return mean, cov


def test_predict_is_product_then_gmr(fitted):
    frames = _situation()
    gmm = fitted.to_gmm(frames)
    t = np.linspace(-0.1, 1.1, 31)
    expected_mean, expected_cov = _brute_force_gmr(
        gmm.weights_, gmm.means_, gmm.covariances_, t
    )
    mean, cov = fitted.predict(t[:, None], frames, return_cov=True)
    np.testing.assert_allclose(mean, expected_mean, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cov, expected_cov, rtol=1e-8, atol=1e-14)
    m2, c2 = gmm.predict(t[:, None], return_cov=True)
    np.testing.assert_allclose(m2, mean, atol=1e-9)
    np.testing.assert_allclose(c2, cov, rtol=1e-8, atol=1e-14)


def test_per_query_frames(fitted, task_data):
    """Moving frames: each query uses its own situation."""
    t = np.linspace(0, 1, 9)[:, None]
    situations = task_data.task.sample_frames(9, random_state=3)
    mean, cov = fitted.predict(t, situations, return_cov=True)
    for n in range(9):
        m1, c1 = fitted.predict(t[n : n + 1], situations[n], return_cov=True)
        np.testing.assert_allclose(mean[n], m1[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cov[n], c1[0], rtol=1e-12, atol=1e-15)
    const = fitted.predict(t, np.broadcast_to(situations[0], (9, 2, 3, 3)))
    np.testing.assert_allclose(const, fitted.predict(t, situations[0]), atol=1e-12)
    proba = fitted.predict_proba(t, situations)
    assert proba.shape == (9, 4)
    np.testing.assert_allclose(proba.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        proba[4], fitted.predict_proba(t[4:5], situations[4])[0], atol=1e-12
    )


@pytest.mark.parametrize("per_query", [False, True])
def test_equivariance_under_global_affine_map(task_data, per_query):
    """Map every demonstration and frame by G: predictions move by G (1e-8)."""
    X, y, frames = task_data.X, task_data.y, task_data.frames
    ga, gb = G[:2, :2], G[:2, 2]
    tp = TPGMM(n_components=4, random_state=0).fit(X, project(y, frames))
    tp_g = TPGMM(n_components=4, random_state=0).fit(
        X, project(y @ ga.T + gb, G @ frames)
    )
    t = np.linspace(0, 1, 25)[:, None]
    test_frames = task_data.task.sample_frames(
        25 if per_query else None, random_state=11
    )
    mean, cov = tp.predict(t, test_frames, return_cov=True)
    mean_g, cov_g = tp_g.predict(t, G @ test_frames, return_cov=True)
    np.testing.assert_allclose(mean_g, mean @ ga.T + gb, rtol=0, atol=1e-8)
    np.testing.assert_allclose(cov_g, ga @ cov @ ga.T, rtol=0, atol=1e-8)


def test_tpgmm_beats_gmm_in_new_situations():
    """Held-out situations: TPGMM's mean error is below 0.6 x the global GMM's.

    Measured (seed 0): TPGMM ~0.16, GMM ~0.37 mean distance to the ground truth
    over 20 new situations; near the objects (first and last 10% of the
    movement) TPGMM is within 0.05 of the truth and the GMM is not.
    """
    data = make_tp_demonstrations(n_demos=10, n_steps=100, random_state=0)
    tp = TPGMM(n_components=5, random_state=0).fit(data.X, project(data.y, data.frames))
    gmm = GMM(n_components=5, init_params="time", random_state=0).fit(data.X, data.y)
    t = data.X[:100]
    ends = np.r_[0:10, 90:100]
    err_tp, err_gmm, ends_tp, ends_gmm = [], [], [], []
    for frames in data.task.sample_frames(20, random_state=123):
        truth = data.task.trajectory(t[:, 0], frames)
        d_tp = np.linalg.norm(tp.predict(t, frames) - truth, axis=1)
        d_gmm = np.linalg.norm(gmm.predict(t) - truth, axis=1)
        err_tp.append(d_tp.mean())
        err_gmm.append(d_gmm.mean())
        ends_tp.append(d_tp[ends].mean())
        ends_gmm.append(d_gmm[ends].mean())
    assert np.mean(err_tp) < 0.6 * np.mean(err_gmm)
    assert np.mean(ends_tp) < 0.05 < np.mean(ends_gmm)


# ------------------------------------------------------------ API surface
def test_to_gmm_is_a_fitted_gmm(fitted):
    frames = _situation()
    gmm = fitted.to_gmm(frames)
    assert isinstance(gmm, GMM)
    assert gmm.means_.shape == (4, 3) and gmm.covariances_.shape == (4, 3, 3)
    t = np.linspace(0, 1, 5)[:, None]
    np.testing.assert_allclose(gmm.predict(t), fitted.predict(t, frames), atol=1e-10)
    np.testing.assert_allclose(
        np.linalg.inv(gmm.covariances_), gmm.precisions_, rtol=1e-8, atol=1e-8
    )
    cond = fitted.condition(np.array([[0.5]]), ["x0"], frames=frames)
    np.testing.assert_allclose(cond.mean, fitted.predict([[0.5]], frames), atol=1e-10)
    Z, labels = fitted.sample(20, frames=frames)
    assert Z.shape == (20, 3) and labels.shape == (20,)
    with pytest.raises(ValueError, match="one situation"):
        fitted.to_gmm(np.broadcast_to(frames, (3, 2, 3, 3)))


def test_transform_and_feature_names(fitted):
    frames = _situation()
    t = np.linspace(0, 1, 7)[:, None]
    out = fitted.transform(t, frames)
    mean, cov = fitted.predict(t, frames, return_cov=True)
    np.testing.assert_array_equal(out, np.hstack([mean, cov.reshape(7, 4)]))
    names = fitted.get_feature_names_out()
    assert list(names) == [
        "y0",
        "y1",
        "cov_y0_y0",
        "cov_y0_y1",
        "cov_y1_y0",
        "cov_y1_y1",
    ]


def test_one_query_lane_matches_the_batch(fitted, task_data):
    """The online lane (one row) and the batched path give the same rows."""
    t = np.linspace(0, 1, 6)[:, None]
    moving = task_data.task.sample_frames(6, random_state=8)
    for frames in (_situation(), moving):
        rows = fitted.transform(t, frames)
        for n in range(6):
            one = frames if frames.ndim == 3 else frames[n : n + 1]
            row = fitted.transform(t[n : n + 1], one)
            assert row.shape == (1, 6) and row.flags.c_contiguous
            np.testing.assert_allclose(row[0], rows[n], rtol=1e-12, atol=1e-15)
            mean, cov = fitted.predict(t[n : n + 1], one, return_cov=True)
            np.testing.assert_array_equal(mean[0], row[0, :2])
            np.testing.assert_array_equal(cov[0], row[0, 2:].reshape(2, 2))
            np.testing.assert_array_equal(cov[0], cov[0].T)  # exactly symmetric


def test_defensive_errors_of_both_lanes(fitted):
    """What cannot be computed is refused by both lanes, never NaN: frames that
    scale the covariances beyond the float range (the frames check itself takes
    scales up to ~1e153, so the model's covariances are scaled in a copy), and
    a model whose weights are not finite. Prediction reads the state derived
    after fit (``_after_fit``), so the copies are refreshed with it."""
    t = np.linspace(0, 1, 3)[:, None]
    for n in (1, 3):
        for scale in (1e150, 1e-150):
            big = copy.deepcopy(fitted)
            big._set_covariances(fitted.covariances_ * scale**0.08)
            big._after_fit()
            frames = _situation()
            frames[:, :2, :2] *= scale
            with pytest.raises(ValueError, match="frames: the transformed frame"):
                big.transform(t[:n], frames)
        broken = copy.deepcopy(fitted)
        broken.weights_ = np.full_like(broken.weights_, np.nan)
        with np.errstate(invalid="ignore"):
            broken._after_fit()
        with (
            np.errstate(invalid="ignore"),
            # Raised by TPGMM's check of the result or by the GMR kernel itself.
            pytest.raises(ValueError, match="not finite|overflows"),
        ):
            broken.predict(t[:n], _situation(), return_cov=True)


def test_engine_features(task_data, capsys):
    X, local = task_data.X, task_data.local
    TPGMM(n_components=3, verbose=2, verbose_interval=1).fit(X, local)
    assert "Iteration 1" in capsys.readouterr().out
    best = TPGMM(n_components=3, init_params="random", n_init=3, random_state=0)
    best.fit(X, local)
    single = [
        TPGMM(n_components=3, init_params="random", random_state=s).fit(X, local)
        for s in range(3)
    ]
    assert best.lower_bound_ >= min(m.lower_bound_ for m in single)
    floored = TPGMM(n_components=3, eigenvalue_floor=1e-2).fit(X, local)
    assert np.linalg.eigvalsh(floored.covariances_).min() >= 1e-2 - 1e-12
    # weights_init enters the first E-step: one iteration differs from the default.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        w = np.array([0.05, 0.05, 0.9])
        a = TPGMM(n_components=3, weights_init=w, max_iter=1).fit(X, local)
        b = TPGMM(n_components=3, max_iter=1).fit(X, local)
    assert np.abs(a.weights_ - b.weights_).max() > 1e-3
    with pytest.raises(ValueError, match="weights_init"):
        TPGMM(n_components=3, weights_init=[0.5, 0.5, 0.5]).fit(X, local)


# ------------------------------------------------------------ bad input
def test_bad_frames_are_refused(fitted):
    t = np.linspace(0, 1, 5)[:, None]
    good = _situation()
    with pytest.raises(ValueError, match="frames is required: .* 2 frames"):
        fitted.predict(t)
    with pytest.raises(ValueError, match="1 frames .* but 2 were expected"):
        fitted.predict(t, good[:1])
    with pytest.raises(ValueError, match="D=3, but the data have D=2"):
        fitted.predict(t, np.broadcast_to(np.eye(4), (2, 4, 4)))
    with pytest.raises(ValueError, match="frames for 4 samples but 5"):
        fitted.predict(t, np.broadcast_to(good, (4, 2, 3, 3)))
    with pytest.raises(ValueError, match=r"must have shape \(N, P, D\+1, D\+1\)"):
        fitted.predict(t, good[0])
    per_query = np.array(np.broadcast_to(good, (5, 2, 3, 3)))
    per_query[3, 1, :2, :2] = [[1.0, 2.0], [0.5, 1.0]]
    with pytest.raises(ValueError, match="sample 3, frame 1 .*singular"):
        fitted.predict(t, per_query)
    per_query[3, 1, :2, :2] = np.nan
    with pytest.raises(ValueError, match="sample 3, frame 1 contains NaN"):
        fitted.transform(t, per_query)
    bad = good.copy()
    bad[0, :2, :2] = 0.0
    with pytest.raises(ValueError, match=r"frame 0 \(shared by all samples\)"):
        fitted.to_gmm(bad)


def test_bad_observations_are_refused(fitted, task_data):
    X, local = task_data.X, task_data.local
    with pytest.raises(ValueError, match=r"y must hold the local observations"):
        TPGMM().fit(X, local[..., None])
    with pytest.raises(ValueError, match=r"y must have shape \(480, 2, 2\)"):
        fitted.score(X, local[:, :1])
    with pytest.raises(ValueError, match=r"y must have shape"):
        fitted.score(X, task_data.y)
    bad = local.copy()
    bad[7, 1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        TPGMM().fit(X, bad)
    bad_x = X.copy()
    bad_x[3, 0] = np.inf
    with pytest.raises(ValueError, match="X contains NaN or infinity"):
        TPGMM().fit(bad_x, local)
    with pytest.raises(ValueError, match="y has 480 samples .* X has 479"):
        TPGMM().fit(X[:-1], local)
    with pytest.raises(ValueError, match="0 feature"):
        TPGMM().fit(X[:, :0], local)
    with pytest.raises(ValueError, match="eigenvalue_floor"):
        TPGMM(eigenvalue_floor=-1.0).fit(X, local)


def test_fit_inputs_follow_scikit_learn_validation(task_data):
    """The plain-array lane of fit sets what validate_data sets: the feature count,
    and no stale feature names after a DataFrame fit."""
    pd = pytest.importorskip("pandas")
    X, local = task_data.X, task_data.local
    tp = TPGMM(n_components=2, max_iter=5, tol=1e-2).fit(
        pd.DataFrame(X, columns=["time"]), local
    )
    assert list(tp.feature_names_in_) == ["time"] and tp.n_features_in_ == 1
    tp.fit(X, local)
    assert not hasattr(tp, "feature_names_in_") and tp.n_features_in_ == 1
    as_list = TPGMM(n_components=2, max_iter=5, tol=1e-2).fit(X.tolist(), local)
    np.testing.assert_array_equal(as_list.means_, tp.means_)


def test_density_only_model():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(60, 2))
    tp = TPGMM(n_components=2, init_params="kmeans", random_state=0).fit(X)
    gmm = GMM(n_components=2, init_params="kmeans", random_state=0).fit(X)
    np.testing.assert_allclose(tp.score_samples(X), gmm.score_samples(X), rtol=1e-12)
    with pytest.raises(ValueError, match="no y to predict"):
        tp.predict(X)


def test_pipeline_routes_frames_to_lqr(task_data):
    """TPGMM -> LQRImpedance in a Pipeline, frames routed as metadata."""
    from sklearn import config_context
    from sklearn.pipeline import make_pipeline

    from skpbd.control import LQRImpedance

    X, local, frames = task_data.X, task_data.local, task_data.frames
    t = np.linspace(0, 1, 11)[:, None]
    new = _situation()
    with config_context(enable_metadata_routing=True):
        pipe = make_pipeline(
            TPGMM(n_components=3, random_state=0).set_transform_request(frames=True),
            LQRImpedance(control_cost=1e-2),
        )
        pipe.fit(X, local, frames=frames)
        out = pipe.transform(t, frames=new)
    tp = TPGMM(n_components=3, random_state=0).fit(X, local)
    lqr = LQRImpedance(control_cost=1e-2).fit(tp.transform(X, frames))
    np.testing.assert_allclose(out, lqr.transform(tp.transform(t, new)), atol=1e-12)
    np.testing.assert_allclose(
        tp.fit_transform(X, local, frames=frames), tp.transform(X, frames), atol=0
    )


def test_warm_start_continues(task_data):
    X, local = task_data.X, task_data.local
    with pytest.warns(ConvergenceWarning):
        warm = TPGMM(n_components=3, max_iter=2, warm_start=True).fit(X, local)
    first = warm.lower_bound_
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        warm.fit(X, local)
    assert warm.lower_bound_ >= first - 1e-12


def test_warm_start_needs_the_same_shapes(task_data):
    X, local = task_data.X, task_data.local
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        tp = TPGMM(n_components=2, warm_start=True, max_iter=2).fit(X, local)
    with pytest.raises(ValueError, match="warm_start=True resumes"):
        tp.fit(X, local[:, :1])


def test_end_to_end_pipeline(tmp_path, capsys):
    """Report §7 on a small task: DTW -> TPGMM -> LQR beats a plain GMM.

    Measured: median reproduction error over 10 new situations 0.17 (TPGMM,
    K=6 by BIC) against 0.33 (GMM on global coordinates); asserted: below 0.7x.
    """
    from skpbd._tp_demo import main, run, save_figure

    result = run(n_demos=8, n_steps=100, components=range(4, 7), n_situations=10)
    tp = np.median([r.error for r in result.tp])
    plain = np.median([r.error for r in result.plain])
    assert tp < 0.7 * plain
    assert result.tpgmm.n_components == result.components[np.argmin(result.bic)]
    path = tmp_path / "demo.png"
    save_figure(result, path)
    assert path.stat().st_size > 0
    assert main(["--out", str(tmp_path / "main.png")]) == 0
    out = capsys.readouterr().out
    assert "TPGMM     reproduction" in out and "plain GMM reproduction" in out
    assert (tmp_path / "main.png").stat().st_size > 0


def test_per_row_frames_that_are_all_the_same_are_one_situation():
    # Frames recorded with every sample of one demonstration are one situation:
    # the answer is exactly that of the shared frames.
    data = make_tp_demonstrations(n_demos=4, n_steps=60, random_state=0)
    tp = TPGMM(3, random_state=0).fit(data.X, project(data.y, data.frames))
    shared = data.frames[0]
    rows = np.broadcast_to(shared, (60,) + shared.shape).copy()
    mean_rows, cov_rows = tp.predict(data.X[:60], rows, return_cov=True)
    mean, cov = tp.predict(data.X[:60], shared, return_cov=True)
    np.testing.assert_array_equal(mean_rows, mean)
    np.testing.assert_array_equal(cov_rows, cov)
    # One row that differs: per-query frames, equal to each row's own situation.
    rows[7, 0, 1, 0] += 0.5
    moved = tp.predict(data.X[:60], rows)
    scale = np.abs(mean).max()
    np.testing.assert_allclose(
        np.delete(moved, 7, axis=0), np.delete(mean, 7, axis=0), atol=1e-12 * scale
    )
    alone = tp.predict(data.X[7:8], rows[7])
    np.testing.assert_allclose(moved[7], alone[0], atol=1e-12 * scale)
