"""The EM engine (skpbd.mixture._em): scikit-learn's semantics where the names
agree, progress output, and the inputs it refuses (issue 11, families 9-11).

Oracles: ``sklearn.mixture.GaussianMixture`` (same initializations, same path),
``scipy.stats.multivariate_normal`` (brute-force likelihoods), and properties
(a one-component EM is at its optimum after one M-step).
"""

import re
import warnings

import numpy as np
import pytest
import scipy.sparse
from scipy.stats import multivariate_normal
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from skpbd.datasets import make_tp_demonstrations
from skpbd.frames import project
from skpbd.mixture import GMM, MFA, TPGMM, WrappedGMM, _em


def blobs(n=300, d=3, seed=0):
    rng = np.random.default_rng(seed)
    centers = np.array([[0.0] * d, [4.0] * d, [0.0] + [5.0] * (d - 1)])
    labels = rng.integers(0, 3, n)
    return centers[labels] + rng.normal(size=(n, d)) * np.linspace(1.0, 0.6, d)


def quiet(estimator, *args):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return estimator.fit(*args)


@pytest.fixture(scope="module")
def tp_data():
    data = make_tp_demonstrations(n_demos=4, n_steps=60, random_state=0)
    return data.X, project(data.y, data.frames)


# ------------------------------------------------------------- warm start
def test_warm_start_detects_convergence_with_one_iteration_per_fit():
    # Each fit of max_iter=1 compares with the previous fit's bound, so the
    # repeated fits converge (they never did when each fit restarted the test).
    X = blobs()
    gmm = GMM(3, warm_start=True, max_iter=1, random_state=0)
    for _ in range(200):
        quiet(gmm, X)
        if gmm.converged_:
            break
    assert gmm.converged_ and gmm.n_iter_ == 1


def test_warm_start_first_change_is_against_the_previous_bound():
    X = blobs(seed=1)
    gmm = quiet(GMM(3, warm_start=True, max_iter=3, tol=0.0, random_state=0), X)
    before = gmm.lower_bound_
    quiet(gmm, X)
    # The continued run's first bound is the E-step at the previous fit's
    # parameters: the score of the previous model.
    prev = quiet(GMM(3, max_iter=3, tol=0.0, random_state=0), X)
    np.testing.assert_allclose(gmm.lower_bounds_[0], prev.score(X), rtol=1e-12)
    assert gmm.lower_bounds_[0] >= before - 1e-12 * abs(before)


def test_warm_start_on_other_data_does_not_stop_on_a_drop():
    # The bound on new data is far below the old one; the first comparison is
    # |change| <= tol, so the run goes on instead of stopping at once.
    X = blobs(seed=2)
    gmm = GMM(3, warm_start=True, tol=1e-3, random_state=0).fit(X)
    gmm.fit(X * 3.0 + 1.0)
    assert gmm.n_iter_ > 1 and gmm.converged_


def test_warm_start_must_be_a_bool():
    with pytest.raises(ValueError, match="warm_start must be True or False"):
        GMM(2, warm_start="yes").fit(blobs())


# --------------------------------------------------------- lower_bounds_
def test_lower_bounds_match_sklearn_from_the_same_start():
    X = blobs(seed=3)
    start = quiet(GaussianMixture(3, max_iter=1, random_state=0), X)
    init = dict(
        weights_init=start.weights_,
        means_init=start.means_,
        precisions_init=start.precisions_,
        max_iter=8,
        tol=0.0,
    )
    ref = quiet(GaussianMixture(3, **init), X)
    ours = quiet(GMM(3, **init), X)
    assert len(ours.lower_bounds_) == ours.n_iter_ == len(ref.lower_bounds_) == 8
    np.testing.assert_allclose(ours.lower_bounds_, ref.lower_bounds_, rtol=1e-10)
    assert ours.lower_bounds_[-1] == ours.lower_bound_


def test_each_lower_bound_is_the_score_of_the_previous_iterate():
    X = blobs(seed=4)
    kw = dict(init_params="time", tol=0.0)
    gmm = quiet(GMM(3, max_iter=5, **kw), X)
    for i in range(5):
        earlier = quiet(GMM(3, max_iter=i, **kw), X)
        np.testing.assert_allclose(gmm.lower_bounds_[i], earlier.score(X), rtol=1e-12)


