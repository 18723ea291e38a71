"""partial_fit: stepwise EM on the shared sufficient statistics (issue: online EM)."""

import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning

from skpbd import GMM, TPGMM, WrappedGMM
from skpbd.datasets import make_tp_demonstrations
from skpbd.frames import project
from skpbd.mixture import _online, _stats

MEANS = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 1.0], [0.0, 5.0, -2.0], [3.0, 3.0, 3.0]])


def _mixture(rng, n, shift=0.0):
    labels = rng.integers(0, len(MEANS), n)
    return MEANS[labels] + shift + rng.normal(size=(n, 3)) * [1.0, 0.5, 1.5]


@pytest.mark.parametrize("covariance_type", ["full", "diag", "tied", "spherical"])
def test_stationary_stream_matches_batch_em(covariance_type):
    """100 chunks of a 60,000-sample stream end within 0.02 nats/sample (held out)
    of batch EM with n_init=3."""
    rng = np.random.default_rng(0)
    X, held_out = _mixture(rng, 60_000), _mixture(rng, 20_000)
    batch = GMM(4, covariance_type=covariance_type, n_init=3, random_state=0).fit(X)
    online = GMM(4, covariance_type=covariance_type, random_state=0)
    for chunk in np.array_split(X, 100):
        online.partial_fit(chunk)
    assert online.n_batch_iter_ == 100
    gap = batch.score(held_out) - online.score(held_out)
    assert gap < 0.02, gap


def test_first_call_is_fit_on_its_chunk_and_fit_starts_over():
    rng = np.random.default_rng(1)
    chunk = _mixture(rng, 500)
    online = GMM(3, random_state=0).partial_fit(chunk)
    batch = GMM(3, random_state=0).fit(chunk)
    np.testing.assert_array_equal(online.means_, batch.means_)
    assert online.n_batch_iter_ == 1
    online.partial_fit(_mixture(rng, 500))
    assert online.n_batch_iter_ == 2
    online.fit(chunk)
    assert online.n_batch_iter_ == 0 and online._running_stats_ is None
    np.testing.assert_array_equal(online.means_, batch.means_)
    # partial_fit after fit continues from the fitted parameters.
    online.partial_fit(chunk)
    assert online.n_batch_iter_ == 1


def test_running_mean_schedule_is_the_average_of_the_chunk_statistics():
    """learning_decay=1, learning_offset=1: rho_t = 1/(t+1), the running statistic
    is the plain average of every chunk's statistic (computed by hand here)."""
    rng = np.random.default_rng(2)
    chunks = [_mixture(rng, 400) for _ in range(4)]
    model = GMM(2, random_state=0, learning_decay=1.0, learning_offset=1.0)
    model.partial_fit(chunks[0])
    history = []
    for chunk in chunks:
        data = model._em_data(chunk) if chunk is not chunks[0] else None
        if data is not None:
            _, resp = model._e_step(data)
            history.append((chunk, resp))
            model.partial_fit(chunk)
    # Rebuild: the first chunk's statistic at the first fit, then each chunk's at
    # the parameters it met; all weighed 1 / 4.
    first = GMM(2, random_state=0).fit(chunks[0])
    _, resp0 = first._e_step(first._em_data(chunks[0]))
    parts = [(chunks[0], resp0)] + history
    stats = [
        _stats.scale(_stats.accumulate(_stats.FrameData(c), r), 1 / len(c))
        for c, r in parts
    ]
    total = stats[0]
    for s in stats[1:]:
        total = _stats.add(total, s)
    expected = _stats.scale(total, 1 / len(stats))
    running = model._running_stats_
    np.testing.assert_allclose(running.count, expected.count, rtol=1e-12)
    np.testing.assert_allclose(running.location, expected.location, rtol=1e-10)
    np.testing.assert_allclose(running.cov, expected.cov, rtol=1e-10)


def test_step_sizes():
    model = GMM(learning_decay=0.7, learning_offset=3.0, forgetting=0.1)
    rho = [_online.step_size(model, t) for t in (1, 10, 1000)]
    np.testing.assert_allclose(rho[:2], [4.0**-0.7, 13.0**-0.7], rtol=1e-15)
    assert rho[2] == 0.1  # the forgetting floor


@pytest.mark.parametrize(
    "param, value",
    [
        ("learning_decay", 0.5),
        ("learning_decay", 1.2),
        ("learning_offset", 0.5),
        ("forgetting", 1.0),
        ("forgetting", -0.1),
    ],
)
def test_schedule_parameters_are_validated(param, value):
    with pytest.raises(ValueError, match=param):
        GMM(2, **{param: value}).partial_fit(
            np.random.default_rng(0).normal(size=(9, 2))
        )


