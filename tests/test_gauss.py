"""Batched Gaussian algebra against scipy and closed-form oracles."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from skpbd import _gauss


def random_spd(rng, *shape, d=3, scale=1.0):
    a = rng.normal(size=(*shape, d, d))
    return scale * (a @ np.swapaxes(a, -1, -2) + d * np.eye(d))


def test_log_pdf_matches_scipy_batched():
    rng = np.random.default_rng(0)
    means = rng.normal(size=(4, 3))
    covs = random_spd(rng, 4)
    x = rng.normal(size=(4, 7, 3))
    got = _gauss.log_pdf(x, means, covs)
    want = np.array(
        [multivariate_normal(means[k], covs[k]).logpdf(x[k]) for k in range(4)]
    )
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_cholesky_refuses_non_spd_and_nan():
    with pytest.raises(ValueError, match="positive definite"):
        _gauss.cholesky(np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="NaN"):
        _gauss.cholesky(np.array([[np.nan, 0.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="square"):
        _gauss.cholesky(np.ones((2, 3)))


def test_cholesky_reg_is_tikhonov():
    # A singular matrix becomes factorizable once rho I is added (eq. 2.1.2).
    s = np.ones((2, 2))
    chol = _gauss.cholesky(s, reg=1e-3)
    np.testing.assert_allclose(chol @ chol.T, s + 1e-3 * np.eye(2), rtol=1e-13)


def test_inv_cholesky_and_log_det():
    rng = np.random.default_rng(1)
    covs = random_spd(rng, 5, d=4)
    chol = _gauss.cholesky(covs)
    inv_l = _gauss.inv_cholesky(chol)
    np.testing.assert_allclose(
        inv_l @ chol, np.broadcast_to(np.eye(4), covs.shape), atol=1e-13
    )
    np.testing.assert_allclose(
        _gauss.log_det_from_cholesky(chol), np.linalg.slogdet(covs)[1], rtol=1e-12
    )


def test_regression_equals_precision_form():
    # Independent oracle: conditioning through the joint precision matrix,
    # Sigma_{O|I} = Lambda_OO^{-1},
    # mu_{O|I} = mu_O - Lambda_OO^{-1} Lambda_OI (x - mu_I).
    rng = np.random.default_rng(2)
    mean = rng.normal(size=(3, 5))
    cov = random_spd(rng, 3, d=5)
    in_idx, out_idx = [0, 3], [1, 2, 4]
    x_in = rng.normal(size=(3, 6, 2))
    a, b, got_cov, _ = _gauss.regression(mean, cov, in_idx, out_idx)
    got_mean = x_in @ np.swapaxes(a, -1, -2) + b[:, None, :]  # eq. 3.0.3
    for k in range(3):
        lam = np.linalg.inv(cov[k])
        l_oo = lam[np.ix_(out_idx, out_idx)]
        l_oi = lam[np.ix_(out_idx, in_idx)]
        want_cov = np.linalg.inv(l_oo)
        want_mean = (
            mean[k, out_idx] - (want_cov @ l_oi @ (x_in[k] - mean[k, in_idx]).T).T
        )
        np.testing.assert_allclose(got_cov[k], want_cov, rtol=1e-10)
        np.testing.assert_allclose(got_mean[k], want_mean, rtol=1e-10, atol=1e-12)


def product_of(means, covs):
    """Mean and covariance of the product of the Gaussians on the second-last
    axis of ``means`` (eq. 6.0.6): their whitening maps stacked, factorized."""
    d = means.shape[-1]
    inv_l = _gauss.inv_cholesky(_gauss.cholesky(covs))
    maps = _gauss.whitening_map(means, inv_l)  # (..., P, D, D + 1)
    stacked = maps.reshape(maps.shape[:-3] + (-1, d + 1))
    factor = _gauss.information_factor(stacked)
    neg_inv_t = factor[..., d + 1 :, :]  # -L^{-T}
    return (neg_inv_t @ factor[..., d, :, None])[..., 0], neg_inv_t @ np.swapaxes(
        neg_inv_t, -1, -2
    )


def test_information_factor_is_proportional_to_density_product():
    rng = np.random.default_rng(3)
    means = rng.normal(size=(3, 2))
    covs = random_spd(rng, 3, d=2)
    mean, cov = product_of(means, covs)
    x = rng.normal(size=(50, 2)) * 2
    log_prod = sum(multivariate_normal(means[p], covs[p]).logpdf(x) for p in range(3))
    diff = log_prod - multivariate_normal(mean, cov).logpdf(x)
    # The ratio of the two densities must not depend on x.
    assert np.ptp(diff) < 1e-10


def test_information_factor_batched_over_leading_axes():
    rng = np.random.default_rng(4)
    means = rng.normal(size=(6, 2, 3))  # (N, P, D)
    covs = random_spd(rng, 6, 2)  # (N, P, D, D)
    mean, cov = product_of(means, covs)
    for n in range(6):
        m1, c1 = product_of(means[n], covs[n])
        np.testing.assert_allclose(mean[n], m1, rtol=1e-12)
        np.testing.assert_allclose(cov[n], c1, rtol=1e-12)


def test_whitening_map_of_an_image_changes_density_by_jacobian():
    # Pushed through y = A x + b, the Gaussian's whitening map is W G^{-1}
    # (eq. 6.0.5, G = [[A, b], [0, 1]]); its density is the original one at
    # x = A^{-1} (y - b), divided by |det A|.
    rng = np.random.default_rng(5)
    mean = rng.normal(size=3)
    cov = random_spd(rng, d=3)
    a = rng.normal(size=(3, 3)) + 3 * np.eye(3)  # non-orthogonal, invertible
    b = rng.normal(size=3)
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = a, b
    w = _gauss.whitening_map(mean, _gauss.inv_cholesky(_gauss.cholesky(cov)))
    w_image = w @ np.linalg.inv(g)
    y = rng.normal(size=(10, 3))
    z = np.c_[y, np.ones(10)] @ w_image.T  # standard normal coordinates
    log_det = np.linalg.slogdet(w_image[:, :3])[1]  # log |W_x A^{-1}|
    lhs = -0.5 * (z * z).sum(axis=1) - 1.5 * np.log(2 * np.pi) + log_det
    x = np.linalg.solve(a, (y - b).T).T
    rhs = multivariate_normal(mean, cov).logpdf(x) - np.log(abs(np.linalg.det(a)))
    np.testing.assert_allclose(lhs, rhs, rtol=1e-10)


def test_eigenvalue_floor_and_tikhonov():
    rng = np.random.default_rng(6)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    cov = (q * np.array([1e-8, 0.5, 2.0])) @ q.T
    floored = _gauss.eigenvalue_floor(cov, 0.1)
    np.testing.assert_allclose(np.linalg.eigvalsh(floored), [0.1, 0.5, 2.0], rtol=1e-10)
    # Eigenvectors are kept (eq. 2.1.1): q^T S q is diagonal.
    rotated = q.T @ floored @ q
    np.testing.assert_allclose(rotated - np.diag(np.diag(rotated)), 0, atol=1e-12)
    np.testing.assert_allclose(
        np.linalg.eigvalsh(_gauss.tikhonov(cov, 0.1)),
        [0.1 + 1e-8, 0.6, 2.1],
        rtol=1e-10,
    )


@pytest.mark.parametrize("scale", [1.0, 1e-250, 1e250])
def test_information_factor_of_one_gaussian_recovers_it(scale):
    """One Gaussian's whitening map, factorized, gives back its precision, mean and
    covariance (checked with numpy's inverse): no least-squares residual (the
    pivot guard), and covariances beyond the augmented rows' scale (1e250) or
    below it (1e-250) through the separate calls."""
    rng = np.random.default_rng(7)
    d = 4
    cov = random_spd(rng, 3, d=d) * scale
    mean = rng.normal(size=(3, d)) * np.sqrt(scale)
    inv_chol = np.linalg.inv(np.linalg.cholesky(cov))
    factor = _gauss.information_factor(_gauss.whitening_map(mean, inv_chol))
    assert factor.shape == (3, 2 * d + 1, d)
    chol, inv_t = factor[:, :d], -factor[:, d + 1 :]
    tol = 1e-10
    np.testing.assert_allclose(
        chol @ np.swapaxes(chol, -1, -2), np.linalg.inv(cov), rtol=tol, atol=0
    )
    np.testing.assert_allclose(
        np.swapaxes(chol, -1, -2) @ inv_t,
        np.broadcast_to(np.eye(d), cov.shape),
        rtol=0,
        atol=tol,
    )
    np.testing.assert_allclose(inv_t @ np.swapaxes(inv_t, -1, -2), cov, rtol=tol)
    got_mean = -(inv_t @ factor[:, d, :, None])[..., 0]
    np.testing.assert_allclose(got_mean, mean, rtol=tol, atol=0)


def test_information_factor_refuses_what_it_cannot_represent():
    rng = np.random.default_rng(8)
    cov = random_spd(rng, 2, d=3)
    rows = _gauss.whitening_map(
        rng.normal(size=(2, 3)), np.linalg.inv(np.linalg.cholesky(cov))
    )
    for bad in (
        rows * 1e200,
        rows * 1e-200,
        np.where(rows == rows.max(), np.nan, rows),
    ):
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            with pytest.raises(ValueError, match="product of Gaussians"):
                _gauss.information_factor(bad)


def test_information_factor_with_the_guard_in_its_rows():
    """A row [0, ..., 0, sqrt(PIVOT_GUARD)] appended by the caller (guarded)
    stands for the guard information_factor adds itself: the same factor."""
    rng = np.random.default_rng(9)
    means = rng.normal(size=(4, 3, 2))
    covs = random_spd(rng, 4, 3, d=2)
    maps = _gauss.whitening_map(means, _gauss.inv_cholesky(_gauss.cholesky(covs)))
    rows = maps.reshape(4, 6, 3)
    guard = np.zeros((4, 1, 3))
    guard[..., 2] = np.sqrt(_gauss.PIVOT_GUARD)
    own = _gauss.information_factor(rows)
    given = _gauss.information_factor(
        np.concatenate([rows, guard], axis=1), guarded=True
    )
    np.testing.assert_allclose(given, own, rtol=1e-14, atol=0)
    assert np.sqrt(_gauss.PIVOT_GUARD) ** 2 == _gauss.PIVOT_GUARD  # added exactly
