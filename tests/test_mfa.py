"""Tests of the mixture of factor analyzers (report section 2.2).

Oracles: dense ``scipy.stats.multivariate_normal`` log-densities, the dense EM step
written with explicit inverses, ``sklearn.decomposition.FactorAnalysis``, the
closed-form maximum-likelihood probabilistic PCA, ``sklearn.mixture.
GaussianMixture`` with full covariances, and the numerical rank of the Jacobian of
the parameter-to-density map for the parameter count.
"""

import warnings

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal
from sklearn.datasets import load_breast_cancer
from sklearn.decomposition import PCA, FactorAnalysis
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from sklearn.pipeline import make_pipeline
from sklearn.utils.estimator_checks import parametrize_with_checks

from skpbd.control import LQRImpedance
from skpbd.mixture import MFA, _lowrank


def _random_factor_model(rng, n_components, n_features, n_factors):
    means = rng.normal(size=(n_components, n_features))
    loadings = rng.normal(size=(n_components, n_features, n_factors))
    noise_var = rng.uniform(0.1, 2.0, size=(n_components, n_features))
    return means, loadings, noise_var


def _dense_log_pdf(x, means, covariances):
    pairs = zip(means, covariances, strict=True)
    return np.stack([multivariate_normal(m, c).logpdf(x) for m, c in pairs], axis=1)


# --------------------------------------------------------------------------
# Low-rank algebra (pure functions) against dense oracles
# --------------------------------------------------------------------------


@pytest.mark.parametrize("n_factors", [1, 3, 6])
def test_low_rank_log_pdf_matches_dense(n_factors):
    rng = np.random.default_rng(0)
    means, loadings, noise_var = _random_factor_model(rng, 3, 7, n_factors)
    x = 2.0 * rng.normal(size=(40, 7)) + 1.0
    cov = _lowrank.reconstruct_covariances(loadings, noise_var)
    expected = _dense_log_pdf(x, means, cov)
    np.testing.assert_allclose(
        _lowrank.log_pdf(x, means, loadings, noise_var),
        expected,
        rtol=1e-10,
        atol=1e-10,
    )


def test_reconstructed_covariances_are_low_rank_plus_diagonal():
    rng = np.random.default_rng(1)
    _, loadings, noise_var = _random_factor_model(rng, 2, 5, 2)
    cov = _lowrank.reconstruct_covariances(loadings, noise_var)
    for k in range(2):
        expected = loadings[k] @ loadings[k].T + np.diag(noise_var[k])
        np.testing.assert_allclose(cov[k], expected, rtol=1e-14, atol=1e-14)


def _dense_em_step(x, r, loadings, noise_var, isotropic, reg_covar):
    """EM step of one factor analyzer written densely with explicit inverses.

    ``reg_covar`` is added to the diagonal of the weighted scatter (eq. 2.1.2).
    """
    mean = r @ x / r.sum()
    diff = x - mean
    scatter = (diff * r[:, None]).T @ diff / r.sum() + reg_covar * np.eye(len(mean))
    sigma = loadings @ loadings.T + np.diag(noise_var)
    beta = loadings.T @ np.linalg.inv(sigma)
    d = loadings.shape[1]
    second = np.eye(d) - beta @ loadings + beta @ scatter @ beta.T
    new_loadings = scatter @ beta.T @ np.linalg.inv(second)
    resid = np.diag(scatter - new_loadings @ beta @ scatter)
    if isotropic:
        resid = np.full_like(resid, resid.mean())
    return mean, new_loadings, resid