# ----------------------------------------------------------- max_iter=0
def test_max_iter_zero_initializes_only_as_sklearn():
    X = blobs(seed=5)
    ref = GaussianMixture(3, max_iter=0, random_state=0).fit(X)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)  # none is raised
        ours = GMM(3, max_iter=0, random_state=0).fit(X)
    assert ours.n_iter_ == ref.n_iter_ == 0
    assert ours.converged_ is ref.converged_ is False
    assert ours.lower_bound_ == ref.lower_bound_ == -np.inf
    assert len(ours.lower_bounds_) == 0
    # The same k-means clustering, then the same M-step.
    np.testing.assert_allclose(ours.means_, ref.means_, rtol=1e-12)
    np.testing.assert_allclose(ours.covariances_, ref.covariances_, rtol=1e-10)
    # The initialized model is usable.
    assert np.isfinite(ours.score(X))


@pytest.mark.parametrize(
    "make",
    [
        lambda: TPGMM(3, max_iter=0),
        lambda: MFA(3, n_factors=1, max_iter=0, random_state=0),
        lambda: WrappedGMM(3, period=[0, 0, 6.0], max_iter=0, random_state=0),
    ],
)
def test_max_iter_zero_other_models(make):
    X = blobs(seed=6)
    model = make().fit(X[:, :1], X[:, 1:])
    assert model.n_iter_ == 0 and not model.converged_
    assert np.isfinite(model.predict(X[:5, :1])).all()


# ------------------------------------------------------ random_from_data
def test_random_from_data_is_sklearns_initialization():
    X = blobs(seed=7)
    ref = GaussianMixture(3, init_params="random_from_data", max_iter=0, random_state=0)
    ours = GMM(3, init_params="random_from_data", max_iter=0, random_state=0)
    ref.fit(X)
    ours.fit(X)
    idx = np.random.RandomState(0).choice(len(X), size=3, replace=False)
    # Our M-step works on data centred on their mean: rounding of that size.
    scale = 1e-13 * np.abs(X).max()
    np.testing.assert_allclose(ours.means_, X[idx], rtol=0, atol=scale)
    np.testing.assert_allclose(ours.means_, ref.means_, rtol=0, atol=scale)
    # reg_covar * I: exact zeros against rounding far below it off the diagonal.
    np.testing.assert_allclose(ours.covariances_, ref.covariances_, rtol=0, atol=1e-16)
    # Then the same EM path (scikit-learn's initial weights sum to K/N instead of
    # one, a common factor that cancels in the responsibilities).
    kw = dict(init_params="random_from_data", max_iter=10, tol=0.0, random_state=0)
    ref = quiet(GaussianMixture(3, **kw), X)
    ours = quiet(GMM(3, **kw), X)
    np.testing.assert_allclose(ours.means_, ref.means_, rtol=1e-9)
    np.testing.assert_allclose(
        ours.lower_bounds_[1:], ref.lower_bounds_[1:], rtol=1e-10
    )


def test_random_from_data_needs_reg_covar():
    with pytest.raises(ValueError, match="random_from_data.*reg_covar > 0"):
        GMM(2, init_params="random_from_data", reg_covar=0.0).fit(blobs())


@pytest.mark.parametrize("model", ["tp", "mfa", "wrapped"])
def test_random_from_data_other_models(model, tp_data):
    X, local = tp_data
    make = {
        "tp": lambda: TPGMM(3, init_params="random_from_data", random_state=0),
        "mfa": lambda: MFA(3, n_factors=1, init_params="random_from_data"),
        "wrapped": lambda: WrappedGMM(
            3, period=[0, 0, 4.0], init_params="random_from_data", random_state=0
        ),
    }[model]
    if model == "tp":
        fitted = quiet(make(), X, local)
    else:
        fitted = quiet(make(), X, local[:, 0])
    assert np.isfinite(fitted.lower_bound_)


