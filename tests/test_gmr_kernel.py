"""The one GMR kernel: far queries against exact rational arithmetic, the one-row
lane against the batch at scales 1e-200 to 1e200, the information-form term
builder, and the bool guard of the feature indices (issue 9, issue 11 families 1
and 10)."""

import warnings
from fractions import Fraction

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning

from skpbd import _gmr
from skpbd.mixture import GMM, MFA

COVARIANCE_TYPES = ("full", "diag", "tied", "spherical")


def exact_gmr_1d(weights, means, covs, x):
    """GMR of one scalar input (column 0) in exact rational arithmetic.

    The squared distances, their differences between components, the component
    means and the deviations are exact Fractions of the stored floats; only the
    log-weights and log-determinants (float logs of the stored floats) and the
    final exponentials are rounded. Returns mean (D_out,), cov (D_out, D_out),
    h (K,) as floats.
    """
    x = Fraction(float(x))
    k, d = means.shape
    out = range(1, d)
    vals, mus, sigs = [], [], []
    for i in range(k):
        var = Fraction(float(covs[i, 0, 0]))
        mu_in = Fraction(float(means[i, 0]))
        c = Fraction(float(np.log(weights[i]) - 0.5 * np.log(covs[i, 0, 0])))
        vals.append(c - (x - mu_in) ** 2 / var / 2)
        cross = [Fraction(float(covs[i, o, 0])) for o in out]
        mus.append(
            [
                Fraction(float(means[i, o])) + cr / var * (x - mu_in)
                for o, cr in zip(out, cross, strict=True)
            ]
        )
        sigs.append(
            [
                [
                    Fraction(float(covs[i, a, b])) - cross[a - 1] * cross[b - 1] / var
                    for b in out
                ]
                for a in out
            ]
        )
    best = max(vals)
    rel = []
    for v in vals:
        diff = v - best
        rel.append(-np.inf if diff < -1e300 else float(diff))
    h = np.exp(rel)
    h /= h.sum()
    hf = [Fraction(float(w)) for w in h]
    mean = [sum(hf[i] * mus[i][a] for i in range(k)) for a in range(d - 1)]
    cov = [
        [
            sum(
                hf[i] * (sigs[i][a][b] + (mus[i][a] - mean[a]) * (mus[i][b] - mean[b]))
                for i in range(k)
            )
            for b in range(d - 1)
        ]
        for a in range(d - 1)
    ]
    return (
        np.array([float(m) for m in mean]),
        np.array([[float(c) for c in row] for row in cov]),
        h,
    )


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 1, 300)[:, None]
    y = np.c_[np.sin(6 * t[:, 0]), np.cos(6 * t[:, 0])]
    return t, y + 0.05 * rng.normal(size=(300, 2))


def _models(data):
    t, y = data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        models = [
            GMM(3, covariance_type=c, random_state=0).fit(t, y)
            for c in COVARIANCE_TYPES
        ]
        models.append(MFA(3, n_factors=1, random_state=0).fit(t, y))
    return models


@pytest.mark.parametrize("q", [1e154, -1e154, 1e200, -3e250, 1e300, 1e8, 4e15])
def test_far_query_matches_exact_arithmetic(data, q):
    # Family 1 of issue 11: predict([[1e154]]) was [nan, nan]. The answer is
    # finite and is the exact one: far away the component whose input variance
    # is largest wins (full, diag, spherical, MFA), or, with equal variances
    # (tied), the one the linear term favours, which the rounded distances lose.
    for model in _models(data):
        want_mean, want_cov, want_h = exact_gmr_1d(
            model.weights_, model.means_, model.covariances_, q
        )
        if not np.isfinite(want_mean).all() or not np.isfinite(want_cov).all():
            with pytest.raises(ValueError, match="overflows"):
                model.predict([[q]], return_cov=True)
            continue
        x = np.array([[q]])
        for lane in (x, np.array([[q], [0.5]])):  # one row, and a batch
            mean, cov = model.predict(lane, return_cov=True)
            scale = np.abs(want_mean).max()
            np.testing.assert_allclose(
                mean[0], want_mean, rtol=1e-12, atol=1e-12 * scale
            )
            np.testing.assert_allclose(
                cov[0], want_cov, rtol=1e-9, atol=1e-12 * np.abs(want_cov).max()
            )
            np.testing.assert_allclose(
                model.predict_proba(lane)[0], want_h, rtol=1e-9, atol=1e-300
            )
        rows = model.transform(x)
        assert np.isfinite(rows).all()
        np.testing.assert_allclose(rows[0, :2], want_mean, rtol=1e-12)


