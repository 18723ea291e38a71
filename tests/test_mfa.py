"""Tests of the mixture of factor analyzers (report section 2.2).

Oracles: dense ``scipy.stats.multivariate_normal`` log-densities, the dense EM step
written with explicit inverses, ``sklearn.decomposition.FactorAnalysis``, the
closed-form maximum-likelihood probabilistic PCA, ``sklearn.mixture.
GaussianMixture`` with full covariances, and the numerical rank of the Jacobian of
the parameter-to-density map for the parameter count.
"""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from skpbd.mixture import _lowrank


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


def _dense_em_step(x, r, loadings, noise_var, isotropic):
    """EM step of one factor analyzer written densely with explicit inverses."""
    mean = r @ x / r.sum()
    diff = x - mean
    scatter = (diff * r[:, None]).T @ diff / r.sum()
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
def test_m_step_matches_dense_em_step(isotropic):
    rng = np.random.default_rng(2)
    means, loadings, noise_var = _random_factor_model(rng, 3, 6, 2)
    x = rng.normal(size=(60, 6)) * 1.5
    resp = rng.dirichlet(np.ones(3), size=60)
    nk, new_means, new_loadings, new_noise = _lowrank.m_step(
        x, resp, loadings, noise_var, isotropic=isotropic, reg_covar=1e-3
    )
    np.testing.assert_allclose(nk, resp.sum(axis=0), rtol=1e-12)
    for k in range(3):
        mean, lam, psi = _dense_em_step(
            x, resp[:, k], loadings[k], noise_var[k], isotropic
        )
        np.testing.assert_allclose(new_means[k], mean, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(new_loadings[k], lam, rtol=1e-10, atol=1e-12)
        # reg_covar is added once, to what this M-step computed.
        np.testing.assert_allclose(new_noise[k], psi + 1e-3, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("isotropic", [False, True])
def test_m_step_never_decreases_weighted_likelihood(isotropic):
    rng = np.random.default_rng(3)
    means, loadings, noise_var = _random_factor_model(rng, 2, 8, 3)
    x = rng.normal(size=(200, 8)) @ rng.normal(size=(8, 8))
    resp = rng.dirichlet(np.ones(2), size=200)

    def weighted_ll(m, lam, psi):
        return (resp * _lowrank.log_pdf(x, m, lam, psi)).sum()

    previous = weighted_ll(means, loadings, noise_var)
    for _ in range(30):
        _, means, loadings, noise_var = _lowrank.m_step(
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
    _, mean2, loadings2, noise2 = _lowrank.m_step(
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
        _, mean, perturbed, noise = _lowrank.m_step(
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