# ------------------------------------------------------ the stopping rule
@pytest.mark.parametrize(
    "make",
    [
        lambda: GMM(1, tol=0.0, max_iter=10**9),
        lambda: GMM(1, covariance_type="diag", tol=0.0, max_iter=10**9),
        lambda: TPGMM(1, tol=0.0, max_iter=10**9),
        lambda: WrappedGMM(1, tol=0.0, max_iter=10**9),
    ],
)
def test_tol_zero_stops_when_the_bound_stops_rising(make):
    # One component: the first M-step is the maximum-likelihood estimate, so
    # from then on the bound changes by rounding only. It used to run forever
    # (the test was |change| < 0).
    X = blobs(seed=8)
    model = make().fit(X[:, :1], X[:, 1:])
    assert model.converged_ and model.n_iter_ <= 5
    assert model.lower_bounds_[-1] - model.lower_bounds_[-2] <= 0.0


def test_tol_zero_with_several_components_converges():
    X = blobs(seed=9)
    gmm = GMM(3, tol=0.0, max_iter=10_000, random_state=0).fit(X)
    assert gmm.converged_ and gmm.n_iter_ < 10_000
    assert np.diff(gmm.lower_bounds_)[-1] <= 0.0
    assert (np.diff(gmm.lower_bounds_)[:-1] > 0).all()


def test_change_equal_to_tol_stops():
    assert _em._stopped(1e-3, 1e-3, first=False)
    assert _em._stopped(-5.0, 1e-3, first=False)
    assert not _em._stopped(-5.0, 1e-3, first=True)
    assert not _em._stopped(np.inf, 0.0, first=True)


# ------------------------------------------------------------- verbosity
def test_bool_verbose(capsys):
    GMM(2, verbose=True, random_state=0).fit(blobs())
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and lines[0] == "Initialization 0"
    assert lines[1].startswith("Initialization 0 converged: ")
    GMM(2, verbose=False, random_state=0).fit(blobs())
    assert capsys.readouterr().out == ""


_END = re.compile(
    r"Initialization (\d+) (converged|did not converge): (\d+) iterations, "
    r"lower bound (\S+), (\S+)s$"
)
_ITER = re.compile(
    r"  Iteration (\d+)\t lower bound (\S+)\t ll change (\S+)\t elapsed (\S+)s$"
)


def test_verbose_1_prints_start_and_end_of_each_init(capsys):
    X = blobs(seed=10)
    gmm = quiet(GMM(3, n_init=3, init_params="random", verbose=1, random_state=0), X)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 6
    ends = []
    for i in range(3):
        assert lines[2 * i] == f"Initialization {i}"
        m = _END.match(lines[2 * i + 1])
        assert m and int(m[1]) == i and float(m[5]) >= 0
        ends.append((float(m[4]), int(m[3]), m[2] == "converged"))
    bound, n_iter, converged = max(ends)
    np.testing.assert_allclose(bound, gmm.lower_bound_, rtol=1e-9)
    assert n_iter == gmm.n_iter_ and converged == gmm.converged_


def test_verbose_2_prints_bound_change_and_time(capsys):
    X = blobs(seed=11)
    with pytest.warns(ConvergenceWarning):
        gmm = GMM(
            3, max_iter=9, tol=0.0, verbose=2, verbose_interval=3, random_state=0
        ).fit(X)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "Initialization 0" and len(lines) == 5
    bounds = gmm.lower_bounds_
    elapsed = []
    for line, it in zip(lines[1:4], (3, 6, 9), strict=True):
        m = _ITER.match(line)
        assert m and int(m[1]) == it
        # Printed with 10 significant digits, the change with 4.
        np.testing.assert_allclose(float(m[2]), bounds[it - 1], rtol=1e-9)
        np.testing.assert_allclose(
            float(m[3]), bounds[it - 1] - bounds[it - 2], rtol=1e-3
        )
        elapsed.append(float(m[4]))
    assert elapsed == sorted(elapsed) and elapsed[0] >= 0
    m = _END.match(lines[4])
    assert m and m[2] == "did not converge" and int(m[3]) == 9


def test_verbose_other_models(capsys, tp_data):
    X, local = tp_data
    quiet(TPGMM(2, verbose=2, verbose_interval=1, max_iter=2, tol=0.0), X, local)
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "Initialization 0" and all(_ITER.match(x) for x in out[1:3])