def test_near_queries_match_exact_arithmetic(data):
    for model in _models(data):
        for q in (-0.3, 0.2, 0.71, 1.4, 40.0):
            want_mean, want_cov, want_h = exact_gmr_1d(
                model.weights_, model.means_, model.covariances_, q
            )
            mean, cov = model.predict([[q]], return_cov=True)
            np.testing.assert_allclose(mean[0], want_mean, rtol=1e-11, atol=1e-13)
            np.testing.assert_allclose(cov[0], want_cov, rtol=1e-9, atol=1e-15)


def test_far_log_marginal_is_finite_where_representable(data):
    model = _models(data)[0]
    near = model.score_samples([[0.5]])
    far = model.score_samples([[1e6], [1e100]])
    assert np.isfinite(far).all() and (far < near).all() and far[1] < far[0]
    # Exactly: log p(x) = log sum_i pi_i N(x | mu_i, s_i); far, the widest wins.
    var = model.covariances_[:, 0, 0]
    i = np.argmax(var)
    x = Fraction(1e100)
    maha = float(
        (x - Fraction(float(model.means_[i, 0]))) ** 2 / Fraction(float(var[i]))
    )
    want = np.log(model.weights_[i]) - 0.5 * (np.log(2 * np.pi * var[i]) + maha)
    np.testing.assert_allclose(far[1], want, rtol=1e-12)


def _scaled_model(c, covariance_type_like="full"):
    """A 3-component model of [t, y1, y2] with covariances c * base."""
    rng = np.random.default_rng(4)
    a = rng.normal(size=(3, 3, 3))
    base = a @ np.swapaxes(a, 1, 2) + 0.3 * np.eye(3)
    means = rng.normal(size=(3, 3)) * np.sqrt(c)
    return GMM.from_parameters([0.2, 0.5, 0.3], means, base * c, n_features_in=1)


@pytest.mark.parametrize("c", [1e-200, 1e-100, 1e-20, 1.0, 1e20, 1e100, 1e200])
def test_one_row_lane_equals_batch_at_every_scale(c):
    model = _scaled_model(c)
    sd = np.sqrt(c)
    queries = np.r_[
        sd * np.array([0.0, 0.3, -1.7, 30.0, 1e3, 1e5, -1e9]),
        np.array([1e-200, -1e-100, 1.0, 1e100, 1e154, -1e200]),
    ][:, None]
    mean, cov = model.predict(queries, return_cov=True)
    proba = model.predict_proba(queries)
    for n in range(len(queries)):
        m1, c1 = model.predict(queries[n : n + 1], return_cov=True)
        np.testing.assert_allclose(
            m1[0], mean[n], rtol=1e-12, atol=1e-14 * np.abs(mean[n]).max()
        )
        np.testing.assert_allclose(
            c1[0], cov[n], rtol=1e-12, atol=1e-14 * np.abs(cov[n]).max()
        )
        np.testing.assert_allclose(
            model.predict_proba(queries[n : n + 1])[0],
            proba[n],
            rtol=1e-12,
            atol=1e-300,
        )
        assert np.isfinite(m1).all() and np.isfinite(c1).all()
        # And the answer is the exact one.
        want_mean, want_cov, _ = exact_gmr_1d(
            model.weights_, model.means_, model.covariances_, queries[n, 0]
        )
        np.testing.assert_allclose(
            m1[0],
            want_mean,
            rtol=1e-9,
            atol=1e-11 * np.abs(want_mean).max() + 1e-11 * sd,
        )
        np.testing.assert_allclose(
            c1[0], want_cov, rtol=1e-8, atol=1e-11 * np.abs(want_cov).max()
        )


