"""skpbd.distributed.fit: EM over the blocks of Dask arrays."""

import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning

from skpbd import GMM, TPGMM, WrappedGMM
from skpbd.datasets import make_tp_demonstrations
from skpbd.distributed import _sample_rows, fit
from skpbd.frames import project

da = pytest.importorskip("dask.array")

MEANS = np.array([[-3.0, 0.0], [3.0, 0.0], [0.0, 5.0]])


def _blobs(rng, n):
    labels = rng.integers(0, 3, n)
    return MEANS[labels] + rng.normal(size=(n, 2)) * [1.0, 0.6]


def _same_start(estimator, X, y, init_size):
    """The in-memory fit from the distributed fit's start: initialize on the same
    sample (max_iter=0), then EM on all the data from there (warm start)."""
    X_blocks = da.from_array(X, chunks=(len(X) // 10, X.shape[1]))
    y_blocks = (
        None if y is None else da.from_array(y, chunks=(len(X) // 10,) + y.shape[1:])
    )
    X_s, y_s = _sample_rows(X_blocks, y_blocks, init_size, estimator.random_state)
    ref = estimator.__class__(**{**estimator.get_params(), "max_iter": 0})
    ref.fit(X_s, y_s)
    ref.set_params(warm_start=True, max_iter=estimator.max_iter)
    return ref.fit(X, y), X_blocks, y_blocks


@pytest.mark.parametrize("covariance_type", ["full", "diag", "tied", "spherical"])
def test_gmm_equals_the_in_memory_fit_from_the_same_start(covariance_type):
    rng = np.random.default_rng(0)
    X = _blobs(rng, 6000)
    est = GMM(
        3, covariance_type=covariance_type, random_state=0, tol=1e-9, max_iter=300
    )
    ref, X_blocks, _ = _same_start(est, X, None, 1500)
    got = fit(est, X_blocks, init_size=1500)
    assert got.n_iter_ == ref.n_iter_ and got.converged_
    for name in ("weights_", "means_", "covariances_"):
        a, b = getattr(got, name), getattr(ref, name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * np.abs(b).max())
    np.testing.assert_allclose(got.lower_bounds_, ref.lower_bounds_, rtol=1e-12)


def test_own_initialization_is_as_good_as_in_memory():
    """From its own (sampled) initialization, within 0.02 nats/sample held out."""
    rng = np.random.default_rng(1)
    X, held_out = _blobs(rng, 20_000), _blobs(rng, 5000)
    own = GMM(3, random_state=0).fit(X)
    got = fit(GMM(3, random_state=0), da.from_array(X, chunks=(2000, 2)))
    assert abs(own.score(held_out) - got.score(held_out)) < 0.02


def test_tpgmm_and_wrapped_equal_their_in_memory_fits():
    data = make_tp_demonstrations(n_demos=6, n_steps=100, random_state=0)
    local = project(data.y, data.frames)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        est = TPGMM(4, random_state=0, max_iter=30, tol=1e-10)
        ref, X_blocks, y_blocks = _same_start(est, data.X, local, 300)
        got = fit(est, X_blocks, y_blocks, init_size=300)
    np.testing.assert_allclose(got.means_, ref.means_, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(
        got.covariances_, ref.covariances_, rtol=0, atol=1e-10 * ref.covariances_.max()
    )
    rng = np.random.default_rng(2)
    phase = np.mod(
        rng.normal(0, 0.5, 3000) + rng.integers(0, 2, 3000) * np.pi, 2 * np.pi
    )
    Z = np.column_stack([phase, np.sin(phase) + 0.1 * rng.normal(size=3000)])
    est = WrappedGMM(2, period=[2 * np.pi, None], random_state=0, tol=1e-10)
    ref, Z_blocks, _ = _same_start(est, Z, None, 1000)
    got = fit(est, Z_blocks, init_size=1000)
    np.testing.assert_allclose(got.means_, ref.means_, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got.covariances_, ref.covariances_, rtol=0, atol=1e-10)


def test_local_cluster_gives_the_threaded_answer():
    """The same fit on a LocalCluster of two worker processes (loopback)."""
    distributed = pytest.importorskip("distributed")
    rng = np.random.default_rng(3)
    X_blocks = da.from_array(_blobs(rng, 4000), chunks=(400, 2))
    est = GMM(3, random_state=0, tol=1e-9)
    threaded = fit(est, X_blocks)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster),
    ):
        clustered = fit(est, X_blocks)
    np.testing.assert_allclose(clustered.means_, threaded.means_, rtol=1e-12)
    np.testing.assert_allclose(
        clustered.covariances_, threaded.covariances_, rtol=1e-12
    )


def test_bad_arguments():
    X = da.ones((10, 2), chunks=(5, 2))
    with pytest.raises(TypeError, match="skpbd mixture"):
        fit(object(), X)
    with pytest.raises(ValueError, match="rows"):
        fit(GMM(2), X, da.ones(9, chunks=5))
    with pytest.raises(ValueError, match="2-D"):
        fit(GMM(2), da.ones(10, chunks=5))
    with pytest.raises(ValueError, match="init_size"):
        fit(GMM(2), X, init_size=0)


def test_mfa_equals_its_in_memory_fit():
    """Isotropic noise: the ECME M-step is closed-form, so the fits agree to
    round-off; diagonal noise runs a bounded L-BFGS-B search per M-step, whose
    discrete decisions let round-off move flat directions (held to 1e-5)."""
    from skpbd import MFA

    rng = np.random.default_rng(4)
    Z = (
        rng.normal(size=(4000, 6)) @ rng.normal(size=(6, 6))
        + rng.integers(0, 2, (4000, 1)) * 5.0
    )
    for noise, tol in (("isotropic", 1e-10), ("diagonal", 1e-5)):
        est = MFA(2, n_factors=2, noise=noise, random_state=0, tol=1e-10, max_iter=50)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            ref, Z_blocks, _ = _same_start(est, Z, None, 1000)
            got = fit(est, Z_blocks, init_size=1000)
        scale = np.abs(ref.covariances_).max()
        np.testing.assert_allclose(
            got.covariances_, ref.covariances_, rtol=0, atol=tol * scale
        )
        np.testing.assert_allclose(
            got.means_, ref.means_, rtol=0, atol=tol * np.abs(ref.means_).max()
        )
