"""scikit-learn's own ``GaussianMixture`` tests, run against :class:`GMM`.

The parameter names of ``GMM`` are ``GaussianMixture``'s; where they agree, so
should the behaviour. Each test below is a function of scikit-learn's installed
test module (``sklearn/mixture/tests/test_gaussian_mixture.py``), called with its
module-level ``GaussianMixture`` replaced by ``GMM``. The tests of that module
left out fail for the differences kept on purpose (``predict`` is GMR,
``covariances_`` is always full, messages name our arguments, private methods);
CONTRIBUTING.md lists them.
"""

import inspect

import numpy as np
import pytest

from skpbd.mixture import GMM

skt = pytest.importorskip("sklearn.mixture.tests.test_gaussian_mixture")

INITS = ("random", "random_from_data", "k-means++", "kmeans")
# Test name -> the values of its pytest parameters to run.
CASES = {
    "test_gaussian_mixture_attributes": [{}],
    "test_gaussian_mixture_fit_best_params": [{}],
    "test_multiple_init": [{}],
    "test_gaussian_mixture_n_parameters": [{}],
    "test_bic_1d_1component": [{}],
    "test_gaussian_mixture_aic_bic": [{}],
    "test_gaussian_mixture_verbose": [{}],
    "test_warm_start": [{"seed": s} for s in (0, 1, 2)],
    "test_convergence_detected_with_warm_start": [{}],
    "test_monotonic_likelihood": [{}],
    "test_fitted_precision_covariance_concistency": [
        {"covar_type": c} for c in ("full", "tied")
    ],
    "test_init": [{}],
    "test_gaussian_mixture_setting_best_params": [{}],
    "test_init_means_not_duplicated": [{"init_params": i} for i in INITS],
    "test_means_for_all_inits": [{"init_params": i} for i in INITS],
    "test_max_iter_zero": [{}],
    "test_gaussian_mixture_precisions_init_diag": [{}],
    "test_gaussian_mixture_single_component_stable": [{}],
}
# scikit-learn's conftest fixtures that these tests take.
FIXTURES = {"global_dtype": np.float64, "global_random_seed": 0}


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize(
    "name, params",
    [(name, p) for name, cases in CASES.items() for p in cases],
    ids=lambda v: v if isinstance(v, str) else "-".join(map(str, v.values())),
)
def test_sklearn_gaussian_mixture_test_passes_on_gmm(name, params, monkeypatch):
    test = getattr(skt, name, None)
    if test is None:
        pytest.skip(f"{name} is not in this scikit-learn's tests")
    monkeypatch.setattr(skt, "GaussianMixture", GMM)
    args = {
        arg: params[arg] if arg in params else FIXTURES[arg]
        for arg in inspect.signature(test).parameters
    }
    test(**args)
