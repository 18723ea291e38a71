"""GMM.partial_fit: stepwise EM on the sufficient statistics (issue 12).

Oracles: batch EM (``fit`` with n_init=3) on all the data, held-out
log-likelihood; the stream's own statistics (a constant step of 1 with one chunk
is one EM step).
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from skpbd.mixture import GMM, WrappedGMM
from skpbd.mixture._stats import COVARIANCE_TYPES


def _mixture(n, rng, shift=0.0):
    centres = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 1.0], [0.0, 5.0, -2.0], [4, 4, 4]])
    scales = np.array([0.6, 1.0, 0.8, 1.2])
    labels = rng.integers(4, size=n)
    factor = np.array([[1.0, 0.3, 0.0], [0.0, 1.0, -0.4], [0.2, 0.0, 1.0]])
    noise = rng.normal(size=(n, 3)) @ factor
    return centres[labels] + shift + scales[labels, None] * noise


@pytest.mark.parametrize("ctype", COVARIANCE_TYPES)
def test_stream_of_100_chunks_ends_near_batch_em(ctype):
    rng = np.random.default_rng(0)
    X = _mixture(60_000, rng)
    held_out = _mixture(20_000, rng)
    batch = GMM(4, covariance_type=ctype, n_init=3, random_state=0).fit(X)
    online = GMM(4, covariance_type=ctype, random_state=0)
    for chunk in np.array_split(X, 100):
        online.partial_fit(chunk)
    gap = batch.score(held_out) - online.score(held_out)
    assert gap < 0.02, gap  # nats per sample
    assert online.n_iter_ == 100
    assert np.isfinite(online.covariances_).all()


def test_first_call_initializes_from_the_chunk_or_from_user_parameters():
    rng = np.random.default_rng(1)
    X = _mixture(2000, rng)
    means = np.array([[0.0, 0, 0], [4, 0, 1], [0, 5, -2], [4, 4, 4]])
    start = {"means_init": means, "weights_init": np.full(4, 0.25), "random_state": 0}
    a = GMM(4, **start).partial_fit(X)
    # One stepwise step from the start with rho = 1 is one EM step: the same
    # as fit with max_iter=1 from the same start.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = GMM(4, max_iter=1, **start).fit(X)
    np.testing.assert_allclose(a.means_, b.means_, rtol=1e-12, atol=1e-12 * 5)
    np.testing.assert_allclose(
        a.covariances_, b.covariances_, rtol=1e-10, atol=1e-12 * 2
    )


def test_fit_starts_over_and_partial_fit_continues_a_fitted_model():
    rng = np.random.default_rng(2)
    X = _mixture(3000, rng)
    gmm = GMM(4, random_state=0).fit(X)
    start = gmm.means_.copy()
    gmm.partial_fit(X[:500])
    assert gmm.n_iter_ == 1  # continued from the fitted parameters
    assert np.abs(gmm.means_ - start).max() < 0.5
    gmm.partial_fit(X[500:1000])
    assert gmm.n_iter_ == 2
    gmm.fit(X)
    assert not hasattr(gmm, "_stream_")
    gmm.partial_fit(X[:500])
    assert gmm.n_iter_ == 1


def test_features_and_names_are_checked_across_calls():
    rng = np.random.default_rng(3)
    X = _mixture(1000, rng)
    gmm = GMM(2, random_state=0).partial_fit(X[:500])
    with pytest.raises(ValueError, match="features"):
        gmm.partial_fit(X[500:, :2])
    with pytest.raises(ValueError, match="fitted on X alone"):
        gmm.partial_fit(X[500:], X[500:, 0])
    frame = pd.DataFrame(X, columns=["a", "b", "c"])
    named = GMM(2, random_state=0).partial_fit(frame[:500])
    with pytest.raises(ValueError, match="feature names"):
        named.partial_fit(frame[500:].rename(columns={"a": "z"}))
    reg = GMM(2, random_state=0).partial_fit(X[:500, :1], X[:500, 1:])
    with pytest.raises(ValueError, match="y is required"):
        reg.partial_fit(X[500:, :1])
    with pytest.raises(ValueError, match="output columns"):
        reg.partial_fit(X[500:, :1], X[500:, 1:2])
    mean = reg.partial_fit(X[500:, :1], X[500:, 1:]).predict(X[:3, :1])
    assert mean.shape == (3, 2) and np.isfinite(mean).all()


@pytest.mark.parametrize(
    "params, message",
    [
        ({"learning_decay": 0.5}, "learning_decay"),
        ({"learning_decay": 1.5}, "learning_decay"),
        ({"learning_offset": -1.0}, "learning_offset"),
        ({"forgetting": 1.0}, "forgetting"),
        ({"forgetting": -0.1}, "forgetting"),
    ],
)
def test_bad_schedule_parameters_are_refused(params, message):
    X = _mixture(200, np.random.default_rng(4))
    with pytest.raises(ValueError, match=message):
        GMM(2, **params).partial_fit(X)


def test_forgetting_tracks_a_drifting_stream():
    rng = np.random.default_rng(5)
    frozen = GMM(4, random_state=0)
    tracking = GMM(4, random_state=0, forgetting=0.1)
    for step in range(60):
        chunk = _mixture(500, rng, shift=0.1 * step)  # the skill drifts
        tracking.partial_fit(chunk)
        if step < 30:
            frozen.partial_fit(chunk)
    latest = _mixture(5000, rng, shift=0.1 * 59)
    assert tracking.score(latest) > frozen.score(latest) + 0.1


def test_wrapped_partial_fit_only_without_periodic_columns():
    X = np.random.default_rng(6).uniform(0, 6, size=(200, 2))
    periodic = WrappedGMM(2, period=[2 * np.pi, None])
    assert not hasattr(periodic, "partial_fit")
    with pytest.raises(AttributeError, match="partial_fit"):
        periodic.partial_fit(X)
    assert hasattr(WrappedGMM(2, period=[None, 0.0]), "partial_fit")
    model = WrappedGMM(2, random_state=0).partial_fit(X)  # no period: a GMM
    assert np.isfinite(model.score(X))
