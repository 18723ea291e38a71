"""WrappedGMM and wrapped GMR (report §2.3, §3.2).

Oracles: brute-force sums over a wide lattice with scipy's multivariate normal,
the Fourier series of the wrapped normal, direct numerical maximization of the
likelihood, explicit loops over images, analytic circular means, and GMM itself
where the wrapped model must reduce to it.
"""

import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.optimize import minimize
from scipy.special import logsumexp
from scipy.stats import multivariate_normal
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.estimator_checks import parametrize_with_checks

from skpbd.mixture import GMM, WrappedGMM
from skpbd.mixture._wrapped_density import (
    MAX_OFFSETS,
    check_period,
    lattice,
    m_step,
    wrap,
    wrap_signed,
    wrapped_log_prob,
)
from skpbd.mixture._wrapped_gmr import gmr_moments, gmr_terms

TWO_PI = 2.0 * np.pi


def circ_dist(a, b, period):
    """Distance on the circle, computed independently of the module."""
    return np.abs((np.asarray(a) - b + period / 2.0) % period - period / 2.0)


def brute_log_density(Z, weights, means, covs, period, n_wind=6):
    """log sum_k pi_k sum_j N(z + j r | mu_k, Sigma_k) by explicit loops."""
    periodic = np.flatnonzero(period > 0)
    grids = np.meshgrid(*[np.arange(-n_wind, n_wind + 1)] * len(periodic))
    winds = np.stack([g.ravel() for g in grids], axis=-1) if len(periodic) else [[]]
    out = np.empty(len(Z))
    for n, z in enumerate(Z):
        terms = []
        for k in range(len(weights)):
            dist = multivariate_normal(means[k], covs[k])
            for w in winds:
                shifted = z.copy()
                shifted[periodic] += np.asarray(w) * period[periodic]
                terms.append(np.log(weights[k]) + dist.logpdf(shifted))
        out[n] = logsumexp(terms)
    return out


def chol_parts(covs):
    chol = np.linalg.cholesky(covs)
    inv = np.linalg.inv(chol)
    return inv, 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(1)


def clusters(rng, centres, scales, sizes, period):
    """Gaussian blobs, periodic columns wrapped into [0, r)."""
    parts = [
        c + s * rng.standard_normal((n, len(c)))
        for c, s, n in zip(centres, scales, sizes, strict=True)
    ]
    Z = np.vstack(parts)
    periodic = period > 0
    Z[:, periodic] = np.mod(Z[:, periodic], period[periodic])
    return Z


# -------------------------------------------------------------- sklearn API
@parametrize_with_checks(
    [
        WrappedGMM(),
        WrappedGMM(period=TWO_PI, n_tiles=0),
        WrappedGMM(2, period=1.0, n_tiles=0, covariance_type="diag"),
    ]
)
def test_sklearn_compatible(estimator, check):
    check(estimator)


# ------------------------------------------------------------------ kernels
def test_check_period_expands_to_one_entry_per_column():
    assert_array_equal(check_period(None, 3), [0.0, 0.0, 0.0])
    assert_array_equal(check_period(2.0, 3), [2.0, 2.0, 2.0])
    assert_array_equal(check_period([TWO_PI, None, 0], 3), [TWO_PI, 0.0, 0.0])


def test_lattice_reproduces_eq_2_3_2():
    r = 2.5
    v = lattice(np.array([r, 0.0, 0.0]), 1)
    assert v.shape == (3, 3)
    assert_array_equal(v[0], 0.0)  # the zero offset comes first
    assert {tuple(row) for row in v} == {(-r, 0.0, 0.0), (0.0, 0.0, 0.0), (r, 0.0, 0.0)}
    # Two periodic columns: the full product of the per-column offsets (eq. 2.3.1).
    v = lattice(np.array([1.0, 0.0, 3.0]), 2)
    expected = {(a * 1.0, 0.0, b * 3.0) for a in range(-2, 3) for b in range(-2, 3)}
    assert v.shape == (25, 3)
    assert {tuple(row) for row in v} == expected
    assert_array_equal(lattice(np.zeros(4), 3), np.zeros((1, 4)))


