"""The weighted sufficient statistics and the shared M-step (skpbd.mixture._stats).

Oracles: scikit-learn's GaussianMixture M-step from the same responsibilities,
numpy's weighted covariance, and the statistic of the whole data for merged
blocks (additivity). Tolerances are relative to the magnitude compared.
"""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.mixture._gaussian_mixture import _estimate_gaussian_parameters

from skpbd.mixture import GMM, TPGMM
from skpbd.mixture._estep import e_step, log_likelihood
from skpbd.mixture._stats import (
    COVARIANCE_TYPES,
    FrameData,
    MomentStats,
    accumulate,
    add,
    m_step,
    scale,
)

EPS = np.finfo(float).eps


def _problem(n=600, d=3, k=4, seed=0, offset=0.0):
    rng = np.random.default_rng(seed)
    Z = rng.normal(size=(n, d)) @ rng.normal(size=(d, d)) + offset
    resp = rng.dirichlet(np.ones(k), size=n)
    return Z, resp


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _full(cov, ctype, k, d):
    """scikit-learn's covariances of a type, as (K, D, D)."""
    if ctype == "full":
        return cov
    if ctype == "tied":
        return np.broadcast_to(cov, (k, d, d))
    if ctype == "diag":
        return cov[:, :, None] * np.eye(d)
    return cov[:, None, None] * np.eye(d)


@pytest.mark.parametrize("ctype", COVARIANCE_TYPES)
@pytest.mark.parametrize("offset", [0.0, 1e3])
def test_m_step_matches_sklearn_from_the_same_responsibilities(ctype, offset):
    Z, resp = _problem(offset=offset)
    k, d = resp.shape[1], Z.shape[1]
    diagonal = ctype in ("diag", "spherical")
    stats = accumulate(FrameData(Z), resp, diagonal=diagonal)
    weights, means, cov = m_step(stats, ctype, 1e-6)
    nk, sk_means, sk_cov = _estimate_gaussian_parameters(Z, resp, 1e-6, ctype)
    np.testing.assert_allclose(weights, nk / nk.sum(), rtol=1e-13)
    # sklearn's one-pass moments lose ~eps * |offset|^2 / var to cancellation;
    # ours are centred. Compare to within sklearn's accuracy.
    tol = 1e-12 * (1.0 + offset**2)
    assert _rel(means[:, 0], sk_means) < 1e-13
    assert _rel(cov[:, 0], _full(sk_cov, ctype, k, d)) < tol


def test_m_step_matches_numpy_weighted_covariance_far_from_the_origin():
    # A tight cluster 1e8 from the origin, with components whose means differ
    # by 1e4 standard deviations from the data centre. The oracle is numpy's
    # two-pass covariance of the data minus 1e8, which is exact (Sterbenz).
    Z, resp = _problem(offset=1e8)
    Z = (Z - 1e8) * 1e-3 + 1e8
    Z[:300] += 10.0
    resp[:300] = np.eye(4)[np.arange(300) % 2]
    resp[300:] = np.eye(4)[2 + np.arange(300) % 2]
    stats = accumulate(FrameData(Z), resp)
    for j in range(resp.shape[1]):
        ref = np.cov((Z - 1e8).T, aweights=resp[:, j], bias=True)
        assert _rel(stats.cov[j, 0], ref) < 1e-12
        mean = np.average(Z - 1e8, axis=0, weights=resp[:, j])
        np.testing.assert_allclose(stats.location[j, 0], mean + 1e8, rtol=2 * EPS)


@pytest.mark.parametrize("diagonal", [False, True])
@pytest.mark.parametrize("offset", [0.0, 1e6])
def test_statistic_of_two_halves_added_is_the_statistic_of_the_whole(diagonal, offset):
    Z, resp = _problem(n=1001, offset=offset)
    whole = accumulate(FrameData(Z), resp, diagonal=diagonal)
    parts = [slice(0, 377), slice(377, 1001)]
    a, b = (accumulate(FrameData(Z[s]), resp[s], diagonal=diagonal) for s in parts)
    merged = add(a, b)
    np.testing.assert_allclose(merged.count, whole.count, rtol=1e-14)
    assert _rel(merged.location, whole.location) < 1e-15
    assert _rel(merged.cov, whole.cov) < 1e-12
    # Associative and commutative to round-off, over many blocks.
    blocks = np.array_split(np.arange(1001), 7)
    stats = [accumulate(FrameData(Z[i]), resp[i], diagonal=diagonal) for i in blocks]
    total = stats[0]
    for s in stats[1:][::-1]:
        total = add(s, total)
    assert _rel(total.cov, whole.cov) < 1e-12
    assert _rel(total.location, whole.location) < 1e-15


def test_statistic_is_additive_across_blocks_with_different_centres():
    # Two blocks far apart (each centred on its own mean): still the whole.
    rng = np.random.default_rng(3)
    Z = np.r_[rng.normal(size=(300, 2)) + 50.0, rng.normal(size=(200, 2)) - 50.0]
    resp = rng.dirichlet(np.ones(3), size=500)
    whole = accumulate(FrameData(Z), resp)
    merged = add(
        accumulate(FrameData(Z[:300]), resp[:300]),
        accumulate(FrameData(Z[300:]), resp[300:]),
    )
    assert _rel(merged.cov, whole.cov) < 1e-12


