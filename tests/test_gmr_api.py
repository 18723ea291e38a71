"""GMM.marginalize and condition(...).to_gmm against gmr and brute-force densities."""

import warnings

import numpy as np
import pytest
from gmr import GMM as GmrGMM
from gmr import MVN
from scipy import integrate
from scipy.stats import multivariate_normal
from sklearn.exceptions import ConvergenceWarning

from skpbd.mixture import GMM, MFA, TPGMM, WrappedGMM

COVARIANCE_TYPES = ("full", "diag", "tied", "spherical")


@pytest.fixture(scope="module")
def joint():
    rng = np.random.default_rng(0)
    a = np.array([[1.0, 0.6, -0.3], [0.0, 1.0, 0.5], [0.0, 0.0, 0.7]])
    Z = np.r_[rng.normal(size=(200, 3)) @ a, rng.normal(size=(200, 3)) @ a.T + 2.5]
    return Z


def _fitted(Z):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        models = [
            GMM(3, covariance_type=c, random_state=0).fit(Z) for c in COVARIANCE_TYPES
        ]
        models.append(MFA(2, n_factors=1, random_state=0).fit(Z))
        models.append(GMM(2, random_state=0).fit(Z[:, :1], Z[:, 1:]))  # with outputs
    return models


def _joint_pdf(model, z):
    """The joint density, straight from scipy (independent of skpbd's log-pdf)."""
    return sum(
        w * multivariate_normal(m, c).pdf(z)
        for w, m, c in zip(
            model.weights_, model.means_, model.covariances_, strict=True
        )
    )


def test_marginal_matches_the_joint_density_integrated(joint):
    # Keep columns [2, 0]; integrate the joint pdf over column 1 numerically.
    points = np.array([[0.3, -0.4], [2.0, 2.5], [-1.0, 1.2], [4.0, 3.0]])
    for model in _fitted(joint):
        marginal = model.marginalize([2, 0])
        assert isinstance(marginal, GMM) and marginal.n_features_in_ == 2
        got = np.exp(marginal.score_samples(points))
        for p, value in zip(points, got, strict=True):
            want, err = integrate.quad(
                lambda u, p=p, m=model: _joint_pdf(m, np.array([p[1], u, p[0]])),
                -np.inf,
                np.inf,
                epsabs=0.0,
                epsrel=1e-13,
                limit=200,
            )
            assert err < 1e-11 * want
            np.testing.assert_allclose(value, want, rtol=1e-9)


def test_marginal_matches_gmr(joint):
    for model in _fitted(joint):
        for keep in ([1], [2, 0], [0, 1, 2]):
            marginal = model.marginalize(keep)
            for k in range(model.n_components):
                mvn = MVN(mean=model.means_[k], covariance=model.covariances_[k])
                theirs = mvn.marginalize(np.array(keep))
                np.testing.assert_allclose(
                    marginal.means_[k], theirs.mean, rtol=1e-10, atol=1e-12
                )
                np.testing.assert_allclose(
                    marginal.covariances_[k], theirs.covariance, rtol=1e-10, atol=1e-12
                )
            np.testing.assert_array_equal(marginal.weights_, model.weights_)


def test_marginal_keeps_names_and_settings(joint):
    import pandas as pd

    frame = pd.DataFrame(joint, columns=["a", "b", "c"])
    gmm = GMM(2, random_state=3, reg_covar=1e-5).fit(frame[["a"]], frame[["b", "c"]])
    marginal = gmm.marginalize(["c", "a"])
    assert list(marginal.feature_names_in_) == ["c", "a"]
    assert marginal.random_state == 3 and marginal.reg_covar == 1e-5
    np.testing.assert_allclose(
        marginal.score_samples(frame[["c", "a"]]),
        GMM.from_parameters(
            gmm.weights_,
            gmm.means_[:, [2, 0]],
            gmm.covariances_[:, [2, 0]][:, :, [2, 0]],
        ).score_samples(joint[:, [2, 0]]),
        rtol=1e-12,
    )
    with pytest.raises(ValueError, match="distinct"):
        gmm.marginalize([0, 0])


