"""scikit-learn's estimator checks, for every estimator of the package."""

from sklearn.utils.estimator_checks import parametrize_with_checks

from skpbd.mixture import GMM


@parametrize_with_checks([GMM(), GMM(n_components=2, covariance_type="diag")])
def test_sklearn_compatible(estimator, check):
    check(estimator)