def test_overflowing_answer_is_refused_not_inf():
    model = _scaled_model(1.0)
    with pytest.raises(ValueError, match="overflows"):
        model.predict([[1.7e308]], return_cov=True)
    with pytest.raises(ValueError, match="overflows"):
        model.predict(np.array([[1.7e308], [0.0]]), return_cov=True)


def test_precision_builder_equals_covariance_builder():
    rng = np.random.default_rng(5)
    a = rng.normal(size=(2, 4, 4, 4))  # a query axis of 2, K = 4, D = 4
    covs = a @ np.swapaxes(a, -1, -2) + 0.5 * np.eye(4)
    means = rng.normal(size=(2, 4, 4))
    weights = np.full((2, 4), 0.25)
    x = rng.normal(size=(2, 2))
    for lead in (slice(None), 0):  # with and without the query axis
        w, m, s = weights[lead], means[lead], covs[lead]
        q = x if lead != 0 else x[:1]
        by_cov = _gmr.precompute(w, m, s, [3, 1], [0, 2])
        by_prec = _gmr.precompute_precision(w, m, np.linalg.inv(s), [3, 1], [0, 2])
        for got, want in zip(
            _gmr.moments(by_prec, q), _gmr.moments(by_cov, q), strict=True
        ):
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(
            _gmr.log_input_weights(by_prec, q)[1],
            _gmr.log_input_weights(by_cov, q)[1],
            rtol=1e-11,
        )


def test_per_query_terms_far_queries_match_shared_terms():
    model = _scaled_model(1.0)
    x = np.array([[0.2], [1e154], [-1e200]])
    w, m, s = (
        np.broadcast_to(a, (3,) + a.shape)
        for a in (model.weights_, model.means_, model.covariances_)
    )
    shared = _gmr.precompute(
        model.weights_, model.means_, model.covariances_, [0], [1, 2]
    )
    per_query = _gmr.precompute(w, m, s, [0], [1, 2])
    for got, want in zip(
        _gmr.moments(per_query, x), _gmr.moments(shared, x), strict=True
    ):
        np.testing.assert_allclose(got, want, rtol=1e-12)


def test_feature_indices_refuse_bools():
    # Family 10 of issue 11: condition(X_in, [True]) took the bool as column 1.
    rng = np.random.default_rng(6)
    gmm = GMM(2, random_state=0).fit(rng.normal(size=(100, 3)))
    for bad in ([True], [0, True], True, [np.True_]):
        with pytest.raises(TypeError, match="boolean mask of length 3"):
            gmm.condition([[0.0]], bad)
    with pytest.raises(TypeError, match="out_features"):
        gmm.condition([[0.0]], [1], [False, True])
    # A mask of the right length is the documented alternative.
    by_mask = gmm.condition([[0.3, 0.1]], [True, False, True])
    by_index = gmm.condition([[0.3, 0.1]], [0, 2])
    np.testing.assert_array_equal(by_mask.mean, by_index.mean)
    np.testing.assert_array_equal(
        gmm.marginalize([False, True, True]).means_, gmm.marginalize([1, 2]).means_
    )
    with pytest.raises(TypeError, match="features"):
        gmm.marginalize([True])


def test_wrapped_gmr_refuses_what_overflows_instead_of_averaging():
    from skpbd.mixture import WrappedGMM

    rng = np.random.default_rng(9)
    t = rng.uniform(0, 1, 300)[:, None]
    y = np.c_[np.mod(6 * t[:, 0], 2 * np.pi), np.cos(6 * t[:, 0])]
    model = WrappedGMM(3, period=[None, 2 * np.pi, None], random_state=0).fit(t, y)
    assert np.isfinite(model.predict([[0.4], [1e3]], return_cov=True)[1]).all()
    for lane in (np.array([[1e200]]), np.array([[1e200], [0.5]])):
        with pytest.raises(ValueError, match="too far"):
            model.predict(lane)
        with pytest.raises(ValueError, match="too far"):
            model.predict_proba(lane)