# -------------------------------------------------- family 9: sparse y
@pytest.mark.parametrize(
    "make",
    [
        lambda: GMM(2),
        lambda: MFA(2, n_factors=1),
        lambda: TPGMM(2),
        lambda: WrappedGMM(2, period=[0, 0, 4.0]),
    ],
)
def test_sparse_y_is_refused_naming_it(make):
    X = blobs(seed=12)
    y = scipy.sparse.csr_matrix(X[:, 1:])
    with pytest.raises(TypeError, match=r"y is a sparse matrix.*y\.toarray\(\)"):
        make().fit(X[:, :1], y)
    fitted = make().fit(X[:, :1], X[:, 1:])
    with pytest.raises(TypeError, match=r"y is a sparse matrix"):
        fitted.score(X[:, :1], y)


def test_sparse_x_is_refused():
    X = scipy.sparse.csr_matrix(blobs(seed=12))
    with pytest.raises(TypeError, match="Sparse data"):
        GMM(2).fit(X)


# ------------------------------------------- family 10: invalid inputs
@pytest.mark.parametrize("arg", [3.0, [1.0, 2.0], np.zeros((0, 3))])
@pytest.mark.parametrize("method", ["bic", "aic"])
def test_information_criteria_validate_x(method, arg):
    gmm = GMM(2, random_state=0).fit(blobs())
    with pytest.raises(ValueError):
        getattr(gmm, method)(arg)


def test_bic_aic_with_outputs_match_sklearn_on_the_joint():
    X = blobs(seed=13)
    ours = GMM(2, random_state=0).fit(X[:, :1], X[:, 1:])
    ref = GaussianMixture(2, random_state=0).fit(X)
    assert ours.bic(X[:, :1], X[:, 1:]) == pytest.approx(ref.bic(X), rel=1e-6)
    assert ours.aic(X[:, :1], X[:, 1:]) == pytest.approx(ref.aic(X), rel=1e-6)


def test_score_refuses_a_y_that_fit_refuses():
    X = blobs(seed=14)
    gmm = GMM(2, random_state=0).fit(X[:, :1], X[:, 1:])
    with pytest.raises(ValueError, match="y must have 300 rows"):
        gmm.score(X[:, :1], X[:, 1:].reshape(300, 2, 1))
    with pytest.raises(ValueError, match="y must have 300 rows"):
        gmm.score(X[:, :1], X[:, 1])
    one = GMM(2, random_state=0).fit(X[:, :1], X[:, 1])
    # 1-D and (N, 1) are both what fit takes for one output.
    assert one.score(X[:, :1], X[:, 1]) == one.score(X[:, :1], X[:, 1:2])


@pytest.mark.parametrize("ctype", ["full", "tied"])
def test_non_symmetric_precisions_init_is_refused(ctype):
    X = blobs(seed=15)
    p = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    p = p if ctype == "tied" else np.stack([p, np.eye(3)])
    with pytest.raises(ValueError, match="precisions_init must hold symmetric"):
        GMM(2, covariance_type=ctype, precisions_init=p).fit(X)


def test_precisions_init_not_positive_definite_is_refused():
    p = np.stack([np.eye(3), np.diag([1.0, -1.0, 1.0])])
    with pytest.raises(ValueError, match="precisions_init"):
        GMM(2, precisions_init=p).fit(blobs())
    with pytest.raises(ValueError, match="precisions_init"):
        GMM(2, covariance_type="diag", precisions_init=[[1, 1, 1], [1, 0, 1.0]]).fit(
            blobs()
        )


def test_rounded_inverse_is_accepted_as_symmetric():
    X = blobs(seed=16)
    rng = np.random.default_rng(0)
    a = rng.normal(size=(2, 3, 3))
    cov = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(3)
    prec = np.linalg.inv(cov)  # symmetric up to rounding only
    sym = 0.5 * (prec + np.swapaxes(prec, 1, 2))
    kw = dict(max_iter=3, tol=0.0, means_init=X[:2], random_state=0)
    a_fit = quiet(GMM(2, precisions_init=prec, **kw), X)
    b_fit = quiet(GMM(2, precisions_init=sym, **kw), X)
    np.testing.assert_array_equal(a_fit.means_, b_fit.means_)