def test_wrap_maps_into_one_period():
    period = np.array([TWO_PI, 0.0])
    raw = np.array(
        [[-1e-17, 5.0], [TWO_PI, -5.0], [-TWO_PI - 0.3, 1e9], [7 * TWO_PI + 0.2, 0.0]]
    )
    out = wrap(raw, period)
    assert ((out[:, 0] >= 0) & (out[:, 0] < TWO_PI)).all()
    assert_array_equal(out[:, 1], raw[:, 1])
    assert_allclose(circ_dist(out[:, 0], raw[:, 0], TWO_PI), 0.0, atol=1e-12)
    signed = wrap_signed(np.array([[3.5, 3.5], [-3.5, -3.5], [10.0, 10.0]]), period)
    assert (np.abs(signed[:, 0]) <= np.pi).all()
    assert_allclose(signed[:, 0], [3.5 - TWO_PI, TWO_PI - 3.5, 10.0 - 2 * TWO_PI])
    assert_array_equal(signed[:, 1], [3.5, -3.5, 10.0])


def _random_mixture(rng, period, k=3, scale=0.3):
    d = len(period)
    means = wrap(rng.uniform(0, 5, (k, d)), period)
    a = rng.standard_normal((k, d, d))
    covs = scale * a @ np.swapaxes(a, 1, 2) + 0.2 * np.eye(d)
    weights = rng.dirichlet(np.ones(k))
    return weights, means, covs


def test_log_prob_matches_brute_force_lattice_sum():
    rng = np.random.default_rng(0)
    period = np.array([TWO_PI, 0.0, 3.0])
    weights, means, covs = _random_mixture(rng, period)
    Z = wrap(rng.uniform(-1, 7, (40, 3)), period)
    inv, log_det = chol_parts(covs)
    wlp = wrapped_log_prob(Z, weights, means, inv, log_det, period, lattice(period, 4))
    assert wlp.shape == (40, 81, 3)
    got = logsumexp(wlp.reshape(40, -1), axis=1)
    assert_allclose(got, brute_log_density(Z, weights, means, covs, period), atol=1e-10)


def test_m_step_is_the_weighted_moments_of_the_images():
    rng = np.random.default_rng(1)
    period = np.array([TWO_PI, 0.0, 3.0])
    weights, means, covs = _random_mixture(rng, period)
    Z = wrap(rng.uniform(-1, 7, (30, 3)), period)
    offsets = lattice(period, 1)
    inv, log_det = chol_parts(covs)
    wlp = wrapped_log_prob(Z, weights, means, inv, log_det, period, offsets)
    resp = np.exp(wlp - logsumexp(wlp, axis=(1, 2), keepdims=True))
    new_w, new_mu, new_cov = m_step(Z, resp, means, period, offsets, 0.0)
    assert_allclose(new_w.sum(), 1.0, rtol=1e-14)
    for k in range(3):
        points, w = [], []
        for n in range(len(Z)):
            d = Z[n] - means[k]
            for j in (0, 2):  # nearest image around mu_k on the periodic columns
                d[j] -= period[j] * np.round(d[j] / period[j])
            base = np.where(period > 0, means[k] + d, Z[n])
            for m in range(len(offsets)):
                points.append(base - offsets[m])
                w.append(resp[n, m, k])
        points, w = np.array(points), np.array(w)
        mean = np.average(points, axis=0, weights=w)
        assert_allclose(
            circ_dist(new_mu[k, [0, 2]], mean[[0, 2]], period[[0, 2]]), 0, atol=1e-12
        )
        assert_allclose(new_mu[k, 1], mean[1], rtol=1e-12)
        assert_allclose(new_cov[k], np.cov(points.T, aweights=w, bias=True), atol=1e-12)
        assert_allclose(new_w[k], w.sum() / len(Z), rtol=1e-12)


# ------------------------------------------------------------------ density
def test_density_is_the_wrapped_normal_fourier_series():
    rng = np.random.default_rng(2)
    theta = np.mod(0.3 + 1.5 * rng.standard_normal(400), TWO_PI)[:, None]
    model = WrappedGMM(1, period=TWO_PI, n_tiles=4, random_state=0).fit(theta)
    mu, var = model.means_[0, 0], model.covariances_[0, 0, 0]
    assert var > 1.0  # broad enough that the wrap matters
    grid = np.linspace(0, TWO_PI, 301)
    j = np.arange(1, 60)[:, None]
    series = (
        1 + 2 * (np.exp(-0.5 * var * j**2) * np.cos(j * (grid - mu))).sum(0)
    ) / TWO_PI
    assert_allclose(np.exp(model.score_samples(grid[:, None])), series, rtol=1e-12)