def test_scale_weights_the_statistic():
    Z, resp = _problem(n=400)
    a = accumulate(FrameData(Z[:200]), resp[:200])
    b = accumulate(FrameData(Z[200:]), resp[200:])
    # Weighting samples by a factor equals scaling their statistic.
    weighted = accumulate(FrameData(Z), np.r_[0.25 * resp[:200], 3.0 * resp[200:]])
    mixed = add(scale(a, 0.25), scale(b, 3.0))
    np.testing.assert_allclose(mixed.count, weighted.count, rtol=1e-14)
    assert _rel(mixed.cov, weighted.cov) < 1e-12
    assert _rel(mixed.location, weighted.location) < 1e-15
    zero = scale(a, 0.0)
    assert _rel(add(zero, b).cov, b.cov) < 1e-15


def test_diagonal_statistic_is_the_diagonal_of_the_full_one():
    Z, resp = _problem(n=5000, d=5)
    full = accumulate(FrameData(Z), resp)
    diag = accumulate(FrameData(Z), resp, diagonal=True)
    assert diag.diagonal and not full.diagonal
    np.testing.assert_allclose(
        diag.cov, np.diagonal(full.cov, axis1=-2, axis2=-1), rtol=1e-13
    )
    with pytest.raises(ValueError, match="diagonal=False"):
        m_step(diag, "full", 0.0)
    with pytest.raises(ValueError, match="same shapes"):
        add(diag, full)


def test_frames_are_statistics_of_each_frame_with_shared_responsibilities():
    rng = np.random.default_rng(1)
    n, q, p, d, k = 300, 1, 3, 2, 4
    Z = rng.normal(size=(n, q + p * d))
    resp = rng.dirichlet(np.ones(k), size=n)
    stats = accumulate(FrameData(Z, n_frames=p, n_in=q), resp)
    assert stats.mean.shape == (k, p, q + d) and stats.cov.shape == (k, p, 3, 3)
    for j in range(p):
        frame = np.c_[Z[:, :q], Z[:, q + j * d : q + (j + 1) * d]]
        one = accumulate(FrameData(frame), resp)
        assert _rel(stats.cov[:, j], one.cov[:, 0]) < 1e-13
        assert _rel(stats.location[:, j], one.location[:, 0]) < 1e-15


def test_empty_component_has_a_finite_statistic_and_positive_weight():
    Z, resp = _problem(n=100, k=3)
    resp[:, 2] = 0.0
    stats = accumulate(FrameData(Z), resp)
    assert stats.count[2] == 0.0
    weights, means, cov = m_step(stats, "full", 1e-6)
    assert np.isfinite(means).all() and np.isfinite(cov).all()
    assert 0.0 < weights[2] < 1e-15
    np.testing.assert_allclose(cov[2, 0], 1e-6 * np.eye(3), rtol=1e-12)
    both = add(stats, stats)
    assert np.isfinite(both.mean).all() and np.isfinite(both.cov).all()


def test_regularization_and_eigenvalue_floor_on_the_computed_covariance():
    Z, resp = _problem()
    stats = accumulate(FrameData(Z), resp)
    _, _, plain = m_step(stats, "full", 0.0)
    _, _, reg = m_step(stats, "full", 0.5)
    np.testing.assert_allclose(reg - plain, 0.5 * np.eye(3) + 0 * plain, atol=1e-14)
    _, _, floored = m_step(stats, "full", 0.0, eigenvalue_floor=10.0)
    assert np.linalg.eigvalsh(floored).min() >= 10.0 * (1 - 1e-12)
    _, _, tied = m_step(stats, "tied", 0.0)
    nk = stats.count
    pooled = np.einsum("k,kij->ij", nk, stats.cov[:, 0]) / nk.sum()
    assert _rel(tied[:, 0], np.broadcast_to(pooled, tied[:, 0].shape)) < 1e-14


def test_e_step_matches_sklearn_and_tpgmm_with_one_frame_is_a_gmm():
    rng = np.random.default_rng(2)
    t = np.linspace(0, 1, 400)[:, None]
    y = np.c_[np.sin(6 * t[:, 0]), np.cos(4 * t[:, 0])] + 0.05 * rng.normal(
        size=(400, 2)
    )
    gmm = GMM(4, init_params="time", tol=1e-8, max_iter=300).fit(t, y)
    tp = TPGMM(4, tol=1e-8, max_iter=300).fit(t, y[:, None, :])
    assert gmm.n_iter_ == tp.n_iter_
    assert _rel(tp.means_[:, 0], gmm.means_) < 1e-10
    assert _rel(tp.covariances_[:, 0], gmm.covariances_) < 1e-10
    # The E-step kernel against scikit-learn's on the same parameters.
    from sklearn.mixture import GaussianMixture

    sk = GaussianMixture(4).fit(np.c_[t, y])
    sk.weights_, sk.means_, sk.covariances_ = (
        gmm.weights_,
        gmm.means_,
        gmm.covariances_,
    )
    sk.precisions_cholesky_ = gmm.precisions_cholesky_
    data = FrameData(np.c_[t, y])
    params = (gmm.weights_, gmm.means_, gmm.precisions_cholesky_)
    ll = log_likelihood(data, *params)
    assert _rel(ll, sk.score_samples(np.c_[t, y])) < 1e-12
    log_norm, resp = e_step(data, *params)
    assert _rel(log_norm, ll) < 1e-15
    assert np.abs(resp - sk.predict_proba(np.c_[t, y])).max() < 1e-12


def test_moment_stats_is_a_plain_tuple():
    s = MomentStats(np.ones(2), np.zeros((2, 1, 3)), np.zeros((2, 1, 3, 3)))
    count, mean, cov, origin = s
    assert count.shape == (2,) and origin == 0.0 and not s.diagonal
    assert s.location is not None and s.location.shape == mean.shape
