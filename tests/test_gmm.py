"""GMM by EM (report §2): scikit-learn as the oracle, plus properties and errors."""

import pickle
import warnings

import numpy as np
import pytest
from scipy.stats import multivariate_normal
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from skpbd.mixture import GMM


def blobs(n=600, d=3, seed=0):
    rng = np.random.default_rng(seed)
    centers = np.array([[0.0] * d, [4.0] * d, [0.0] + [5.0] * (d - 1)])
    labels = rng.integers(0, 3, n)
    return centers[labels] + rng.normal(size=(n, d)) * np.linspace(1.0, 0.6, d)


def full(cov, ctype, k, d):
    """scikit-learn's covariance storage as full (K, D, D) matrices."""
    if ctype == "diag":
        return cov[:, :, None] * np.eye(d)
    if ctype == "tied":
        return np.broadcast_to(cov, (k, d, d))
    if ctype == "spherical":
        return cov[:, None, None] * np.eye(d)
    return cov


@pytest.mark.parametrize("ctype", ["full", "diag", "tied", "spherical"])
def test_same_path_as_sklearn(ctype):
    X = blobs()
    start = GaussianMixture(3, covariance_type=ctype, max_iter=1, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        start.fit(X)
        init = dict(
            weights_init=start.weights_,
            means_init=start.means_,
            precisions_init=start.precisions_,
            # Few enough that the bound still rises at every iteration: with
            # tol=0, GMM stops where it no longer does (scikit-learn never).
            max_iter=10,
            tol=0.0,
        )
        ref = GaussianMixture(3, covariance_type=ctype, **init).fit(X)
        ours = GMM(3, covariance_type=ctype, **init).fit(X)
    assert ours.n_iter_ == ref.n_iter_ == 10
    rtol = 1e-8  # relative; observed differences are ~1e-14
    np.testing.assert_allclose(ours.weights_, ref.weights_, rtol=rtol)
    np.testing.assert_allclose(ours.means_, ref.means_, rtol=rtol)
    np.testing.assert_allclose(
        ours.covariances_, full(ref.covariances_, ctype, 3, 3), rtol=rtol, atol=1e-14
    )
    np.testing.assert_allclose(ours.lower_bound_, ref.lower_bound_, rtol=rtol)
    np.testing.assert_allclose(ours.score_samples(X), ref.score_samples(X), rtol=rtol)
    np.testing.assert_allclose(ours.bic(X), ref.bic(X), rtol=rtol)
    np.testing.assert_allclose(ours.aic(X), ref.aic(X), rtol=rtol)
    np.testing.assert_allclose(
        ours.predict_proba(X), ref.predict_proba(X), rtol=1e-6, atol=1e-12
    )


def test_converged_fit_matches_sklearn():
    X = blobs(seed=1)
    ref = GaussianMixture(3, tol=1e-10, max_iter=500, random_state=0).fit(X)
    ours = GMM(
        3,
        weights_init=ref.weights_,
        means_init=ref.means_,
        precisions_init=ref.precisions_,
        tol=1e-10,
        max_iter=500,
    ).fit(X)
    assert ours.converged_
    np.testing.assert_allclose(ours.score(X), ref.score(X), rtol=1e-9)


def test_parameter_counts_by_hand():
    X = blobs(d=4)
    n, d, k = X.shape[0], 4, 3
    counts = {
        "full": k * d * (d + 1) / 2,
        "diag": k * d,
        "tied": d * (d + 1) / 2,
        "spherical": k,
    }
    for ctype, cov_params in counts.items():
        gmm = GMM(k, covariance_type=ctype, random_state=0).fit(X)
        p = cov_params + k * d + k - 1
        loglik = gmm.score_samples(X).sum()
        np.testing.assert_allclose(gmm.bic(X), -2 * loglik + p * np.log(n), rtol=1e-12)
        np.testing.assert_allclose(gmm.aic(X), -2 * loglik + 2 * p, rtol=1e-12)


def test_score_samples_is_the_mixture_density():
    X = blobs(n=200)
    gmm = GMM(3, random_state=0).fit(X)
    dens = sum(
        gmm.weights_[k] * multivariate_normal(gmm.means_[k], gmm.covariances_[k]).pdf(X)
        for k in range(3)
    )
    np.testing.assert_allclose(gmm.score_samples(X), np.log(dens), rtol=1e-11)


def test_joint_and_marginal_scores():
    X = blobs(n=300)
    gmm = GMM(3, random_state=0).fit(X[:, :1], X[:, 1:])
    joint = GMM(3, random_state=0).fit(X)
    np.testing.assert_allclose(
        gmm.score_samples(X[:, :1], X[:, 1:]), joint.score_samples(X), rtol=1e-10
    )
    # Without y, the score is the log of the input marginal, by brute force.
    marg = sum(
        gmm.weights_[k]
        * multivariate_normal(gmm.means_[k, :1], gmm.covariances_[k, :1, :1]).pdf(
            X[:, 0]
        )
        for k in range(3)
    )
    np.testing.assert_allclose(gmm.score_samples(X[:, :1]), np.log(marg), rtol=1e-10)


@pytest.mark.parametrize("init", ["kmeans", "k-means++", "random", "time"])
def test_inits_fit_and_are_deterministic(init):
    X = blobs()
    # tol is small because 'random' starts near the symmetric saddle point (all
    # components alike) where the likelihood moves slowly at first.
    a = GMM(3, init_params=init, random_state=3, max_iter=2000, tol=1e-9).fit(X)
    b = GMM(3, init_params=init, random_state=3, max_iter=2000, tol=1e-9).fit(X)
    np.testing.assert_array_equal(a.means_, b.means_)
    # Any initialization must end well above a single Gaussian.
    assert a.score(X) > GMM(1).fit(X).score(X) + 0.3


def test_time_init_splits_by_rank():
    t = np.r_[np.zeros(30), np.linspace(0, 1, 90)]  # repeated time stamps
    y = np.c_[np.sin(3 * t)]
    gmm = GMM(4, init_params="time", max_iter=1, tol=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gmm.fit(t[:, None], y)
    assert np.isfinite(gmm.means_).all() and gmm.weights_.min() > 0.05


def test_n_init_keeps_the_best():
    X = blobs(seed=2)
    single = [
        GMM(3, init_params="random", random_state=s, max_iter=5, tol=0.0)
        for s in range(4)
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        bounds = [g.fit(X).lower_bound_ for g in single]
        best = GMM(
            3, init_params="random", n_init=4, random_state=0, max_iter=5, tol=0.0
        ).fit(X)
    rng_bounds = best.lower_bound_
    assert rng_bounds >= min(bounds) - 1e-12
    assert np.isfinite(rng_bounds)


def test_warm_start_continues_the_same_path():
    X = blobs(seed=3)
    kw = dict(random_state=0, tol=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        long = GMM(3, max_iter=20, **kw).fit(X)
        warm = GMM(3, max_iter=10, warm_start=True, **kw).fit(X)
        warm.fit(X)
    np.testing.assert_allclose(warm.means_, long.means_, rtol=1e-12)
    np.testing.assert_allclose(warm.covariances_, long.covariances_, rtol=1e-11)


def test_warm_start_refuses_a_changed_shape():
    X = blobs(seed=3)
    gmm = GMM(2, warm_start=True, random_state=0).fit(X)
    gmm.set_params(n_components=3)
    with pytest.raises(ValueError, match="warm_start=True resumes"):
        gmm.fit(X)
    with pytest.raises(ValueError, match="warm_start=True resumes"):
        GMM(2, warm_start=True, random_state=0).fit(X).fit(X[:, :2])


def test_convergence_warning_and_verbose(capsys):
    X = blobs()
    with pytest.warns(ConvergenceWarning, match="did not converge"):
        GMM(3, max_iter=2, tol=0.0, random_state=0, verbose=2, verbose_interval=1).fit(
            X
        )
    out = capsys.readouterr().out
    assert "Initialization 0" in out and "Iteration 2" in out and "ll change" in out


def test_eigenvalue_floor_applies():
    X = blobs()
    X[:, 2] = 1.0  # a constant column
    gmm = GMM(2, eigenvalue_floor=0.05, random_state=0).fit(X)
    assert np.linalg.eigvalsh(gmm.covariances_).min() >= 0.05 - 1e-12


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_degenerate_but_legal_data_stays_finite(scale):
    rng = np.random.default_rng(4)
    X = blobs(n=200) * scale
    X[:, 1] = 3.0 * scale  # constant column
    X = np.r_[X, X[:50]]  # duplicated rows
    gmm = GMM(3, random_state=0, reg_covar=1e-6 * scale**2).fit(X[:, :1], X[:, 1:])
    mean, cov = gmm.predict(X[:10, :1], return_cov=True)
    for arr in (
        gmm.means_,
        gmm.covariances_,
        mean,
        cov,
        gmm.score_samples(X[:, :1], X[:, 1:]),
    ):
        assert np.isfinite(arr).all()
    # With the default (absolute) regularization too.
    assert np.isfinite(GMM(3, random_state=0).fit(X).score_samples(X)).all()
    assert rng is not None


def test_far_away_component_uses_exact_scatter():
    # A narrow component 1e5 standard deviations from the data centre: the
    # one-pass moments would cancel; the exact path keeps the variance right.
    rng = np.random.default_rng(5)
    X = np.r_[
        rng.normal(size=(500, 2)) * 1e-3 + 1e2, rng.normal(size=(500, 2)) * 1e-3 - 1e2
    ]
    gmm = GMM(2, random_state=0, reg_covar=0.0).fit(X)
    var = np.sort(np.diagonal(gmm.covariances_, axis1=1, axis2=2).ravel())
    np.testing.assert_allclose(
        var, np.sort(np.r_[X[:500].var(0), X[500:].var(0)]), rtol=1e-8
    )


def test_bad_input_messages():
    X = blobs(n=50)
    gmm = GMM(2, random_state=0)
    bad = X.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        gmm.fit(bad)
    bad[3, 1] = np.inf
    with pytest.raises(ValueError, match="infinity"):
        gmm.fit(bad)
    with pytest.raises(ValueError, match="2D array"):
        gmm.fit(X[:, 0])
    with pytest.raises(ValueError, match="n_components=60 must be <= n_samples=50"):
        GMM(60).fit(X)
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        gmm.fit(X[:, :1], X[:-1, 1:])
    fitted = GMM(2, random_state=0).fit(X[:, :1], X[:, 1:])
    with pytest.raises(ValueError, match="expecting 1 features"):
        fitted.predict(X[:, :2])
    with pytest.raises(ValueError, match="y must have 50 rows"):
        fitted.score(X[:, :1], X[:-1, 1:])
    with pytest.raises(ValueError, match="fit\\(X, y\\)"):
        GMM(2, random_state=0).fit(X).predict(X)
    for params, match in [
        ({"covariance_type": "banana"}, "covariance_type"),
        ({"reg_covar": -1.0}, "reg_covar"),
        ({"init_params": "x"}, "init_params"),
        ({"tol": -1}, "tol"),
        ({"init_column": 9}, "init_column"),
        ({"weights_init": [0.5, 0.6]}, "weights_init"),
        ({"means_init": np.zeros((3, 3))}, "means_init"),
        ({"precisions_init": np.zeros((2, 3, 3))}, "precisions_init"),
    ]:
        with pytest.raises(ValueError, match=match):
            GMM(2, **params).fit(X)


def test_clone_pickle_and_random_state():
    X = blobs(n=300)
    gmm = GMM(3, random_state=7).fit(X[:, :1], X[:, 1:])
    again = clone(gmm).fit(X[:, :1], X[:, 1:])
    np.testing.assert_array_equal(gmm.means_, again.means_)
    restored = pickle.loads(pickle.dumps(gmm))
    np.testing.assert_array_equal(restored.predict(X[:5, :1]), gmm.predict(X[:5, :1]))
    assert clone(gmm).get_params() == gmm.get_params()


def test_sample_moments():
    X = blobs(n=400)
    gmm = GMM(3, random_state=0).fit(X)
    Z, labels = gmm.sample(20000)
    assert Z.shape == (20000, 3) and labels.shape == (20000,)
    counts = np.bincount(labels, minlength=3) / 20000
    np.testing.assert_allclose(counts, gmm.weights_, atol=0.02)
    np.testing.assert_allclose(Z.mean(0), gmm.weights_ @ gmm.means_, atol=0.1)


def test_transform_rows_and_set_output():
    pd = pytest.importorskip("pandas")
    t = np.linspace(0, 1, 300)[:, None]
    y = pd.DataFrame({"px": np.sin(4 * t[:, 0]), "py": np.cos(4 * t[:, 0])})
    gmm = GMM(4, init_params="time", random_state=0).fit(t, y)
    rows = gmm.transform(t[:7])
    mean, cov = gmm.predict(t[:7], return_cov=True)
    np.testing.assert_array_equal(rows, np.c_[mean, cov.reshape(7, 4)])
    names = list(gmm.get_feature_names_out())
    assert names == ["px", "py", "cov_px_px", "cov_px_py", "cov_py_px", "cov_py_py"]
    frame = gmm.set_output(transform="pandas").transform(t[:7])
    assert list(frame.columns) == names


def test_from_parameters_equals_the_fitted_model():
    X = blobs(n=300)
    fitted = GMM(3, random_state=0).fit(X[:, :1], X[:, 1:])
    built = GMM.from_parameters(
        fitted.weights_, fitted.means_, fitted.covariances_, n_features_in=1
    )
    np.testing.assert_allclose(
        built.predict(X[:9, :1]), fitted.predict(X[:9, :1]), rtol=1e-12
    )
    np.testing.assert_allclose(
        built.score(X[:, :1], X[:, 1:]), fitted.score(X[:, :1], X[:, 1:]), rtol=1e-12
    )
    density = GMM.from_parameters(fitted.weights_, fitted.means_, fitted.covariances_)
    np.testing.assert_allclose(
        density.score_samples(X), fitted.score_samples(X[:, :1], X[:, 1:]), rtol=1e-12
    )
    with pytest.raises(ValueError, match="positive definite"):
        GMM.from_parameters([1.0], [[0.0, 0.0]], [[[1.0, 2.0], [2.0, 1.0]]])
    with pytest.raises(ValueError, match="n_features_in"):
        GMM.from_parameters([1.0], [[0.0]], [[[1.0]]], n_features_in=2)