@pytest.mark.parametrize("n_tiles", [2, 3])
def test_density_integrates_to_one_over_one_period(n_tiles):
    rng = np.random.default_rng(3)
    period = np.array([TWO_PI, 0.0])
    Z = clusters(
        rng,
        [[0.2, 0.0], [3.0, 1.0], [4.5, -1.0]],
        [1.2, 0.8, 0.6],
        [150, 100, 80],
        period,
    )
    model = WrappedGMM(3, period=[TWO_PI, None], n_tiles=n_tiles, random_state=0).fit(Z)
    theta = np.linspace(0, TWO_PI, 400, endpoint=False)  # rectangle rule: spectral
    y = np.linspace(-12, 12, 2401)
    grid = np.stack(np.meshgrid(theta, y, indexing="ij"), -1).reshape(-1, 2)
    dens = np.exp(model.score_samples(grid)).reshape(len(theta), len(y))
    total = np.trapezoid(dens.sum(0) * (TWO_PI / len(theta)), y)
    assert abs(total - 1.0) < 1e-6


def test_too_few_tiles_lose_mass_for_broad_components():
    # Same parameters, two lattices: a standard deviation of ~0.6 periods needs tiles.
    period = np.array([1.0])
    weights, means, covs = np.array([1.0]), np.array([[0.5]]), np.array([[[0.36]]])
    inv, log_det = chol_parts(covs)
    grid = (np.arange(2000)[:, None] + 0.5) / 2000
    for n_tiles, expect_ok in [(0, False), (1, False), (4, True)]:
        wlp = wrapped_log_prob(
            grid, weights, means, inv, log_det, period, lattice(period, n_tiles)
        )
        total = np.exp(logsumexp(wlp.reshape(len(grid), -1), axis=1)).mean()
        assert (abs(total - 1.0) < 1e-9) == expect_ok


def test_density_is_periodic_in_every_periodic_column():
    rng = np.random.default_rng(4)
    period = np.array([TWO_PI, 1.0, 0.0])
    Z = clusters(
        rng, [[0.1, 0.5, 0.0], [3.0, 0.95, 2.0]], [0.5, 0.2], [120, 80], period
    )
    model = WrappedGMM(2, period=[TWO_PI, 1.0, None], random_state=0).fit(Z)
    shifted = Z + np.array([-3 * TWO_PI, 7.0, 0.0])
    assert_allclose(model.score_samples(shifted), model.score_samples(Z), atol=1e-10)


# ------------------------------------------------------- reduction to GMM
@pytest.mark.parametrize("period", [None, 0, [None, 0.0, None]])
def test_no_periodic_column_is_gmm_exactly(period):
    rng = np.random.default_rng(5)
    X = rng.standard_normal((200, 1))
    y = np.c_[np.sin(2 * X[:, 0]), X[:, 0] ** 2] + 0.1 * rng.standard_normal((200, 2))
    wrapped = WrappedGMM(3, period=period, random_state=0).fit(X, y)
    plain = GMM(3, random_state=0).fit(X, y)
    for attr in ("weights_", "means_", "covariances_", "lower_bound_", "n_iter_"):
        assert_array_equal(getattr(wrapped, attr), getattr(plain, attr))
    assert_array_equal(wrapped.score_samples(X, y), plain.score_samples(X, y))
    for a, b in zip(
        wrapped.predict(X, return_cov=True),
        plain.predict(X, return_cov=True),
        strict=True,
    ):
        assert_array_equal(a, b)
    assert_array_equal(wrapped.sample(50)[0], plain.sample(50)[0])
    assert wrapped.bic(X, y) == plain.bic(X, y)


def test_data_far_from_the_wrap_gives_the_gmm_fit():
    rng = np.random.default_rng(6)
    period = np.array([TWO_PI, 0.0])
    Z = clusters(rng, [[2.4, 0.0], [3.9, 1.5]], [0.25, 0.25], [150, 100], period)
    kw = dict(init_params="time", tol=1e-10, max_iter=500, random_state=0)
    wrapped = WrappedGMM(2, period=[TWO_PI, None], **kw).fit(Z)
    plain = GMM(2, **kw).fit(Z)
    assert_allclose(wrapped.weights_, plain.weights_, rtol=1e-9)
    assert_allclose(wrapped.means_, plain.means_, rtol=1e-9)
    assert_allclose(wrapped.covariances_, plain.covariances_, rtol=1e-8)
    assert_allclose(wrapped.score_samples(Z), plain.score_samples(Z), atol=1e-9)


