"""The wrapped lattice spans the periodic columns only (issue 11, family 2).

Before: ``WrappedGMM(2).fit(np.random.randn(100, 33))`` raised RuntimeError
(meshgrid over every column) and 65 columns numpy's dimension error.
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from skpbd.mixture import GMM, WrappedGMM
from skpbd.mixture._wrapped_density import lattice

TWO_PI = 2.0 * np.pi


def test_lattice_is_the_product_grid_of_the_periodic_columns():
    period = np.array([0.0, 2.0, 0.0, 0.0, 5.0, 3.0])
    v = lattice(period, 2)
    steps = [0, -1, 1, -2, 2]  # nearest first, as the zero offset comes first
    ref = [
        [0.0, a * 2.0, 0.0, 0.0, b * 5.0, c * 3.0]
        for a, b, c in itertools.product(steps, steps, steps)
    ]
    np.testing.assert_array_equal(v, np.array(ref))


@pytest.mark.parametrize("n_columns", [33, 65, 200])
def test_many_non_periodic_columns_give_one_offset(n_columns):
    assert lattice(np.zeros(n_columns), 3).shape == (1, n_columns)
    # Many periodic columns with no neighbouring tiles: the nearest image only.
    period = np.full(n_columns, TWO_PI)
    np.testing.assert_array_equal(lattice(period, 0), np.zeros((1, n_columns)))


@pytest.mark.parametrize("n_columns", [33, 65])
def test_wrapped_gmm_without_periods_fits_any_width_as_a_gmm(n_columns):
    X = np.random.default_rng(0).normal(size=(100, n_columns))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # few samples for the width: may not converge
        wrapped = WrappedGMM(2, random_state=0).fit(X)
        plain = GMM(2, random_state=0).fit(X)
    np.testing.assert_array_equal(wrapped.means_, plain.means_)
    np.testing.assert_array_equal(wrapped.covariances_, plain.covariances_)
    assert np.isfinite(wrapped.score_samples(X)).all()


def test_one_periodic_column_among_forty_matches_the_brute_force_density():
    rng = np.random.default_rng(1)
    n, d = 300, 40
    Z = rng.normal(size=(n, d))
    Z[:, 0] = np.mod(
        0.8 * rng.normal(size=n) + np.where(rng.random(n) < 0.5, 0, 3), TWO_PI
    )
    period = [TWO_PI] + [None] * (d - 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = WrappedGMM(2, period=period, n_tiles=2, random_state=0).fit(
            Z[:, :1], Z[:, 1:]
        )
    assert model.lattice_.shape == (5, d)
    # Oracle: sum of the Gaussian over the 5 images of the periodic column around
    # the nearest one, each by scipy.
    diff = Z[:, :1] - model.means_[:, 0][None]
    nearest = Z[:, 0][:, None] - TWO_PI * np.rint(diff / TWO_PI)  # (N, K)
    log_terms = []
    for k in range(2):
        for m in (-2, -1, 0, 1, 2):
            image = Z.copy()
            image[:, 0] = nearest[:, k] - m * TWO_PI
            log_terms.append(
                np.log(model.weights_[k])
                + multivariate_normal(model.means_[k], model.covariances_[k]).logpdf(
                    image
                )
            )
    ref = logsumexp(np.array(log_terms), axis=0)
    got = model.score_samples(Z[:, :1], Z[:, 1:])
    # Log-densities of 40 columns are about -55 +- 10, far from 0: relative.
    np.testing.assert_allclose(got, ref, rtol=1e-10)
    mean, cov = model.predict(Z[:5, :1], return_cov=True)
    assert mean.shape == (5, d - 1) and cov.shape == (5, d - 1, d - 1)
    assert np.isfinite(mean).all() and np.isfinite(cov).all()