@pytest.mark.parametrize("isotropic", [False, True])
def test_data_path_em_step_matches_dense_em_step(isotropic):
    rng = np.random.default_rng(2)
    means, loadings, noise_var = _random_factor_model(rng, 3, 6, 2)
    x = rng.normal(size=(60, 6)) * 1.5
    resp = rng.dirichlet(np.ones(3), size=60)
    nk, new_means, new_loadings, new_noise = _lowrank.em_step(
        x, resp, loadings, noise_var, isotropic=isotropic, reg_covar=1e-3
    )
    np.testing.assert_allclose(nk, resp.sum(axis=0), rtol=1e-12)
    for k in range(3):
        mean, lam, psi = _dense_em_step(
            x, resp[:, k], loadings[k], noise_var[k], isotropic, 1e-3
        )
        np.testing.assert_allclose(new_means[k], mean, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(new_loadings[k], lam, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(new_noise[k], psi, rtol=1e-10)


@pytest.mark.parametrize("step", ["em_step", "m_step"])
@pytest.mark.parametrize("isotropic", [False, True])
def test_m_step_never_decreases_weighted_likelihood(isotropic, step):
    # Both M-steps (one EM step on the factors from the data, and the ECME step
    # from the weighted moments) are generalized M-steps: with the
    # responsibilities fixed, the weighted log-likelihood never decreases.
    rng = np.random.default_rng(3)
    means, loadings, noise_var = _random_factor_model(rng, 2, 8, 3)
    x = rng.normal(size=(200, 8)) @ rng.normal(size=(8, 8))
    resp = rng.dirichlet(np.ones(2), size=200)

    def weighted_ll(m, lam, psi):
        return (resp * _lowrank.log_pdf(x, m, lam, psi)).sum()

    previous = weighted_ll(means, loadings, noise_var)
    for _ in range(30):
        _, means, loadings, noise_var = getattr(_lowrank, step)(
            x, resp, loadings, noise_var, isotropic=isotropic
        )
        current = weighted_ll(means, loadings, noise_var)
        assert current >= previous - 1e-9 * abs(previous)
        previous = current


def test_ppca_maximum_is_a_fixed_point_and_recovered_from_a_perturbation():
    # The closed-form ML PPCA (Tipping & Bishop) is a fixed point of the EM step;
    # from perturbed loadings the EM climbs back to its log-likelihood.
    rng = np.random.default_rng(4)
    n, dim, d = 500, 6, 2
    x = rng.normal(size=(n, dim)) @ rng.normal(size=(dim, dim))
    resp = np.ones((n, 1))
    scatter = np.cov(x.T, bias=True)
    eigval, eigvec = np.linalg.eigh(scatter)
    sigma2 = eigval[: dim - d].mean()
    ml = (
        -0.5
        * n
        * (
            dim * np.log(2 * np.pi)
            + np.log(eigval[dim - d :]).sum()
            + (dim - d) * np.log(sigma2)
            + dim
        )
    )
    _, mean, loadings, noise = _lowrank.init_from_resp(x, resp, d, isotropic=True)
    np.testing.assert_allclose(
        _lowrank.log_pdf(x, mean, loadings, noise).sum(), ml, rtol=1e-12
    )
    _, mean2, loadings2, noise2 = _lowrank.em_step(
        x, resp, loadings, noise, isotropic=True
    )
    np.testing.assert_allclose(noise2, noise, rtol=1e-10)
    np.testing.assert_allclose(
        loadings2 @ np.swapaxes(loadings2, 1, 2),
        loadings @ np.swapaxes(loadings, 1, 2),
        atol=1e-10,
    )
    perturbed = loadings + 0.5 * rng.normal(size=loadings.shape)
    noise = np.full_like(noise, 3.0 * sigma2)
    for _ in range(3000):
        _, mean, perturbed, noise = _lowrank.em_step(
            x, resp, perturbed, noise, isotropic=True
        )
    np.testing.assert_allclose(
        _lowrank.log_pdf(x, mean, perturbed, noise).sum(), ml, rtol=1e-9
    )


def test_zero_noise_without_regularization_is_refused():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(30, 4))
    x[:, 2] = 1.0  # a constant feature: its noise variance is exactly 0
    with pytest.raises(ValueError, match="reg_covar"):
        _lowrank.init_from_resp(x, np.ones((30, 1)), 1, reg_covar=0.0)
    _, _, _, noise = _lowrank.init_from_resp(x, np.ones((30, 1)), 1, reg_covar=1e-6)
    assert np.isfinite(noise).all() and (noise >= 1e-6).all()


def _jacobian_rank(n_components, n_features, n_factors, isotropic):
    """Rank of d(weights, means, vech Sigma_k) / d(free parameters), numerically."""
    rng = np.random.default_rng(6)
    k, dim, d = n_components, n_features, n_factors
    n_noise = 1 if isotropic else dim
    sizes = [k - 1, k * dim, k * dim * d, k * n_noise]
    theta0 = np.concatenate(
        [
            np.full(k - 1, 1.0 / k),
            rng.normal(size=sizes[1] + sizes[2]),
            rng.uniform(0.5, 1.5, size=sizes[3]),
        ]
    )
    rows, cols = np.triu_indices(dim)

    def density_params(theta):
        w, m, lam, psi = np.split(theta, np.cumsum(sizes)[:-1])
        weights = np.append(w, 1.0 - w.sum())
        psi = np.broadcast_to(psi.reshape(k, n_noise), (k, dim))
        cov = _lowrank.reconstruct_covariances(lam.reshape(k, dim, d), psi)
        return np.concatenate([weights, m, cov[:, rows, cols].ravel()])

    # Central differences are exact (to round-off) for this quadratic map.
    eye = np.eye(theta0.size)
    jac = np.stack(
        [(density_params(theta0 + e) - density_params(theta0 - e)) / 2.0 for e in eye],
        axis=1,
    )
    return np.linalg.matrix_rank(jac, tol=1e-8 * np.abs(jac).max())


@pytest.mark.parametrize("isotropic", [False, True])
@pytest.mark.parametrize(("k", "dim", "d"), [(1, 6, 1), (2, 7, 2), (3, 8, 3)])
def test_parameter_count_is_jacobian_rank(k, dim, d, isotropic):
    expected = _jacobian_rank(k, dim, d, isotropic)
    assert _lowrank.n_free_parameters(k, dim, d, isotropic=isotropic) == expected


# --------------------------------------------------------------------------
# The estimator
# --------------------------------------------------------------------------


def _mfa_sample(rng, n, n_components, n_features, n_factors, spread=3.0):
    """Samples of a random MFA and the generating parameters."""
    means, loadings, noise_var = _random_factor_model(
        rng, n_components, n_features, n_factors
    )
    means *= spread
    noise_var = 0.2 + 0.8 * (noise_var - 0.1) / 1.9  # in [0.2, 1]
    labels = rng.integers(n_components, size=n)
    factors = rng.normal(size=(n, n_factors))
    x = (
        means[labels]
        + np.einsum("nij,nj->ni", loadings[labels], factors)
        + rng.normal(size=(n, n_features)) * np.sqrt(noise_var[labels])
    )
    weights = np.full(n_components, 1.0 / n_components)
    return x, (weights, means, loadings, noise_var)


def _mixture_log_pdf(x, weights, means, covariances):
    return logsumexp(np.log(weights) + _dense_log_pdf(x, means, covariances), axis=1)


@parametrize_with_checks(
    [MFA(), MFA(n_components=2, n_factors=1, noise="isotropic", init_params="random")]
)
def test_sklearn_compatible(estimator, check):
    check(estimator)


def _factor_data(seed=0, n=2000, n_features=8, n_factors=2):
    rng = np.random.default_rng(seed)
    x, _ = _mfa_sample(rng, n, 1, n_features, n_factors)
    return x + 3.0


def test_one_component_reaches_factor_analysis_likelihood():
    x = _factor_data()
    fa = FactorAnalysis(
        n_components=2, tol=1e-12, max_iter=100_000, svd_method="lapack"
    ).fit(x)
    mfa = MFA(1, 2, reg_covar=0.0, tol=1e-12, max_iter=10_000).fit(x)
    assert mfa.converged_
    assert abs(mfa.score(x) - fa.score(x)) < 1e-6
    np.testing.assert_allclose(mfa.noise_variance_[0], fa.noise_variance_, rtol=1e-4)
    np.testing.assert_allclose(
        mfa.covariances_[0], fa.get_covariance(), rtol=1e-4, atol=1e-5
    )


def test_isotropic_one_component_reaches_probabilistic_pca_likelihood():
    x = _factor_data(seed=1)
    n, dim, d = x.shape[0], x.shape[1], 3
    mfa = MFA(1, d, noise="isotropic", reg_covar=0.0, tol=1e-12, max_iter=10_000)
    mfa.fit(x)
    # Closed-form maximum likelihood (Tipping & Bishop) from the biased scatter.
    eigval = np.linalg.eigvalsh(np.cov(x.T, bias=True))[::-1]
    sigma2 = eigval[d:].mean()
    ml = -0.5 * (
        dim * np.log(2 * np.pi)
        + np.log(eigval[:d]).sum()
        + (dim - d) * np.log(sigma2)
        + dim
    )
    assert abs(mfa.score(x) - ml) < 1e-6
    np.testing.assert_allclose(mfa.noise_variance_, sigma2, rtol=1e-8)
    # sklearn's PCA uses ddof=1 for explained_variance_ and noise_variance_;
    # shrinking the data about its mean by sqrt((N-1)/N) turns them into the
    # ddof=0 (maximum-likelihood) values, and PCA.score then gives the ML density.
    shrunk = x.mean(0) + np.sqrt((n - 1) / n) * (x - x.mean(0))
    pca = PCA(n_components=d).fit(shrunk)
    assert abs(mfa.score(x) - pca.score(x)) < 1e-6


@pytest.mark.parametrize("noise", ["diagonal", "isotropic"])
def test_d_minus_one_factors_reach_the_full_gmm(noise):
    # Any SPD matrix is Lambda Lambda^T + Psi with Lambda of rank D-1 (take Psi
    # = lambda_min I), so the MFA with n_factors = D - 1 (isotropic too) has the
    # likelihood of the full-covariance GMM.
    rng = np.random.default_rng(0)
    dim = 4
    a, b = rng.normal(size=(2, dim, dim))
    x = np.vstack(
        [rng.normal(size=(300, dim)) @ a + 1.5, rng.normal(size=(300, dim)) @ b - 1.5]
    )
    gmm = GaussianMixture(2, reg_covar=0.0, tol=1e-12, max_iter=10_000).fit(x)
    mfa = MFA(2, dim - 1, noise=noise, reg_covar=0.0, tol=1e-12, max_iter=10_000)
    mfa.fit(x)
    assert mfa.converged_
    assert abs(mfa.score(x) - gmm.score(x)) < 1e-8
    order = np.argsort(mfa.means_[:, 0])
    ref = np.argsort(gmm.means_[:, 0])
    np.testing.assert_allclose(mfa.means_[order], gmm.means_[ref], atol=1e-4)
    np.testing.assert_allclose(
        mfa.covariances_[order], gmm.covariances_[ref], rtol=1e-3, atol=1e-4
    )


def test_high_dimension_few_samples_beats_full_gmm():
    # D=50, N=100 from a 2-component MFA with 3 factors: a full GMM has 2651
    # parameters for 100 samples and overfits whatever its regularization.
    rng = np.random.default_rng(1)
    x, truth = _mfa_sample(rng, 2100, 2, 50, 3)
    train, test = x[:100], x[100:]
    mfa = MFA(2, 3, n_init=3, random_state=0).fit(train)
    best_gmm = max(
        GaussianMixture(2, reg_covar=reg, n_init=3, random_state=0)
        .fit(train)
        .score(test)
        for reg in (1e-6, 1e-3, 1e-1, 1.0)
    )
    weights, means, loadings, noise_var = truth
    true_cov = _lowrank.reconstruct_covariances(loadings, noise_var)
    true_score = _mixture_log_pdf(test, weights, means, true_cov).mean()
    # Measured: MFA -66.1, best GMM (reg_covar=1) -72.9, truth -63.5 per sample.
    assert mfa.score(test) > best_gmm + 4.0
    assert mfa.score(test) > true_score - 4.0


def test_bic_selects_the_generating_number_of_factors():
    rng = np.random.default_rng(2)
    x, _ = _mfa_sample(rng, 600, 2, 12, 3)
    bics = {d: MFA(2, d, n_init=2, random_state=0).fit(x).bic(x) for d in range(1, 7)}
    assert min(bics, key=bics.get) == 3
    mfa = MFA(2, 3, noise="isotropic", random_state=0).fit(x)
    p = 2 * (12 * 3 - 3 + 1 + 12) + 1
    np.testing.assert_allclose(
        mfa.bic(x), -2 * len(x) * mfa.score(x) + p * np.log(len(x)), rtol=1e-12
    )


@pytest.mark.parametrize("noise", ["diagonal", "isotropic"])
def test_score_samples_equal_dense_mixture_density(noise):
    rng = np.random.default_rng(3)
    x, _ = _mfa_sample(rng, 300, 3, 6, 2)
    mfa = MFA(3, 2, noise=noise, random_state=0).fit(x)
    query = rng.normal(size=(50, 6)) * 4.0
    expected = _mixture_log_pdf(query, mfa.weights_, mfa.means_, mfa.covariances_)
    np.testing.assert_allclose(mfa.score_samples(query), expected, rtol=1e-9)
    np.testing.assert_allclose(
        mfa.covariances_,
        _lowrank.reconstruct_covariances(mfa.loadings_, mfa.noise_variance_),
        rtol=1e-14,
    )


def test_gmr_uses_the_reconstructed_covariances():
    rng = np.random.default_rng(4)
    t = np.linspace(0, 1, 400)
    y = np.column_stack([np.sin(2 * np.pi * t + k) for k in range(5)])
    y += 0.05 * rng.normal(size=y.shape)
    mfa = MFA(8, 2, init_params="time", random_state=0).fit(t[:, None], y)
    query = np.linspace(0, 1, 7)[:, None]
    mean, cov = mfa.predict(query, return_cov=True)
    # Brute-force GMR (eq. 3.0.5-3.0.14) from covariances_ with explicit solves.
    mu, sigma, w = mfa.means_, mfa.covariances_, mfa.weights_
    log_h = np.log(w) + _dense_log_pdf(query, mu[:, :1], sigma[:, :1, :1])
    h = np.exp(log_h - logsumexp(log_h, axis=1, keepdims=True))
    gain = sigma[:, 1:, :1] / sigma[:, :1, :1]
    offset = query[:, None, :] - mu[None, :, :1]
    comp_mean = mu[None, :, 1:] + np.einsum("kij,nkj->nki", gain, offset)
    comp_cov = sigma[:, 1:, 1:] - gain @ sigma[:, :1, 1:]
    expected = np.einsum("nk,nki->ni", h, comp_mean)
    dev = comp_mean - expected[:, None]
    expected_cov = np.einsum("nk,kij->nij", h, comp_cov) + np.einsum(
        "nk,nki,nkj->nij", h, dev, dev
    )
    np.testing.assert_allclose(mean, expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cov, expected_cov, rtol=1e-8, atol=1e-12)
    # Measured 0.068 with 8 components on noise of std 0.05.
    assert np.abs(mean - np.sin(2 * np.pi * query + np.arange(5))).max() < 0.1


def test_regularization_does_not_compound():
    # A constant feature has zero scatter: the M-step gives it zero loading and
    # zero noise, so its noise variance is exactly reg_covar after any number of
    # iterations (it would be n_iter * reg_covar if added to the carried value).
    rng = np.random.default_rng(5)
    x = rng.normal(size=(200, 5)) @ rng.normal(size=(5, 5))
    x[:, 3] = 2.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        mfa = MFA(1, 2, reg_covar=1e-3, tol=0.0, max_iter=50).fit(x)
    # tol=0 stops once the bound no longer rises (ECME gets there in a few
    # iterations); compounding would leave n_iter_ * reg_covar.
    assert mfa.n_iter_ >= 2
    np.testing.assert_allclose(mfa.noise_variance_[0, 3], 1e-3, rtol=1e-9)
    assert np.isfinite(mfa.score(x))


def test_warm_start_continues_the_previous_fit():
    rng = np.random.default_rng(6)
    x, _ = _mfa_sample(rng, 300, 2, 6, 2, spread=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        once = MFA(2, 2, tol=0.0, max_iter=30, random_state=0).fit(x)
        twice = MFA(2, 2, tol=0.0, max_iter=10, random_state=0, warm_start=True)
        twice.fit(x)
        twice.set_params(max_iter=20).fit(x)
    np.testing.assert_allclose(twice.means_, once.means_, rtol=1e-10)
    np.testing.assert_allclose(twice.covariances_, once.covariances_, rtol=1e-10)
    with pytest.raises(ValueError, match="warm_start"):
        twice.set_params(n_factors=3).fit(x)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"n_factors": 0}, "n_factors must be >= 1"),
        ({"n_factors": 4}, "n_factors=4 must be smaller than n_features=4"),
        ({"n_factors": 5}, "n_factors=5 must be smaller than n_features=4"),
        ({"n_factors": 1.5}, "n_factors must be an integer"),
        ({"noise": "full"}, "noise must be one of"),
        ({"reg_covar": -1.0}, "reg_covar must be a finite non-negative"),
        ({"n_components": 0}, "n_components must be >= 1"),
    ],
)
def test_bad_parameters_are_refused(params, match):
    x = np.random.default_rng(7).normal(size=(20, 4))
    with pytest.raises(ValueError, match=match):
        MFA(**params).fit(x)