# ------------------------------------------------------------------ rotation
@pytest.mark.parametrize("covariance_type", ["full", "diag"])
@pytest.mark.parametrize("shift", [0.5, 3.0, TWO_PI - 0.05])
def test_rotation_shifts_means_and_keeps_likelihood(shift, covariance_type):
    rng = np.random.default_rng(7)
    period = np.array([TWO_PI, 1.0, 0.0])
    # One cluster straddles the wrap of each periodic column.
    Z = clusters(
        rng,
        [[0.05, 0.5, 0.0], [2.5, 0.98, 1.0], [4.2, 0.3, -1.0]],
        [0.3, 0.08, 0.15],
        [200, 150, 100],
        period,
    )
    rot = np.array([shift, shift / TWO_PI, 0.0])
    Z_rot = Z + rot
    Z_rot[:, :2] = np.mod(Z_rot[:, :2], period[:2])
    kw = dict(
        period=[TWO_PI, 1.0, None],
        covariance_type=covariance_type,
        tol=1e-10,
        max_iter=300,
    )
    a = WrappedGMM(3, random_state=0, **kw).fit(Z)
    b = WrappedGMM(3, random_state=0, **kw).fit(Z_rot)
    ia, ib = np.argsort(a.weights_), np.argsort(b.weights_)
    assert_allclose(b.weights_[ib], a.weights_[ia], atol=1e-8)
    mu_a, mu_b = a.means_[ia], b.means_[ib]
    for j in (0, 1):
        assert_allclose(
            circ_dist(mu_b[:, j], mu_a[:, j] + rot[j], period[j]), 0, atol=1e-7
        )
    assert_allclose(mu_b[:, 2], mu_a[:, 2], atol=1e-7)
    assert_allclose(b.covariances_[ib], a.covariances_[ia], atol=1e-7)
    assert abs(a.score(Z) - b.score(Z_rot)) < 1e-9
    # The fit found the straddling cluster whole: a mean within 0.1 of the wrap.
    assert circ_dist(mu_a[:, 0], 0.05, TWO_PI).min() < 0.1


def test_straddling_cluster_beats_the_plain_gmm():
    rng = np.random.default_rng(8)
    period = np.array([TWO_PI, 0.0])
    Z = clusters(rng, [[0.0, 0.0], [3.0, 2.0]], [0.3, 0.3], [200, 200], period)
    wrapped = WrappedGMM(2, period=[TWO_PI, None], random_state=0).fit(Z)
    plain = GMM(2, random_state=0).fit(Z)
    # Each straddling half is its own blob for the GMM; the wrapped density is
    # far more likely (the truth has ~2 nats/sample more than a split fit).
    assert wrapped.score(Z) > plain.score(Z) + 0.3
    assert np.sort(circ_dist(wrapped.means_[:, 0], 0.0, TWO_PI))[0] < 0.05


# ----------------------------------------------------------------------- EM
def test_single_wrapped_normal_mle_matches_direct_optimization():
    rng = np.random.default_rng(9)
    theta = np.mod(0.2 + 1.3 * rng.standard_normal(500), TWO_PI)[:, None]
    model = WrappedGMM(
        1, period=TWO_PI, n_tiles=3, reg_covar=0.0, tol=1e-13, max_iter=20000
    ).fit(theta)
    assert model.converged_
    j = np.arange(-6, 7) * TWO_PI

    def nll(p):
        mu, log_sd = p
        sd = np.exp(log_sd)
        z = (theta - mu - j) / sd
        return -(
            logsumexp(-0.5 * z**2, axis=1) - np.log(sd) - 0.5 * np.log(TWO_PI)
        ).mean()

    best = minimize(
        nll,
        x0=[0.5, 0.0],
        method="Nelder-Mead",
        options=dict(xatol=1e-10, fatol=1e-14, maxiter=10000),
    )
    assert circ_dist(model.means_[0, 0], best.x[0], TWO_PI) < 1e-4
    assert_allclose(np.sqrt(model.covariances_[0, 0, 0]), np.exp(best.x[1]), rtol=1e-4)
    assert abs(model.score(theta) + best.fun) < 1e-9


