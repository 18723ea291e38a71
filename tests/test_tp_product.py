"""The TP product at the extremes (issue 11, families 3, 7, 8, 9) and its lanes."""

import tracemalloc
import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning

from skpbd.datasets import make_tp_demonstrations
from skpbd.frames import from_affine, project, relative_inverse
from skpbd.mixture import GMM, TPGMM, _tp_product

EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def task():
    data = make_tp_demonstrations(n_demos=6, n_steps=80, random_state=0)
    tp = TPGMM(n_components=4, random_state=0).fit(data.X, project(data.y, data.frames))
    return data, tp


def _frames():
    return np.stack(
        [
            from_affine(np.array([[1.4, 0.7], [-0.3, 0.6]]), np.array([-0.2, 0.3])),
            from_affine(np.array([[0.9, -0.5], [0.6, 1.2]]), np.array([2.4, 0.8])),
        ]
    )


def _translated(frames, shift):
    """The frames moved by ``shift``, and the same frames at the origin: the
    exact offsets ``fl(b + s) - s`` of the rounded translated frames (Sterbenz)."""
    moved = frames.copy()
    moved[..., :2, 2] += shift
    base = moved.copy()
    base[..., :2, 2] -= shift
    return moved, base


@pytest.mark.parametrize("shift", [1e6, 1e9, 1e12, 1e200, -3e300])
@pytest.mark.parametrize("per_query", [False, True])
def test_translation_equivariance(task, shift, per_query):
    """Moving every frame by s moves the mean by s and leaves the covariance:
    before the product was centred, the covariance was off by 4e-8 at 1e6, 16% at
    1e12 and by 1e67 at 1e200."""
    data, tp = task
    t = np.linspace(0, 1, 7)[:, None]
    frames = data.task.sample_frames(7, random_state=4) if per_query else _frames()
    moved, base = _translated(frames, np.array([shift, -0.5 * shift]))
    mean, cov = tp.predict(t, moved, return_cov=True)
    mean0, cov0 = tp.predict(t, base, return_cov=True)
    offset = np.array([shift, -0.5 * shift])
    # The mean is rounded at the magnitude of s, the covariance at its own.
    np.testing.assert_allclose(mean, mean0 + offset, rtol=4 * EPS, atol=0)
    scale = np.abs(cov0).max(axis=(1, 2), keepdims=True)
    assert (np.abs(cov - cov0) <= 1e-13 * scale).all()
    np.testing.assert_allclose(
        tp.predict_proba(t, moved), tp.predict_proba(t, base), rtol=1e-13, atol=1e-15
    )
    if not per_query:
        gmm, gmm0 = tp.to_gmm(moved), tp.to_gmm(base)
        np.testing.assert_allclose(gmm.covariances_, gmm0.covariances_, rtol=1e-13)


@pytest.mark.parametrize("shift", [0.0, 1e6])
@pytest.mark.parametrize("exponent", [-332, -100, 0, 100, 332])
def test_one_query_equals_the_batch_at_every_scale(task, exponent, shift):
    """The one-query lane is the batch code: equal rows for covariances scaled
    by 2^(2e) (1e-200 to 1e200) and frames translated by 1e6, and both scale
    exactly as the frames do (y -> c y: mean c m, covariance c^2 C)."""
    data, tp = task
    c = 2.0**exponent
    t = np.linspace(0, 1, 5)[:, None]
    for frames in (_frames(), data.task.sample_frames(5, random_state=9)):
        scaled = frames.copy()
        scaled[..., :2, :] *= c
        scaled[..., :2, 2] += shift * c
        rows = tp.transform(t, scaled)
        for n in range(5):
            one = scaled if scaled.ndim == 3 else scaled[n]
            row = tp.transform(t[n : n + 1], one)[0]
            np.testing.assert_allclose(row[:2], rows[n, :2], rtol=1e-13, atol=0)
            # The kernel's covariance is exact to eps * CANCELLATION_LIMIT of its
            # scale (its polynomial form); the lanes differ only by BLAS rounding.
            cov_scale = np.abs(rows[n, 2:]).max()
            assert (np.abs(row[2:] - rows[n, 2:]) <= 2e-11 * cov_scale).all()
        unit = frames.copy()
        unit[..., :2, 2] += shift
        ref = tp.transform(t, unit)
        np.testing.assert_allclose(rows[:, :2], c * ref[:, :2], rtol=1e-12, atol=0)
        cov_scale = np.abs(ref[:, 2:]).max(axis=1, keepdims=True)
        assert (
            np.abs(rows[:, 2:] - c**2 * ref[:, 2:]) <= 1e-12 * c**2 * cov_scale
        ).all()