def test_features_and_outputs_are_checked_across_calls():
    rng = np.random.default_rng(3)
    model = GMM(2, random_state=0).partial_fit(rng.normal(size=(50, 3)))
    with pytest.raises(ValueError, match="features"):
        model.partial_fit(rng.normal(size=(50, 4)))
    with pytest.raises(ValueError, match="every call to partial_fit or in none"):
        model.partial_fit(rng.normal(size=(50, 2)), rng.normal(size=50))
    pd = pytest.importorskip("pandas")
    named = GMM(2, random_state=0).partial_fit(
        pd.DataFrame(rng.normal(size=(50, 2)), columns=["a", "b"])
    )
    with pytest.raises(ValueError, match="feature names"):
        named.partial_fit(pd.DataFrame(rng.normal(size=(50, 2)), columns=["b", "a"]))


def test_drifting_stream_with_forgetting_beats_a_frozen_model():
    """A mixture whose means drift by 6 along the stream: with forgetting, the
    held-out log-likelihood on the latest segment beats the model frozen halfway."""
    rng = np.random.default_rng(4)
    n_chunks, size = 80, 500
    model = GMM(4, random_state=0, forgetting=0.2)
    frozen = None
    for i in range(n_chunks):
        shift = 6.0 * i / (n_chunks - 1)
        model.partial_fit(_mixture(rng, size, shift))
        if i == n_chunks // 2:
            frozen = GMM.from_parameters(
                model.weights_, model.means_, model.covariances_
            )
    latest = _mixture(rng, 5000, 6.0)
    assert model.score(latest) > frozen.score(latest) + 1.0


def test_wrapped_stream_across_the_wrap():
    """A periodic component centred on the wrap: chunk statistics in either chart
    merge into the batch answer (within 0.02 nats/sample held out)."""
    rng = np.random.default_rng(5)
    period = 2 * np.pi

    def draw(n):
        phase = np.mod(rng.normal(0.0, 0.4, n) + rng.integers(0, 2, n) * np.pi, period)
        return np.column_stack([phase, np.cos(phase) + 0.1 * rng.normal(size=n)])

    X, held_out = draw(20_000), draw(5_000)
    kwargs = dict(period=[period, None], random_state=0)
    batch = WrappedGMM(2, n_init=3, **kwargs).fit(X)
    online = WrappedGMM(2, **kwargs)
    for chunk in np.array_split(X, 50):
        online.partial_fit(chunk)
    assert batch.score(held_out) - online.score(held_out) < 0.02


def test_tpgmm_one_demonstration_at_a_time():
    """Fed one demonstration per call, TPGMM reproduces new situations within
    1.25x the error of a batch fit on all of them."""
    data = make_tp_demonstrations(n_demos=8, n_steps=100, random_state=0)
    local = project(data.y, data.frames)
    t = data.X[:100]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        batch = TPGMM(5, random_state=0).fit(data.X, local)
        online = TPGMM(5, random_state=0)
        for n in range(8):
            rows = slice(100 * n, 100 * (n + 1))
            online.partial_fit(data.X[rows], local[rows])
    situations = data.task.sample_frames(10, random_state=1)
    errors = {"batch": [], "online": []}
    for frames in situations:
        truth = data.task.trajectory(t[:, 0], frames)
        for name, model in (("batch", batch), ("online", online)):
            path = model.predict(t, frames)
            errors[name].append(np.linalg.norm(path - truth, axis=1).mean())
    ratio = np.median(errors["online"]) / np.median(errors["batch"])
    assert ratio < 1.25, ratio


@pytest.mark.parametrize("noise", ["diagonal", "isotropic"])
def test_mfa_stream_matches_batch(noise):
    """MFA.partial_fit runs the ECME M-step on the running statistics."""
    from skpbd import MFA

    rng = np.random.default_rng(6)
    loadings = rng.normal(size=(2, 8, 2))
    centres = rng.normal(scale=4.0, size=(2, 8))

    def draw(n):
        k = rng.integers(0, 2, n)
        factors = rng.normal(size=(n, 2))
        return (
            centres[k]
            + np.einsum("nij,nj->ni", loadings[k], factors)
            + 0.3 * (rng.normal(size=(n, 8)))
        )

    X, held_out = draw(20_000), draw(5_000)
    batch = MFA(2, n_factors=2, noise=noise, n_init=3, random_state=0).fit(X)
    online = MFA(2, n_factors=2, noise=noise, random_state=0)
    for chunk in np.array_split(X, 40):
        online.partial_fit(chunk)
    assert batch.score(held_out) - online.score(held_out) < 0.02
