"""Tests of the low-overhead factorizations of skpbd._gauss (augmented Cholesky)."""

import numpy as np
import pytest
from scipy import linalg

from skpbd import _gauss


def _spd(rng, shape, d, scale=1.0):
    m = rng.normal(size=shape + (d, d))
    return scale * (m @ np.swapaxes(m, -1, -2) + 0.1 * np.eye(d))


@pytest.mark.parametrize("d", [1, 2, 3, 5])
@pytest.mark.parametrize("shape", [(), (4,), (3, 2)])
def test_cholesky_with_inverse_matches_scipy(d, shape):
    rng = np.random.default_rng(d)
    cov = _spd(rng, shape, d)
    chol, inv_t, log_det = _gauss.cholesky_with_inverse(cov)
    assert chol.shape == cov.shape and inv_t.shape == cov.shape
    assert log_det.shape == shape
    for idx in np.ndindex(shape):
        expected = linalg.cholesky(cov[idx], lower=True)
        np.testing.assert_allclose(chol[idx], expected, rtol=1e-12, atol=1e-14)
        inv = linalg.solve_triangular(expected, np.eye(d), lower=True)
        np.testing.assert_allclose(inv_t[idx], inv.T, rtol=1e-11, atol=1e-13)
        sign, logdet = np.linalg.slogdet(cov[idx])
        assert sign == 1.0
        assert log_det[idx] == pytest.approx(logdet, rel=1e-12, abs=1e-12)


def test_inverse_factor_is_exactly_upper_triangular_and_whitens():
    rng = np.random.default_rng(0)
    cov = _spd(rng, (6,), 4)
    _, inv_t, _ = _gauss.cholesky_with_inverse(cov)
    below = np.tril(np.ones((4, 4), dtype=bool), -1)
    assert (inv_t[:, below] == 0.0).all()
    # U = L^{-T}: U U^T is the precision, U^T Sigma U the identity.
    np.testing.assert_allclose(
        inv_t @ np.swapaxes(inv_t, -1, -2), np.linalg.inv(cov), rtol=1e-9, atol=1e-10
    )
    np.testing.assert_allclose(
        np.swapaxes(inv_t, -1, -2) @ cov @ inv_t,
        np.broadcast_to(np.eye(4), cov.shape),
        atol=1e-12,
    )


@pytest.mark.parametrize("scale", [1e-12, 1e12])
def test_extreme_but_valid_scales(scale):
    """Tiny and huge covariances: still the exact factor and inverse factor."""
    rng = np.random.default_rng(1)
    cov = _spd(rng, (3,), 3, scale=scale)
    chol, inv_t, log_det = _gauss.cholesky_with_inverse(cov)
    expected = _gauss.cholesky(cov)
    np.testing.assert_allclose(chol, expected, rtol=1e-12)
    np.testing.assert_allclose(
        inv_t, np.swapaxes(_gauss.inv_cholesky(expected), -1, -2), rtol=1e-10
    )
    np.testing.assert_allclose(log_det, np.linalg.slogdet(cov)[1], rtol=1e-12)


def test_ill_conditioned_falls_back_to_the_same_answer():
    """A precision beyond the augmentation's margin (entries ~1e210) still works."""
    cov = np.diag([1e-210, 1.0])[None]
    chol, inv_t, log_det = _gauss.cholesky_with_inverse(cov)
    np.testing.assert_allclose(chol[0], np.diag([1e-105, 1.0]), rtol=1e-14)
    np.testing.assert_allclose(inv_t[0], np.diag([1e105, 1.0]), rtol=1e-14)
    assert log_det[0] == pytest.approx(np.log(1e-210), rel=1e-14)


def test_bad_matrices_raise_the_precise_error():
    not_pd = np.array([[[1.0, 2.0], [2.0, 1.0]]])
    with pytest.raises(ValueError, match="component covariance is not symmetric"):
        _gauss.cholesky_with_inverse(not_pd, name="component covariance")
    nan = np.eye(2)[None].copy()
    nan[0, 1, 0] = np.nan
    with pytest.raises(ValueError, match="contains NaN or infinite"):
        _gauss.cholesky_with_inverse(nan)
    inf = np.eye(2)[None].copy()
    inf[0, 1, 1] = np.inf
    with pytest.raises(ValueError, match="contains NaN or infinite"):
        _gauss.cholesky_with_inverse(inf)


def test_augmented_template_gives_leading_rows_of_the_inverse_transpose():
    """Cholesky of [[S, J^T], [J, c I]]: the block below L is J L^{-T}."""
    rng = np.random.default_rng(2)
    n, m = 5, 2
    s = _spd(rng, (), n)
    template = _gauss._augmented_template(n, m)
    assert not template.flags.writeable
    aug = template.copy()
    aug[:n, :n] = s
    factor = np.linalg.cholesky(aug)
    low = linalg.cholesky(s, lower=True)
    np.testing.assert_allclose(factor[:n, :n], low, rtol=1e-12)
    inv_t = linalg.solve_triangular(low, np.eye(n), lower=True).T
    np.testing.assert_allclose(factor[n:, :n], inv_t[:m], rtol=1e-11, atol=1e-14)
    assert _gauss._augmented_template(n, m) is template  # shared
    # J negated: the block below L is -J L^{-T}, L unchanged (bitwise).
    aug = _gauss._augmented_template(n, m, sign=-1.0).copy()
    aug[:n, :n] = s
    negated = np.linalg.cholesky(aug)
    np.testing.assert_array_equal(negated[:n, :n], factor[:n, :n])
    np.testing.assert_allclose(negated[n:, :n], -inv_t[:m], rtol=1e-11, atol=1e-14)