def test_total_covariance_is_the_centred_law_and_exactly_symmetric():
    # The pieces the wrapped model calls: within + sum_i h_i d_i d_i^T against
    # a direct einsum, lower triangle a copy of the upper, inputs untouched.
    rng = np.random.default_rng(11)
    for k, d, b in ((1, 1, 3), (4, 3, 7), (6, 5, 300)):
        h = rng.uniform(size=(k, b))
        h /= h.sum(axis=0)
        dev = rng.normal(size=(k, d, b)) * 10.0 ** rng.integers(-3, 4, size=(1, d, 1))
        a = rng.normal(size=(b, d, d))
        within = (a @ np.swapaxes(a, 1, 2)).reshape(b, d * d).T.copy()
        kept = within.copy(), dev.copy()
        got = _gmr.total_covariance(h, dev, within)
        want = within.T.reshape(b, d, d) + np.einsum("kb,kib,kjb->bij", h, dev, dev)
        scale = np.abs(want).max(axis=(1, 2))[:, None, None]
        np.testing.assert_allclose(got / scale, want / scale, rtol=1e-13, atol=1e-14)
        np.testing.assert_array_equal(got, np.swapaxes(got, 1, 2))
        np.testing.assert_array_equal(within, kept[0])
        np.testing.assert_array_equal(dev, kept[1])


@pytest.mark.parametrize("n", [2, 200, 1224, 1500])
def test_blocks_of_every_size_match_the_one_row_lane(n, monkeypatch):
    # Blocks of 512 queries (K = 3, 1 + 2 columns: 9 rows), so that both
    # products of the lift (an einsum for 512 columns, a GEMM for the partial
    # last blocks) occur: each query as the one-row lane computes it.
    monkeypatch.setattr(_gmr, "_BLOCK_ELEMENTS", 9 * 512)
    model = _scaled_model(1.0)
    x = np.linspace(-3.0, 3.0, n)[:, None]
    mean, cov = model.predict(x, return_cov=True)
    for i in np.unique(np.linspace(0, n - 1, 9).astype(int)):
        m1, c1 = model.predict(x[i : i + 1], return_cov=True)
        np.testing.assert_allclose(mean[i], m1[0], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(cov[i], c1[0], rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(cov[i], cov[i].T)


def test_kept_block_buffers_are_per_thread_and_not_returned(monkeypatch):
    # The batch kernel keeps its block buffers per thread between calls
    # (_gmr._kept_buffer): results are copies (a later call leaves them), and
    # models predicting in several threads at once get their serial answers.
    from concurrent.futures import ThreadPoolExecutor

    monkeypatch.setattr(_gmr, "_BLOCK_ELEMENTS", 9 * 300)
    models = [_scaled_model(c) for c in (1e-3, 1.0, 1e3)]
    x = np.linspace(-3.0, 3.0, 4000)[:, None]
    want = [m.predict(x * np.sqrt(c), return_cov=True) for m, c in
            zip(models, (1e-3, 1.0, 1e3), strict=True)]  # fmt: skip
    kept = [w[1].copy() for w in want]
    models[0].predict(-x, return_cov=True)
    for w, k in zip(want, kept, strict=True):
        np.testing.assert_array_equal(w[1], k)

    def run(i):
        return models[i % 3].predict(x * np.sqrt((1e-3, 1.0, 1e3)[i % 3]), True)

    with ThreadPoolExecutor(3) as pool:
        got = list(pool.map(run, range(12)))
    for i, (mean, cov) in enumerate(got):
        np.testing.assert_allclose(mean, want[i % 3][0], rtol=1e-13)
        np.testing.assert_allclose(cov, want[i % 3][1], rtol=1e-13)