def test_n_factors_counts_the_joint_columns():
    rng = np.random.default_rng(8)
    x, y = rng.normal(size=(30, 2)), rng.normal(size=(30, 2))
    MFA(1, 3).fit(x, y)  # D = 4 joint columns
    with pytest.raises(ValueError, match="n_features=4"):
        MFA(1, 4).fit(x, y)


def test_nan_input_is_refused():
    x = np.random.default_rng(9).normal(size=(20, 4))
    x[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        MFA(1, 2).fit(x)


def test_pipeline_into_lqr_impedance():
    # covariances_ are full matrices, so the GMR rows feed LQRImpedance unchanged.
    rng = np.random.default_rng(10)
    t = np.linspace(0, 1, 300)
    y = np.column_stack([np.sin(np.pi * t), np.cos(np.pi * t), t**2])
    y += 0.03 * rng.normal(size=y.shape)
    pipe = make_pipeline(MFA(3, 2, init_params="time"), LQRImpedance())
    out = pipe.fit(t[:, None], y).transform(t[:20, None])
    mfa = pipe[0]
    expected = LQRImpedance().fit_transform(mfa.transform(t[:20, None]))
    np.testing.assert_allclose(out, expected, rtol=1e-12)
    assert np.isfinite(out).all()


@pytest.mark.parametrize("noise", ["diagonal", "isotropic"])
def test_translation_far_from_the_origin_changes_nothing(noise):
    # Shifting the data by 1e6 shifts the means and leaves the fit and the
    # log-likelihood unchanged: residuals are formed per component before squaring.
    # (A well-posed model: every uniqueness above 0.07. Where one goes to its
    # bound, the likelihood is flat along it and round-off moves the fit.)
    rng = np.random.default_rng(11)
    x, _ = _mfa_sample(rng, 400, 2, 6, 2)
    near = MFA(2, 2, noise=noise, random_state=0).fit(x)
    far = MFA(2, 2, noise=noise, random_state=0).fit(x + 1e6)
    assert near.n_iter_ == far.n_iter_
    assert abs(near.score(x) - far.score(x + 1e6)) < 1e-9 * abs(near.score(x))
    np.testing.assert_allclose(far.means_ - 1e6, near.means_, atol=1e-8)
    # The M-step's L-BFGS-B search takes discrete decisions (line-search steps,
    # its stopping test) that round-off can flip; the fit is then determined to
    # the precision of the stopping rule in its flat directions: measured 5e-6
    # relative on the covariances (the log-likelihood agrees to 1e-11).
    scale = np.abs(near.covariances_).max()
    np.testing.assert_allclose(
        far.covariances_, near.covariances_, rtol=1e-4, atol=1e-4 * scale
    )


# --------------------------------------------------------------------------
# The ECME M-step: convergence, monotonicity, scale
# --------------------------------------------------------------------------


def _breast_cancer():
    x = load_breast_cancer().data
    return (x - x.mean(0)) / x.std(0)


def test_one_component_reaches_factor_analysis_on_real_data():
    # Standardized breast-cancer data (569 x 30), 5 factors: a Heywood case (a
    # uniqueness goes to 0), where plain EM crawls. FactorAnalysis increases its
    # likelihood at every iteration, so beating its 1,000th iterate by a margin
    # and satisfying the maximum-likelihood equations proves convergence.
    x = _breast_cancer()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        fa = FactorAnalysis(5, svd_method="lapack", max_iter=1000, tol=1e-10).fit(x)
        mfa = MFA(1, 5, reg_covar=0.0, max_iter=5000, tol=1e-10).fit(x)
    # Measured: MFA 9.2e-4 above FactorAnalysis' 1,000th iterate (and 1.6e-4
    # above its 5,000th, benchmarks/bench_mfa.py).
    assert mfa.score(x) > fa.score(x) + 5e-4
    # Maximum-likelihood equations of factor analysis (Joreskog 1967): with
    # S the scatter and Sigma = L L^T + Psi, S Sigma^{-1} L = L, and
    # diag(Sigma) = diag(S) wherever the uniqueness is above its bound.
    scatter = np.cov(x.T, bias=True)
    lam, psi = mfa.loadings_[0], mfa.noise_variance_[0]
    sigma = mfa.covariances_[0]
    np.testing.assert_allclose(
        scatter @ np.linalg.solve(sigma, lam), lam, atol=1e-5 * np.abs(lam).max()
    )
    free = psi > 1.01e-6 * np.diag(scatter)
    assert free.sum() >= 28
    np.testing.assert_allclose(np.diag(sigma)[free], np.diag(scatter)[free], rtol=5e-5)


def test_em_lower_bound_is_monotone():
    # One EM iteration per warm-started fit: lower_bound_ is the log-likelihood
    # before each M-step, so the sequence must never decrease (reg_covar=0: the
    # exact likelihood; a well-posed model, no uniqueness at its bound).
    rng = np.random.default_rng(12)
    x, _ = _mfa_sample(rng, 400, 3, 8, 2, spread=1.0)
    for noise in ("diagonal", "isotropic"):
        mfa = MFA(3, 2, noise=noise, reg_covar=0.0, max_iter=1, tol=0.0)
        mfa.set_params(warm_start=True, random_state=0)
        bounds = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            for _ in range(25):
                bounds.append(mfa.fit(x).lower_bound_)
        steps = np.diff(bounds)
        assert (steps >= -1e-12 * abs(bounds[-1])).all(), steps.min()
        assert steps[0] > 0


class _OneEMStepMFA(MFA):
    """MFA with the previous M-step: one EM step on the factors (the data path)."""

    _m_step_kernel = staticmethod(_lowrank.em_step)


def test_ecme_needs_fewer_iterations_than_em():
    # Same data, same k-means start: the ECME M-step reaches at least the EM's
    # final log-likelihood in at most a third of its iterations (measured 5
    # against 40, ending 0.018 nats / sample higher).
    rng = np.random.default_rng(13)
    x, _ = _mfa_sample(rng, 1000, 3, 20, 3, spread=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        em = _OneEMStepMFA(3, 3, random_state=0, max_iter=500).fit(x)
    ecme = MFA(3, 3, random_state=0, max_iter=500).fit(x)
    assert ecme.converged_
    assert ecme.n_iter_ <= em.n_iter_ / 3
    assert ecme.score(x) >= em.score(x) - 1e-3


@pytest.mark.parametrize("factor", [1e-150, 1e150])
def test_huge_and_tiny_outputs_fit_the_scaled_model(factor):
    # Factor analysis is equivariant under feature scaling: fitting [t, c y]
    # gives the model of [t, y] with the y rows of the loadings times c and the
    # y noise times c^2 (reg_covar=0, and a random start that ignores scale).
    # A well-posed model (every uniqueness above 0.06) keeps the fit determined.
    rng = np.random.default_rng(14)
    x, _ = _mfa_sample(rng, 400, 2, 8, 2)
    t, y = x[:, :2], x[:, 2:]
    params = dict(reg_covar=0.0, init_params="random", random_state=0, tol=1e-8)
    ref = MFA(2, 2, **params).fit(t, y)
    big = MFA(2, 2, **params).fit(t, y * factor)
    c = np.r_[1.0, 1.0, np.full(6, factor)]
    assert big.n_iter_ == ref.n_iter_
    assert np.isfinite(big.covariances_).all()
    np.testing.assert_allclose(big.means_, ref.means_ * c, rtol=1e-8)
    # As in the translation test, round-off can flip the discrete decisions of
    # the M-step's search: the parameters agree to the precision of the
    # stopping rule (measured 5e-5 on the noise, 6e-6 on the covariances), the
    # log-likelihood to 1e-12 relative.
    np.testing.assert_allclose(
        big.noise_variance_, ref.noise_variance_ * c**2, rtol=1e-3
    )
    scaled = big.covariances_ / np.outer(c, c)
    atol = 1e-4 * np.abs(ref.covariances_).max()
    np.testing.assert_allclose(scaled, ref.covariances_, rtol=1e-4, atol=atol)
    shift = 6 * np.log(factor)
    score = big.score(t, y * factor) + shift
    assert abs(score - ref.score(t, y)) < 1e-9 * abs(ref.score(t, y))
    mean, cov = big.predict(t[:5], return_cov=True)
    ref_mean, ref_cov = ref.predict(t[:5], return_cov=True)
    assert np.isfinite(mean).all() and np.isfinite(cov).all()
    np.testing.assert_allclose(mean / factor, ref_mean, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(cov / factor**2, ref_cov, rtol=1e-3)


@pytest.mark.parametrize("factor", [1e-150, 1e150])
def test_isotropic_model_scales_with_the_data(factor):
    rng = np.random.default_rng(14)
    x, _ = _mfa_sample(rng, 400, 2, 8, 2)
    params = dict(noise="isotropic", reg_covar=0.0, init_params="random", tol=1e-8)
    ref = MFA(2, 2, random_state=0, **params).fit(x)
    big = MFA(2, 2, random_state=0, **params).fit(x * factor)
    assert big.n_iter_ == ref.n_iter_
    np.testing.assert_allclose(big.means_, ref.means_ * factor, rtol=1e-8)
    np.testing.assert_allclose(
        big.noise_variance_, ref.noise_variance_ * factor**2, rtol=1e-8
    )
    np.testing.assert_allclose(
        big.covariances_ / factor**2, ref.covariances_, rtol=1e-6
    )