def test_em_is_monotone_and_weights_sum_to_one():
    rng = np.random.default_rng(10)
    period = np.array([TWO_PI, TWO_PI, 0.0])
    Z = clusters(
        rng, [[0.1, 6.0, 0.0], [3.0, 3.0, 1.0]], [0.9, 0.7], [150, 150], period
    )
    model = WrappedGMM(
        2,
        period=[TWO_PI, TWO_PI, None],
        n_tiles=2,
        init_params="random",
        max_iter=1,
        warm_start=True,
        random_state=0,
    )
    scores = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for _ in range(40):
            scores.append(model.fit(Z).score(Z))
            assert_allclose(model.weights_.sum(), 1.0, rtol=1e-14)
    assert (np.diff(scores) > -1e-12).all()
    assert scores[-1] > scores[0] + 0.01


def test_bic_counts_the_gaussian_parameters():
    rng = np.random.default_rng(11)
    Z = wrap(rng.uniform(0, 6, (120, 3)), np.array([TWO_PI, 0.0, 0.0]))
    model = WrappedGMM(2, period=[TWO_PI, None, None], random_state=0).fit(Z)
    k, d = 2, 3
    p = (k - 1) + k * d + k * d * (d + 1) // 2
    assert_allclose(
        model.bic(Z), -2 * model.score(Z) * 120 + p * np.log(120), rtol=1e-12
    )


@pytest.mark.parametrize("covariance_type", ["diag", "tied", "spherical"])
def test_parsimonious_covariances_keep_their_structure(covariance_type):
    rng = np.random.default_rng(12)
    period = np.array([TWO_PI, 0.0])
    Z = clusters(rng, [[0.1, 0.0], [3.0, 2.0]], [0.4, 0.3], [150, 150], period)
    cov = (
        WrappedGMM(
            2, period=[TWO_PI, None], covariance_type=covariance_type, random_state=0
        )
        .fit(Z)
        .covariances_
    )
    off_diag = cov - np.diagonal(cov, axis1=1, axis2=2)[:, :, None] * np.eye(2)
    if covariance_type in ("diag", "spherical"):
        assert_array_equal(off_diag, 0.0)
    if covariance_type == "spherical":
        assert_allclose(cov[:, 0, 0], cov[:, 1, 1], rtol=1e-14)
    if covariance_type == "tied":
        assert_allclose(cov[0], cov[1], rtol=1e-14)


# ----------------------------------------------------------------------- GMR
def _gait(n, rng, noise=0.02):
    phase = np.sort(rng.uniform(0, TWO_PI, n))
    y = np.c_[np.sin(phase) + 0.4 * np.sin(2 * phase), 0.5 * np.cos(phase) ** 3]
    return phase[:, None], y, y + noise * rng.standard_normal(y.shape)


def test_wrapped_gmr_matches_gmr_of_the_replicated_mixture():
    rng = np.random.default_rng(13)
    X, _, y = _gait(400, rng)
    model = WrappedGMM(5, period=[TWO_PI, None, None], n_tiles=2, random_state=0).fit(
        X, y
    )
    queries = np.array([0.0, 0.05, 1.0, 3.14, 6.2, TWO_PI - 1e-9])
    mean, cov = model.predict(queries[:, None], return_cov=True)
    w, mu, sig = model.weights_, model.means_, model.covariances_
    for q, x in enumerate(queries):
        h, means, covs = [], [], []
        for k in range(5):
            for j in range(-4, 5):  # replicate every component along the phase
                c = mu[k, 0] + j * TWO_PI
                h.append(w[k] * multivariate_normal(c, sig[k, 0, 0]).pdf(x))
                gain = sig[k, 1:, 0] / sig[k, 0, 0]
                means.append(mu[k, 1:] + gain * (x - c))
                covs.append(sig[k, 1:, 1:] - np.outer(gain, sig[k, 0, 1:]))
        h = np.array(h) / np.sum(h)
        means, covs = np.array(means), np.array(covs)
        m = h @ means
        dev = means - m
        c = np.einsum("k,kij->ij", h, covs) + np.einsum("k,ki,kj->ij", h, dev, dev)
        assert_allclose(mean[q], m, atol=1e-10)
        assert_allclose(cov[q], c, atol=1e-10)