def test_cache_holds_the_last_situation_only(task, monkeypatch):
    """The product of the last shared frames is built once; other frames rebuild
    it, and the answers do not depend on what was cached before."""
    data, tp = task
    t = np.linspace(0, 1, 4)[:, None]
    a, b = _frames(), data.task.sample_frames(random_state=5)
    first = tp.predict(t, a)
    calls = []
    build = _tp_product.situation
    monkeypatch.setattr(
        _tp_product, "situation", lambda *args: calls.append(1) or build(*args)
    )
    for _ in range(3):
        np.testing.assert_array_equal(tp.predict(t[:1], a), first[:1])
    assert calls == []
    np.testing.assert_allclose(tp.predict(t, b), tp.to_gmm(b).predict(t), rtol=1e-13)
    np.testing.assert_array_equal(tp.predict(t, a), first)
    assert len(calls) == 3  # b, to_gmm(b), a again


def test_product_module_is_transform_then_product(task):
    """_tp_product.situation equals an independent per-component loop: every
    frame's Gaussian through blkdiag(1, A), [0, b] by hand, then the product of
    the densities in information form (numpy's inverse)."""
    _, tp = task
    frames = _frames()
    model = _tp_product.frame_model(
        tp.weights_, tp.means_, tp.precisions_cholesky_, tp.n_features_in_
    )
    sit = _tp_product.situation(model, *relative_inverse(frames))
    covariances = sit.covariances()
    for k in range(tp.n_components):
        info, prec = np.zeros(3), np.zeros((3, 3))
        for j in range(2):
            m = np.eye(3)
            m[1:, 1:] = frames[j, :2, :2]
            off = np.r_[0.0, frames[j, :2, 2]]
            lam = np.linalg.inv(m @ tp.covariances_[k, j] @ m.T)
            prec += lam
            info += lam @ (m @ tp.means_[k, j] + off)
        cov = np.linalg.inv(prec)
        np.testing.assert_allclose(covariances[k], cov, rtol=1e-12, atol=0)
        np.testing.assert_allclose(sit.global_means()[k], cov @ info, rtol=1e-12)
    np.testing.assert_array_equal(sit.reference, frames[0, :2, 2])


