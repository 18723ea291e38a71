"""Choosing K by BIC with GridSearchCV, bare, in a Pipeline, and on Dask."""

import joblib
import numpy as np
import pytest
from sklearn.model_selection import GridSearchCV, KFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer, StandardScaler

from skpbd import GMM, aic_scorer, bic_scorer


def three_clusters(n=900, seed=0):
    rng = np.random.default_rng(seed)
    centers = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]])
    labels = rng.integers(0, 3, n)
    return centers[labels] + rng.normal(size=(n, 2))


def search(estimator, grid, **kw):
    cv = KFold(3, shuffle=True, random_state=0)
    return GridSearchCV(estimator, grid, scoring=bic_scorer, cv=cv, **kw)


def test_bic_recovers_true_k_for_a_density():
    X = three_clusters()
    s = search(GMM(random_state=0), {"n_components": [1, 2, 3, 4, 5, 6]}).fit(X)
    assert s.best_params_["n_components"] == 3


def test_bic_recovers_true_k_for_a_regression():
    X = three_clusters()
    s = search(GMM(random_state=0), {"n_components": [1, 2, 3, 4, 5, 6]})
    s.fit(X[:, :1], X[:, 1])
    assert s.best_params_["n_components"] == 3


def test_bic_in_a_pipeline_with_the_mixture_not_last():
    X = three_clusters()
    pipe = make_pipeline(StandardScaler(), GMM(random_state=0), FunctionTransformer())
    s = search(pipe, {"gmm__n_components": [1, 2, 3, 4, 5, 6]}).fit(X[:, :1], X[:, 1])
    assert s.best_params_["gmm__n_components"] == 3
    # The scorer saw the data as the mixture does: after the scaler.
    fitted = s.best_estimator_
    Xt = fitted[0].transform(X[:, :1])
    assert bic_scorer(fitted, X[:, :1], X[:, 1]) == pytest.approx(
        -fitted[1].bic(Xt, X[:, 1]), rel=1e-12
    )
    assert aic_scorer(fitted, X[:, :1], X[:, 1]) == pytest.approx(
        -fitted[1].aic(Xt, X[:, 1]), rel=1e-12
    )


def test_scorer_refuses_estimators_without_bic():
    with pytest.raises(ValueError, match="bic"):
        bic_scorer(StandardScaler().fit([[0.0], [1.0]]), [[0.0]])
    with pytest.raises(ValueError, match="no step"):
        bic_scorer(make_pipeline(StandardScaler()).fit([[0.0], [1.0]]), [[0.0]])


def test_search_on_a_local_dask_cluster():
    distributed = pytest.importorskip("distributed")
    X = three_clusters(n=600)
    grid = {"n_components": [1, 2, 3, 4]}
    local = search(GMM(random_state=0), grid).fit(X)
    cluster = distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    )
    with cluster, distributed.Client(cluster):
        with joblib.parallel_config(backend="dask"):
            remote = search(GMM(random_state=0), grid, n_jobs=-1).fit(X)
    assert remote.best_params_ == local.best_params_ == {"n_components": 3}
    np.testing.assert_allclose(
        remote.cv_results_["mean_test_score"],
        local.cv_results_["mean_test_score"],
        rtol=1e-12,
    )


def test_bic_compares_every_covariance_model_on_the_same_data():
    # Data from a spherical mixture: BIC must prefer the spherical GMM over the
    # richer full / diag / tied forms and over an MFA, all fitted on the same rows.
    from skpbd import MFA

    rng = np.random.default_rng(3)
    centers = np.array([[0.0] * 4, [5.0, 0, 0, 0], [0, 5.0, 0, 0]])
    labels = rng.integers(0, 3, 1500)
    X = (
        centers[labels]
        + rng.normal(size=(1500, 4)) * np.array([0.5, 1.0, 1.5])[labels, None]
    )
    bics = {
        ctype: GMM(3, covariance_type=ctype, random_state=0).fit(X).bic(X)
        for ctype in ("full", "diag", "tied", "spherical")
    }
    bics["mfa"] = MFA(3, n_factors=1, random_state=0).fit(X).bic(X)
    assert min(bics, key=bics.get) == "spherical", bics
    assert all(np.isfinite(v) for v in bics.values())
