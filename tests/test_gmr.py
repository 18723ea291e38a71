"""GMR (report §3) against analytic conditioning, brute force and least squares."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from skpbd import _gmr
from skpbd.mixture import GMM


def brute_force_gmr(weights, means, covs, in_idx, out_idx, x):
    """Eq. 3.0.5, 3.0.3, 3.0.4, 3.0.8 and 3.0.14 for one query, as printed."""
    k = len(weights)
    ii, oo = np.ix_(in_idx, in_idx), np.ix_(out_idx, out_idx)
    oi = np.ix_(out_idx, in_idx)
    h = np.array(
        [
            weights[i] * multivariate_normal(means[i, in_idx], covs[i][ii]).pdf(x)
            for i in range(k)
        ]
    )
    h /= h.sum()
    mus = [
        means[i, out_idx]
        + covs[i][oi] @ np.linalg.solve(covs[i][ii], x - means[i, in_idx])
        for i in range(k)
    ]
    sig = [
        covs[i][oo] - covs[i][oi] @ np.linalg.solve(covs[i][ii], covs[i][oi].T)
        for i in range(k)
    ]
    mean = sum(h[i] * mus[i] for i in range(k))
    cov = sum(h[i] * (sig[i] + np.outer(mus[i], mus[i])) for i in range(k))
    return mean, cov - np.outer(mean, mean), h


@pytest.fixture(scope="module")
def trajectory_model():
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 1, 1500)
    y = np.c_[np.sin(6 * t), np.cos(4 * t), t**2] + 0.05 * rng.normal(size=(1500, 3))
    return GMM(n_components=6, init_params="time", random_state=0).fit(t[:, None], y)


def test_one_component_equals_analytic_conditioning():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 4))
    cov = a @ a.T + np.eye(4)
    mean = rng.normal(size=4)
    data = rng.multivariate_normal(mean, cov, size=400)
    gmm = GMM(1, random_state=0).fit(data[:, :2], data[:, 2:])
    m, s = gmm.means_[0], gmm.covariances_[0]
    x = rng.normal(size=(5, 2))
    # Analytic conditioning through the joint precision (independent of eq. 3.0.3).
    lam = np.linalg.inv(s)
    want_cov = np.linalg.inv(lam[2:, 2:])
    want_mean = m[2:] - (want_cov @ lam[2:, :2] @ (x - m[:2]).T).T
    got_mean, got_cov = gmm.predict(x, return_cov=True)
    np.testing.assert_allclose(got_mean, want_mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(
        got_cov, np.broadcast_to(want_cov, (5, 2, 2)), rtol=1e-10
    )


def test_k_components_equal_brute_force(trajectory_model):
    gmm = trajectory_model
    queries = np.array([[-0.2], [0.0], [0.31], [0.5], [0.77], [1.0], [1.3]])
    mean, cov = gmm.predict(queries, return_cov=True)
    proba = gmm.predict_proba(queries)
    for n, x in enumerate(queries):
        bm, bc, bh = brute_force_gmr(
            gmm.weights_, gmm.means_, gmm.covariances_, [0], [1, 2, 3], x
        )
        np.testing.assert_allclose(mean[n], bm, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(cov[n], bc, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(proba[n], bh, rtol=1e-10, atol=1e-14)


def test_one_component_linear_data_is_least_squares():
    # Report §3.1: with one Gaussian, GMR is the least-squares line and the
    # conditional covariance is the residual covariance (eq. 3.1.17-3.1.25).
    rng = np.random.default_rng(2)
    x = rng.normal(size=(300, 2))
    y = x @ np.array([[1.5, -0.5], [0.3, 2.0]]) + np.array([0.7, -1.0])
    y += 0.1 * rng.normal(size=y.shape)
    gmm = GMM(1, reg_covar=0.0).fit(x, y)
    design = np.c_[x, np.ones(len(x))]
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    x_new = rng.normal(size=(20, 2))
    mean, cov = gmm.predict(x_new, return_cov=True)
    np.testing.assert_allclose(
        mean, np.c_[x_new, np.ones(20)] @ coef, rtol=1e-9, atol=1e-10
    )
    resid = y - design @ coef
    np.testing.assert_allclose(cov[0], resid.T @ resid / len(x), rtol=1e-8)


def test_far_queries_are_finite(trajectory_model):
    queries = np.array([[1e6], [-1e6], [1e12]])
    mean, cov = trajectory_model.predict(queries, return_cov=True)
    assert np.isfinite(mean).all() and np.isfinite(cov).all()
    # Far away, the nearest component takes all the weight.
    proba = trajectory_model.predict_proba(queries)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=1e-12)
    assert np.isfinite(trajectory_model.predict(queries[:1], return_cov=True)[1]).all()


def test_one_row_fast_lane_equals_batch(trajectory_model):
    queries = np.linspace(-0.5, 1.5, 41)[:, None]
    mean, cov = trajectory_model.predict(queries, return_cov=True)
    for n in range(len(queries)):
        m1, c1 = trajectory_model.predict(queries[n : n + 1], return_cov=True)
        np.testing.assert_allclose(m1[0], mean[n], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(c1[0], cov[n], rtol=1e-10, atol=1e-14)


def test_fast_lane_still_refuses_bad_rows(trajectory_model):
    with pytest.raises(ValueError, match="NaN"):
        trajectory_model.predict(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="features"):
        trajectory_model.predict(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="2D"):
        trajectory_model.predict(np.zeros(1))


def test_conditional_mixture_and_condition_on_any_split():
    rng = np.random.default_rng(3)
    data = np.r_[rng.normal(size=(200, 3)), rng.normal(size=(200, 3)) + 4]
    gmm = GMM(2, random_state=0).fit(data)
    x_in = np.array([[0.0, 0.5], [4.0, 3.5], [2.0, 2.0]])
    res = gmm.condition(x_in, in_features=[2, 0], out_features=[1])
    for n in range(3):
        bm, bc, bh = brute_force_gmr(
            gmm.weights_, gmm.means_, gmm.covariances_, [2, 0], [1], x_in[n]
        )
        np.testing.assert_allclose(res.mean[n], bm, rtol=1e-10)
        np.testing.assert_allclose(res.covariance[n], bc, rtol=1e-8)
        np.testing.assert_allclose(res.weights[n], bh, rtol=1e-9, atol=1e-15)
    # The mixture's moments are those of its components (eq. 3.0.8).
    np.testing.assert_allclose(
        np.einsum("nk,nko->no", res.weights, res.means), res.mean, rtol=1e-12
    )
    # Names work too: x0, x1, x2 for a density fitted on X alone.
    by_name = gmm.condition(x_in, in_features=["x2", "x0"], out_features=["x1"])
    np.testing.assert_allclose(by_name.mean, res.mean)
    with pytest.raises(ValueError, match="disjoint"):
        gmm.condition(x_in, [0, 1], [1])
    with pytest.raises(ValueError, match="X_in"):
        gmm.condition(x_in[:, :1], [2, 0])


def test_per_query_terms_match_shared_terms(trajectory_model):
    # Terms with a leading query axis (one mixture per query) give the same answer.
    gmm = trajectory_model
    x = np.linspace(0, 1, 7)[:, None]
    n = len(x)
    shared = _gmr.precompute(gmm.weights_, gmm.means_, gmm.covariances_, [0], [1, 2, 3])
    per_query = _gmr.precompute(
        np.broadcast_to(gmm.weights_, (n, 6)),
        np.broadcast_to(gmm.means_, (n, 6, 4)),
        np.broadcast_to(gmm.covariances_, (n, 6, 4, 4)),
        [0],
        [1, 2, 3],
    )
    m1, c1 = _gmr.moments(shared, x)
    m2, c2 = _gmr.moments(per_query, x)
    np.testing.assert_allclose(m1, m2, rtol=1e-12)
    np.testing.assert_allclose(c1, c2, rtol=1e-10, atol=1e-15)


def test_batch_moments_of_a_thin_tube_far_from_the_origin():
    # A long trajectory with a thin tube: |mean|^2 / var ~ 1e11, where an
    # uncentred second moment would cancel; the kernel's centred form must
    # still match the brute force of eq. 3.0.14.
    rng = np.random.default_rng(7)
    t = rng.uniform(0, 1, 2000)
    y = np.c_[1e3 * t, -5e2 * t**2] + 1e-3 * rng.normal(size=(2000, 2))
    gmm = GMM(n_components=5, init_params="time", random_state=0, reg_covar=1e-12)
    gmm.fit(t[:, None], y)
    queries = np.linspace(0.0, 1.0, 9)[:, None]
    mean, cov = gmm.predict(queries, return_cov=True)
    for n, x in enumerate(queries):
        bm, bc, _ = brute_force_gmr(
            gmm.weights_, gmm.means_, gmm.covariances_, [0], [1, 2], x
        )
        # atol: 1e-12 of the output scale (1e3), for means that pass near 0.
        np.testing.assert_allclose(mean[n], bm, rtol=1e-10, atol=1e-9)
        # eq. 3.0.14 as printed cancels too: compare against the centred form.
        np.testing.assert_array_equal(cov[n], cov[n].T)
    # Centred oracle, per query.
    for n, x in enumerate(queries):
        res = gmm.condition(x[None], [0], [1, 2])
        dev = res.means[0] - res.weights[0] @ res.means[0]
        want = np.einsum("k,kij->ij", res.weights[0], res.covariances) + np.einsum(
            "k,ki,kj->ij", res.weights[0], dev, dev
        )
        np.testing.assert_allclose(cov[n], want, rtol=1e-8)


def test_batch_blocks_match_the_conditional_mixture(trajectory_model, monkeypatch):
    # One input and two inputs, over several blocks of queries (1024 for the
    # first model: K = 6, 1 + 3 columns), against the moments of condition()'s
    # conditional mixture computed here.
    monkeypatch.setattr(_gmr, "_BLOCK_ELEMENTS", 24 * 1024)
    gmm = trajectory_model
    x = np.linspace(-0.3, 1.3, 2500)[:, None]  # several blocks
    mean, cov = gmm.predict(x, return_cov=True)
    res = gmm.condition(x, [0], [1, 2, 3])
    oracle_mean = np.einsum("nk,nko->no", res.weights, res.means)
    dev = res.means - oracle_mean[:, None, :]
    want = np.einsum("nk,kij->nij", res.weights, res.covariances) + np.einsum(
        "nk,nki,nkj->nij", res.weights, dev, dev
    )
    np.testing.assert_allclose(mean, oracle_mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(cov, want, rtol=1e-8, atol=1e-14)
    rng = np.random.default_rng(8)
    data = rng.normal(size=(600, 4)) @ rng.normal(size=(4, 4))
    two = GMM(3, random_state=0).fit(data[:, :2], data[:, 2:])
    q = rng.normal(size=(1500, 2))
    m2, c2 = two.predict(q, return_cov=True)
    r2 = two.condition(q, [0, 1], [2, 3])
    mean2 = np.einsum("nk,nko->no", r2.weights, r2.means)
    dev2 = r2.means - mean2[:, None, :]
    want2 = np.einsum("nk,kij->nij", r2.weights, r2.covariances) + np.einsum(
        "nk,nki,nkj->nij", r2.weights, dev2, dev2
    )
    np.testing.assert_allclose(m2, mean2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(c2, want2, rtol=1e-8, atol=1e-14)