def test_wrapped_gmr_has_no_jump_at_the_wrap():
    rng = np.random.default_rng(14)
    X, _, y = _gait(600, rng)
    model = WrappedGMM(8, period=[TWO_PI, None, None], random_state=0).fit(X, y)
    eps = 1e-7
    ends = model.predict(np.array([[TWO_PI - eps], [eps]]))
    assert np.abs(ends[0] - ends[1]).max() < 1e-5
    # Slopes on both sides of the wrap agree (no kink either).
    left = (
        model.predict(np.array([[TWO_PI - 1e-3]]))
        - model.predict(np.array([[TWO_PI - 2e-3]]))
    ) / 1e-3
    right = (
        model.predict(np.array([[2e-3]])) - model.predict(np.array([[1e-3]]))
    ) / 1e-3
    assert np.abs(left - right).max() < 0.05
    grid = np.linspace(-0.3, 0.3, 61)  # across the wrap, negative phases included
    truth = np.c_[np.sin(grid) + 0.4 * np.sin(2 * grid), 0.5 * np.cos(grid) ** 3]
    assert np.abs(model.predict(grid[:, None]) - truth).max() < 0.05


def test_periodic_output_averages_on_the_circle():
    # Two components predict 0.1 and 2 pi - 0.1 for a non-periodic input.
    s2 = 0.01
    period = np.array([0.0, TWO_PI])
    means = np.array([[0.0, 0.1], [0.0, TWO_PI - 0.1]])
    covs = np.array([np.diag([1.0, s2])] * 2)
    for weights, expected, var in [
        ([0.5, 0.5], 0.0, 0.1**2),
        ([0.25, 0.75], -0.05, 0.25 * 0.15**2 + 0.75 * 0.05**2),
    ]:
        terms = gmr_terms(np.array(weights), means, covs, period, 1, [0], [1])
        mean, cov = gmr_moments(terms, np.zeros((1, 1)))
        assert 0 <= mean[0, 0] < TWO_PI
        assert circ_dist(mean[0, 0], expected, TWO_PI) < 1e-12
        assert_allclose(cov[0, 0, 0], s2 + var, rtol=1e-12)


def test_wrapped_gmr_regresses_a_rotation_through_the_wrap():
    rng = np.random.default_rng(15)
    phase = rng.uniform(0, TWO_PI, 800)
    angle = np.mod(
        phase + 0.5 * np.sin(phase) + 2.0 + 0.03 * rng.standard_normal(800), TWO_PI
    )
    model = WrappedGMM(10, period=TWO_PI, random_state=0).fit(phase[:, None], angle)
    grid = np.linspace(0, TWO_PI, 400, endpoint=False)
    mean, cov = model.predict(grid[:, None], return_cov=True)
    truth = grid + 0.5 * np.sin(grid) + 2.0
    assert mean.shape == (400,) and ((mean >= 0) & (mean < TWO_PI)).all()
    assert circ_dist(mean, truth, TWO_PI).max() < 0.05
    assert cov[:, 0, 0].max() < 0.01  # not ~pi^2 where the output wraps
    crossing = np.argmin(circ_dist(truth, 0.0, TWO_PI))
    assert circ_dist(mean[crossing], truth[crossing], TWO_PI) < 0.05


def test_predict_proba_condition_and_transform_agree():
    rng = np.random.default_rng(16)
    X, _, y = _gait(300, rng)
    model = WrappedGMM(4, period=[TWO_PI, None, None], random_state=0).fit(X, y)
    q = np.linspace(-1, 7, 30)[:, None]
    proba = model.predict_proba(q)
    assert proba.shape == (30, 4)
    assert_allclose(proba.sum(1), 1.0, rtol=1e-12)
    mean, cov = model.predict(q, return_cov=True)
    cond = model.condition(q, [0])
    assert_allclose(cond.mean, mean, rtol=1e-12)
    assert_allclose(cond.covariance, cov, rtol=1e-12)
    assert cond.weights.shape == (30, 4 * 3) and cond.covariances.shape == (12, 2, 2)
    assert_allclose(cond.weights.sum(1), 1.0, rtol=1e-12)
    assert_allclose(
        model.transform(q), np.hstack([mean, cov.reshape(30, -1)]), rtol=1e-12
    )
    # Conditioning the other way: the phase given the outputs, a periodic output.
    back = model.condition(y[:5], [1, 2])
    assert ((back.mean >= 0) & (back.mean < TWO_PI)).all()
    assert circ_dist(back.mean[:, 0], X[:5, 0], TWO_PI).max() < 0.3