# --------------------------------------------- family 11: memory, stops
def test_fit_refuses_what_memory_cannot_hold():
    if _em.physical_memory() is None:
        pytest.skip("the OS does not report its physical memory")
    X = np.linspace(0.0, 1.0, 10**6)[:, None]
    with pytest.raises(ValueError, match=r"n_components=1000000 .* needs about 24 TB"):
        GMM(10**6, init_params="time").fit(X)


def test_memory_limit_message_gives_both_figures(monkeypatch):
    monkeypatch.setattr(_em, "physical_memory", lambda: 10**6)
    X = blobs(n=500, d=2)
    msg = r"needs about 6\.02 MB of memory, more than this machine's 1 MB"
    with pytest.raises(ValueError, match=msg):
        GMM(500, init_params="time").fit(X)
    GMM(2).fit(X)  # 40 kB: fits


@pytest.mark.parametrize("model", ["gmm", "tp", "wrapped"])
def test_sample_refuses_what_memory_cannot_hold(model, tp_data):
    if _em.physical_memory() is None:
        pytest.skip("the OS does not report its physical memory")
    X, local = tp_data
    fitted = {
        "gmm": lambda: GMM(2, random_state=0).fit(X, local[:, 0]),
        "tp": lambda: TPGMM(2).fit(X, local),
        "wrapped": lambda: WrappedGMM(2, period=[0, 0, 4.0]).fit(X, local[:, 0]),
    }[model]()
    frames = np.broadcast_to(np.eye(3), (2, 3, 3)) if model == "tp" else None
    with pytest.raises(ValueError, match=r"sample\(n_samples=10000000000\)"):
        fitted.sample(10**10) if frames is None else fitted.sample(10**10, frames)


def test_sample_is_the_affine_map_of_standard_normals():
    X = blobs(seed=17)
    gmm = GMM(3, random_state=5).fit(X)
    Z, labels = gmm.sample(1000)
    rng = np.random.RandomState(5)
    counts = rng.multinomial(1000, gmm.weights_)
    noise = rng.standard_normal((1000, 3))
    want_labels = np.repeat(np.arange(3), counts)
    chol = np.linalg.cholesky(gmm.covariances_)
    want = gmm.means_[want_labels] + np.einsum("nij,nj->ni", chol[want_labels], noise)
    np.testing.assert_array_equal(labels, want_labels)
    np.testing.assert_allclose(Z, want, rtol=0, atol=1e-13 * np.abs(want).max())


# -------------------------------------------- TPGMM initial parameters
def _tp_start(tp_data, k=3):
    """A TPGMM start: the parameters after the initialization (max_iter=0)."""
    X, local = tp_data
    start = TPGMM(k, max_iter=0).fit(X, local)
    return start.weights_, start.means_, start.precisions_


def test_tpgmm_first_e_step_uses_the_given_parameters(tp_data):
    X, local = tp_data
    rng = np.random.default_rng(0)
    k, (n, p, d) = 3, local.shape
    dj = X.shape[1] + d
    means = rng.normal(size=(k, p, dj))
    a = rng.normal(size=(k, p, dj, dj))
    prec = a @ np.swapaxes(a, -1, -2) + np.eye(dj)
    weights = np.array([0.5, 0.3, 0.2])
    tp = quiet(
        TPGMM(
            k,
            weights_init=weights,
            means_init=means,
            precisions_init=prec,
            max_iter=1,
            tol=0.0,
        ),
        X,
        local,
    )
    z = np.concatenate(
        [np.broadcast_to(X[:, None, :], (n, p, X.shape[1])), local], axis=2
    )
    log_p = np.log(weights) + sum(
        np.stack(
            [
                multivariate_normal(means[i, j], np.linalg.inv(prec[i, j])).logpdf(
                    z[:, j]
                )
                for i in range(k)
            ],
            axis=1,
        )
        for j in range(p)
    )
    want = np.logaddexp.reduce(log_p, axis=1).mean()
    np.testing.assert_allclose(tp.lower_bounds_[0], want, rtol=1e-10)