def test_one_identity_frame_is_a_gmm_through_the_product():
    """A TPGMM with one identity frame passed explicitly (the product path) and
    the same frame moved by 1e9 predict as the GMM (moved by 1e9)."""
    data = make_tp_demonstrations(n_demos=4, n_steps=60, random_state=1)
    tp = TPGMM(n_components=3, random_state=0).fit(data.X, data.y[:, None, :])
    gmm = GMM(n_components=3, init_params="time", random_state=0).fit(data.X, data.y)
    t = np.linspace(0, 1, 23)[:, None]
    m_gmm, c_gmm = gmm.predict(t, return_cov=True)
    moved = np.eye(3)[None].copy()
    moved[0, :2, 2] = 1e9
    for frames, offset in ((np.eye(3)[None], 0.0), (moved, 1e9)):
        m, c = tp.predict(t, frames, return_cov=True)
        np.testing.assert_allclose(
            m - offset, m_gmm, rtol=0, atol=1e-10 + 4 * EPS * 1e9
        )
        np.testing.assert_allclose(c, c_gmm, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(
            tp.predict_proba(t, frames), gmm.predict_proba(t), atol=1e-10
        )


@pytest.mark.parametrize(
    ("shape", "n_components"), [((50, 199), 2), ((200, 2, 40), 10)]
)
def test_memory_is_linear_in_the_covariances(shape, n_components):
    """Fit and predict stay within a few times the model's size: before, the
    situation map took O(P^2 K D^4) (24 GiB for D = 199, 3.8 GB for D = 40)."""
    rng = np.random.default_rng(0)
    X = np.linspace(0, 1, shape[0])[:, None]
    y = rng.standard_normal(shape) + X.reshape((-1,) + (1,) * (len(shape) - 1))
    d, p = shape[-1], shape[1] if len(shape) == 3 else 1
    frames = np.broadcast_to(np.eye(d + 1), (p, d + 1, d + 1))
    tracemalloc.start()
    try:
        tp = TPGMM(n_components, max_iter=3, tol=0.0, random_state=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            tp.fit(X, y)
        mean = tp.predict(X[:5], frames)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert mean.shape == (5, shape[-1]) and np.isfinite(mean).all()
    assert peak < 200e6, f"peak {peak / 1e6:.0f} MB"


def test_large_query_of_a_one_frame_model_names_X():
    """A one-frame model has no frames to blame: a query of 1e300 is answered
    finitely or refused with a message about X."""
    data = make_tp_demonstrations(n_demos=3, n_steps=40, random_state=0)
    tp = TPGMM(n_components=2, random_state=0).fit(data.X, data.y)
    for frames in (None, np.eye(3)[None]):
        try:
            mean = tp.predict([[1e300]], frames)
        except ValueError as err:
            message = str(err)
            assert "quer" in message or message.startswith("X: "), message
            if frames is None:
                assert "frame" not in message, message
        else:
            assert np.isfinite(mean).all()


def test_complex_input_is_refused(task):
    """Complex frames and complex local observations are refused, not truncated."""
    data, tp = task
    t = np.linspace(0, 1, 3)[:, None]
    frames = _frames().astype(complex)
    frames[0, 0, 0] += 1j
    for call in (
        lambda: tp.predict(t, frames),
        lambda: tp.predict(t[:1], frames[None]),
        lambda: tp.to_gmm(frames),
        lambda: tp.predict_proba(t, frames.tolist()),
    ):
        with pytest.raises((TypeError, ValueError), match="frames must .*real"):
            call()
    local = project(data.y, data.frames).astype(complex)
    with pytest.raises((TypeError, ValueError), match="y must .*real"):
        TPGMM(2).fit(data.X, local + 1j)


def test_two_inputs_equal_the_moment_form():
    """With two input columns (the stacked terms then have two columns), the
    terms read from the information factor predict as the product mixture's GMM
    (covariance-form terms, ``_gmr.precompute``), for shared and per-query
    frames and for one query."""
    data = make_tp_demonstrations(n_demos=6, n_steps=80, random_state=0)
    rng = np.random.default_rng(0)
    X = np.hstack([data.X, rng.normal(size=(len(data.X), 1))])
    tp = TPGMM(n_components=4, random_state=0).fit(X, project(data.y, data.frames))
    q = X[:7]
    shared = data.task.sample_frames(random_state=3)
    moving = data.task.sample_frames(7, random_state=5)
    mean, cov = tp.predict(q, shared, return_cov=True)
    m_gmm, c_gmm = tp.to_gmm(shared).predict(q, return_cov=True)
    m_tol, c_tol = 1e-12 * np.abs(m_gmm).max(), 1e-11 * np.abs(c_gmm).max()
    np.testing.assert_allclose(mean, m_gmm, rtol=0, atol=m_tol)
    np.testing.assert_allclose(cov, c_gmm, rtol=0, atol=c_tol)
    row = tp.transform(q[:1], shared)[0]
    np.testing.assert_allclose(row[:2], mean[0], rtol=0, atol=m_tol)
    np.testing.assert_allclose(row[2:], cov[0].ravel(), rtol=0, atol=c_tol)
    mean, cov = tp.predict(q, moving, return_cov=True)
    for n in range(7):
        m_n, c_n = tp.to_gmm(moving[n]).predict(q[n : n + 1], return_cov=True)
        np.testing.assert_allclose(
            mean[n], m_n[0], rtol=0, atol=1e-12 * np.abs(m_n).max()
        )
        np.testing.assert_allclose(
            cov[n], c_n[0], rtol=0, atol=1e-11 * np.abs(c_n).max()
        )