# -------------------------------------------------------------------- sample
def test_sample_wraps_and_follows_the_density():
    rng = np.random.default_rng(17)
    theta = np.mod(0.3 + 1.4 * rng.standard_normal(300), TWO_PI)[:, None]
    model = WrappedGMM(1, period=TWO_PI, n_tiles=3, random_state=0).fit(theta)
    Z, labels = model.sample(5000)
    assert Z.shape == (5000, 1) and ((Z >= 0) & (Z < TWO_PI)).all()
    grid = np.linspace(0, TWO_PI, 4001)
    dens = np.exp(model.score_samples(grid[:, None]))
    cdf = np.concatenate([[0], np.cumsum((dens[1:] + dens[:-1]) / 2 * np.diff(grid))])
    empirical = np.searchsorted(np.sort(Z[:, 0]), grid, side="right") / 5000
    assert np.abs(empirical - cdf).max() < 0.025  # KS, 1% level is 0.023


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "params, match",
    [
        (dict(period=-1.0), "period"),
        (dict(period=[TWO_PI, -2.0, None]), "period"),
        (dict(period=[TWO_PI, None]), "period"),
        (dict(period=[TWO_PI, np.nan, None]), "period"),
        (dict(period=np.inf), "period"),
        (dict(period="abc"), "period"),
        (dict(period=[[1.0, 2.0, 3.0]]), "period"),
        (dict(period=TWO_PI, n_tiles=-1), "n_tiles"),
        (dict(period=TWO_PI, n_tiles=1.5), "n_tiles"),
    ],
)
def test_bad_parameters_raise(params, match):
    Z = np.random.default_rng(18).uniform(0, 6, (20, 3))
    with pytest.raises(ValueError, match=match):
        WrappedGMM(2, **params).fit(Z)


def test_too_large_lattice_raises():
    Z = np.random.default_rng(19).uniform(0, 1, (20, 9))
    assert 5**9 > MAX_OFFSETS
    with pytest.raises(ValueError, match="n_tiles"):
        WrappedGMM(period=1.0, n_tiles=2).fit(Z)