def test_condition_to_gmm_matches_gmr(joint):
    for model in _fitted(joint):
        gmr = GmrGMM(
            n_components=model.n_components,
            priors=model.weights_,
            means=model.means_,
            covariances=model.covariances_,
        )
        x_in = np.array([[0.2, -0.1], [2.2, 3.0], [8.0, -5.0]])
        cond = model.condition(x_in, [2, 0], [1])
        for n, x in enumerate(x_in):
            theirs = gmr.condition(np.array([2, 0]), x)
            mine = cond.to_gmm(n)
            assert mine.n_features_in_ == 1 and not mine.n_outputs_
            np.testing.assert_allclose(
                mine.weights_, theirs.priors, rtol=1e-10, atol=1e-300
            )
            np.testing.assert_allclose(
                mine.means_, theirs.means, rtol=1e-10, atol=1e-12
            )
            np.testing.assert_allclose(
                mine.covariances_, theirs.covariances, rtol=1e-10
            )
            grid = np.linspace(-3, 6, 7)[:, None]
            np.testing.assert_allclose(
                np.exp(mine.score_samples(grid)),
                theirs.to_probability_density(grid),
                rtol=1e-10,
            )
            # the moment-matched summary is the mixture's mean and covariance
            mvn = theirs.to_mvn()
            np.testing.assert_allclose(cond.mean[n], mvn.mean, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(cond.covariance[n], mvn.covariance, rtol=1e-10)


def test_conditional_gmm_samples_and_defaults(joint):
    gmm = GMM(3, random_state=0).fit(joint)
    cond = gmm.condition([[0.0], [1.0]], [0])
    last = cond.to_gmm(-1, random_state=7)
    np.testing.assert_array_equal(last.means_, cond.means[1])
    Z, labels = last.sample(4000)
    assert Z.shape == (4000, 2)
    # The sample mean estimates the moment-matched mean (4 standard errors).
    se = np.sqrt(np.diag(cond.covariance[1]) / 4000)
    assert (np.abs(Z.mean(axis=0) - cond.mean[1]) < 4 * se).all()
    with pytest.raises(ValueError, match="query"):
        cond.to_gmm(2)


def test_marginalize_needs_joint_gaussians():
    rng = np.random.default_rng(1)
    X = rng.uniform(size=(60, 1))
    y = np.stack([rng.normal(size=(60, 2))] * 2, axis=1)
    tp = TPGMM(2, random_state=0).fit(X, y)
    with pytest.raises(TypeError, match="to_gmm"):
        tp.marginalize([0])


def test_wrapped_marginal_integrates_the_wrapped_density():
    rng = np.random.default_rng(2)
    phase = rng.uniform(0, 2 * np.pi, 400)
    Z = np.c_[phase, np.sin(phase) + 0.1 * rng.normal(size=400), rng.normal(size=400)]
    model = WrappedGMM(3, period=[2 * np.pi, None, None], n_tiles=2, random_state=0)
    model.fit(Z)
    # Keep the phase and column 2: integrate the wrapped density over column 1.
    marginal = model.marginalize([0, 2])
    assert isinstance(marginal, WrappedGMM)
    np.testing.assert_array_equal(marginal.period_, [2 * np.pi, 0.0])
    for p in ([0.1, 0.0], [3.0, 1.0], [6.2, -0.5]):
        want, _ = integrate.quad(
            lambda u, p=p: np.exp(model.score_samples([[p[0], u, p[1]]]))[0],
            -np.inf,
            np.inf,
            epsabs=0.0,
            epsrel=1e-12,
            limit=200,
        )
        np.testing.assert_allclose(
            np.exp(marginal.score_samples([p]))[0], want, rtol=1e-9
        )
    # Keeping only non-periodic columns integrates the phase over one period
    # (of the [phase, column 1] marginal, itself checked like [0, 2] above).
    pair = model.marginalize([0, 1])
    plain = model.marginalize([1])
    assert type(plain) is GMM
    for u in (-0.5, 0.3):
        want, _ = integrate.quad(
            lambda v, u=u: np.exp(model.score_samples([[2.0, u, v]]))[0],
            -np.inf,
            np.inf,
            epsabs=0.0,
            epsrel=1e-12,
            limit=200,
        )
        np.testing.assert_allclose(
            np.exp(pair.score_samples([[2.0, u]]))[0], want, rtol=1e-9
        )
        want, _ = integrate.quad(
            lambda t, u=u: np.exp(pair.score_samples([[t, u]]))[0],
            0.0,
            2 * np.pi,
            epsabs=0.0,
            epsrel=1e-12,
            limit=200,
        )
        np.testing.assert_allclose(
            np.exp(plain.score_samples([[u]]))[0], want, rtol=1e-9
        )


def test_condition_terms_follow_the_parameters(joint):
    # condition() caches its terms per split; a refit or an edited parameter
    # must not return the old answer.
    gmm = GMM(2, random_state=0).fit(joint)
    first = gmm.condition([[0.5]], [0]).mean
    gmm.means_[:, 1] += 1.0  # in place
    moved = gmm.condition([[0.5]], [0]).mean
    fresh = GMM.from_parameters(gmm.weights_, gmm.means_, gmm.covariances_)
    np.testing.assert_array_equal(moved, fresh.condition([[0.5]], [0]).mean)
    np.testing.assert_allclose(moved[0, 0] - first[0, 0], 1.0, rtol=1e-12)
    gmm.fit(joint[::-1] + 3.0)
    refit = GMM.from_parameters(gmm.weights_, gmm.means_, gmm.covariances_)
    np.testing.assert_array_equal(
        gmm.condition([[0.5]], [0]).mean, refit.condition([[0.5]], [0]).mean
    )