def test_tpgmm_given_start_equals_the_start_from_responsibilities(tp_data):
    X, local = tp_data
    weights, means, prec = _tp_start(tp_data)
    kw = dict(max_iter=4, tol=0.0)
    from_resp = quiet(TPGMM(3, **kw), X, local)
    given = quiet(
        TPGMM(
            3,
            init_params="random",  # overridden entirely by the given parameters
            weights_init=weights,
            means_init=means,
            precisions_init=prec,
            random_state=0,
            **kw,
        ),
        X,
        local,
    )
    np.testing.assert_allclose(given.lower_bounds_, from_resp.lower_bounds_, rtol=1e-11)
    np.testing.assert_allclose(given.means_, from_resp.means_, rtol=1e-9)
    np.testing.assert_allclose(
        given.covariances_, from_resp.covariances_, rtol=1e-9, atol=0
    )


def test_one_frame_tpgmm_start_equals_gmm_start(tp_data):
    X, local = tp_data
    y = local[:, 0]
    gmm0 = GMM(3, init_params="time", max_iter=0).fit(X, y)
    rng = np.random.default_rng(1)
    means = gmm0.means_ + 0.05 * rng.normal(size=gmm0.means_.shape)
    kw = dict(weights_init=gmm0.weights_, max_iter=5, tol=0.0)
    gmm = quiet(GMM(3, means_init=means, precisions_init=gmm0.precisions_, **kw), X, y)
    tp = quiet(
        TPGMM(
            3,
            means_init=means[:, None],
            precisions_init=gmm0.precisions_[:, None],
            **kw,
        ),
        X,
        y,
    )
    np.testing.assert_allclose(tp.lower_bounds_, gmm.lower_bounds_, rtol=1e-11)
    np.testing.assert_allclose(tp.means_[:, 0], gmm.means_, rtol=1e-9)


@pytest.mark.parametrize(
    "name, value, match",
    [
        ("means_init", np.zeros((3, 2, 2)), r"means_init must have shape \(3, 2, 3\)"),
        ("means_init", np.full((3, 2, 3), np.nan), "means_init contains NaN"),
        (
            "precisions_init",
            np.broadcast_to(np.eye(3), (3, 3, 3)),
            r"precisions_init must have shape \(3, 2, 3, 3\)",
        ),
        (
            "precisions_init",
            np.broadcast_to(np.triu(np.ones((3, 3))), (3, 2, 3, 3)),
            "precisions_init must hold symmetric",
        ),
        (
            "precisions_init",
            np.broadcast_to(-np.eye(3), (3, 2, 3, 3)),
            "precisions_init",
        ),
        (
            "precisions_init",
            np.broadcast_to(np.diag([1.0, np.inf, 1.0]), (3, 2, 3, 3)),
            "precisions_init contains NaN",
        ),
    ],
)
def test_tpgmm_init_validation(tp_data, name, value, match):
    X, local = tp_data
    with pytest.raises(ValueError, match=match):
        TPGMM(3, **{name: value}).fit(X, local)


def test_tpgmm_init_params_are_parameters():
    params = TPGMM().get_params()
    assert params["means_init"] is None and params["precisions_init"] is None


@pytest.mark.parametrize("model", ["gmm", "tp"])
def test_a_complete_user_start_runs_no_clustering(model, tp_data, monkeypatch):
    # As in scikit-learn: with weights, means and precisions all given, the
    # initial responsibilities are never computed.
    X, local = tp_data
    weights, means, prec = _tp_start(tp_data)
    if model == "gmm":
        est = GMM(3, weights_init=weights, means_init=means[:, 0])
        est.set_params(precisions_init=prec[:, 0])
        y = local[:, 0]
    else:
        est = TPGMM(3, weights_init=weights, means_init=means)
        est.set_params(precisions_init=prec)
        y = local

    def fail(*args):
        raise AssertionError("clustered although every parameter was given")

    monkeypatch.setattr(type(est), "_initial_resp", fail)
    quiet(est, X, y)
    est.set_params(precisions_init=None)
    with pytest.raises(AssertionError, match="clustered"):
        quiet(est, X, y)