def test_nan_data_raises():
    Z = np.random.default_rng(20).uniform(0, 6, (20, 2))
    model = WrappedGMM(2, period=[TWO_PI, None])
    Z_nan = Z.copy()
    Z_nan[3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        model.fit(Z_nan)
    model.fit(Z[:, :1], Z[:, 1])
    with pytest.raises(ValueError, match="NaN"):
        model.predict(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="NaN"):
        model.fit(Z[:, :1], Z_nan[:, 0])


# --------------------------------------------------------------- degenerate
def test_repeated_phase_stays_finite():
    Z = np.c_[np.full(50, TWO_PI - 1e-12), np.linspace(0, 1, 50)]
    model = WrappedGMM(2, period=[TWO_PI, None], random_state=0).fit(Z)
    assert np.isfinite(model.covariances_).all() and np.isfinite(model.score(Z))
    assert ((model.means_[:, 0] >= 0) & (model.means_[:, 0] < TWO_PI)).all()


def test_values_outside_one_period_are_taken_modulo_the_period():
    rng = np.random.default_rng(21)
    period = np.array([TWO_PI, 0.0])
    Z = clusters(rng, [[0.1, 0.0], [3.0, 2.0]], [0.4, 0.3], [100, 100], period)
    unwrapped = Z + np.c_[TWO_PI * rng.integers(-3, 4, 200), np.zeros(200)]
    a = WrappedGMM(2, period=[TWO_PI, None], random_state=0).fit(Z)
    b = WrappedGMM(2, period=[TWO_PI, None], random_state=0).fit(unwrapped)
    assert_allclose(b.means_, a.means_, atol=1e-9)
    assert_allclose(b.covariances_, a.covariances_, atol=1e-9)


def test_score_without_y_is_the_wrapped_input_marginal():
    rng = np.random.default_rng(22)
    X, _, y = _gait(300, rng)
    model = WrappedGMM(4, period=[TWO_PI, None, None], n_tiles=2, random_state=0)
    model.fit(X, y)
    q = np.linspace(-1, 7, 25)[:, None]
    expected = brute_log_density(
        q,
        model.weights_,
        model.means_[:, :1],
        model.covariances_[:, :1, :1],
        np.array([TWO_PI]),
    )
    assert_allclose(model.score_samples(q), expected, atol=1e-10)
    # The marginal of a density on the circle integrates to one over a period.
    grid = np.linspace(0, TWO_PI, 500, endpoint=False)[:, None]
    assert abs(np.exp(model.score_samples(grid)).mean() * TWO_PI - 1) < 1e-10


@pytest.mark.parametrize("period", [[TWO_PI, None, None], TWO_PI])
def test_one_row_lane_matches_the_batch(period):
    rng = np.random.default_rng(23)
    X, _, y = _gait(300, rng)
    model = WrappedGMM(5, period=period, random_state=0).fit(X, np.mod(y, TWO_PI))
    q = np.array([[-0.2], [0.0], [3.0], [TWO_PI - 1e-9], [9.0]])
    mean, cov = model.predict(q, return_cov=True)
    for i in range(len(q)):
        m1, c1 = model.predict(q[i : i + 1], return_cov=True)
        assert_allclose(m1[0], mean[i], rtol=1e-12, atol=1e-14)
        assert_allclose(c1[0], cov[i], rtol=1e-12, atol=1e-14)


def test_density_model_predict_proba_sums_over_the_lattice():
    rng = np.random.default_rng(24)
    period = np.array([TWO_PI, 0.0])
    Z = clusters(rng, [[0.05, 0.0], [3.0, 2.0]], [0.3, 0.3], [100, 100], period)
    model = WrappedGMM(2, period=[TWO_PI, None], random_state=0).fit(Z)
    proba = model.predict_proba(Z)
    assert proba.shape == (200, 2)
    assert_allclose(proba.sum(1), 1.0, rtol=1e-12)
    # The straddling cluster (first 100 points) is one component on both sides.
    labels = proba.argmax(1)
    assert len(set(labels[:100])) == 1 and len(set(labels[100:])) == 1
    assert labels[0] != labels[150]


@pytest.mark.parametrize("c", [1e-200, 1e-100, 1e-20, 1.0, 1e20, 1e100, 1e200])
def test_one_row_lane_matches_the_batch_at_every_scale(c):
    # A one-row query below the terms' query bound skips the overflow guard
    # and the finiteness check, and normalizes with the one-row normalizer: at
    # every scale of the non-periodic columns, and on both sides of the bound,
    # it gives the batch's answer (or the batch's refusal).
    rng = np.random.default_rng(31)
    a = rng.normal(size=(3, 3, 3))
    scale = np.array([np.sqrt(c), 0.3, np.sqrt(c)])  # column 1: an angle
    covs = (a @ np.swapaxes(a, 1, 2) + 0.3 * np.eye(3)) * np.outer(scale, scale)
    means = rng.normal(size=(3, 3)) * scale
    means[:, 1] = rng.uniform(0, TWO_PI, 3)
    terms = gmr_terms(
        np.array([0.2, 0.5, 0.3]), means, covs, np.array([0.0, TWO_PI, 0.0]), 1,
        [0], [1, 2],
    )  # fmt: skip
    sd = np.sqrt(c)
    near = sd * np.array([0.0, 0.3, -1.7, 30.0, 1e3])
    assert (np.abs(near) < terms.query_bound).all()  # the lane is exercised
    queries = np.r_[near, 1e-200, -1e-100, 1.0, 1e100, 1e154, -1e200]
    anchor = means[1, 0]
    for q in queries:
        pair = np.array([[q], [anchor]])
        try:
            mean, cov = gmr_moments(terms, pair)
        except ValueError:
            with pytest.raises(ValueError, match="too far"):
                gmr_moments(terms, pair[:1])
            continue
        m1, c1 = gmr_moments(terms, pair[:1])
        assert_allclose(m1[0], mean[0], rtol=1e-12, atol=1e-14 * np.abs(mean[0]).max())
        assert_allclose(c1[0], cov[0], rtol=1e-12, atol=1e-14 * np.abs(cov[0]).max())
        assert_array_equal(c1[0], c1[0].T)
