"""The log-domain normalizer of skpbd._numeric against scipy's logsumexp."""

import numpy as np
from scipy.special import logsumexp, softmax

from skpbd._numeric import NEGLIGIBLE_LOG, exp_normalize_columns


def _columns(rng, k=6, n=400):
    """Log-values whose columns mix near, far (below e^-40) and -inf entries."""
    w = rng.normal(scale=30.0, size=(k, n)) - 5.0
    w[0, :50] = -np.inf  # a zero weight
    w[:, 50] = -np.inf  # a column of zero weights
    w[1, 60:70] = 1e5  # one term dominating by far
    return w


def test_negligible_terms_are_zero_and_the_rest_is_exact():
    w = _columns(np.random.default_rng(0))
    with np.errstate(invalid="ignore"):  # the column of zero weights
        exact = softmax(w, axis=0)
        log_norm = logsumexp(w, axis=0)
    for negligible in (None, NEGLIGIBLE_LOG):
        e = w.copy()
        total, peak = exp_normalize_columns(e, negligible)
        finite = np.isfinite(log_norm)  # all but the column of zero weights
        assert np.isfinite(e).all() and np.isfinite(peak).all()
        assert (total[~finite] < 1e-300).all() and (total[finite] >= 1.0).all()
        resp = e[:, finite] / total[finite]
        # The log-normalizer to a few ulp of its magnitude, whatever is dropped.
        got = np.log(total[finite]) + peak[finite]
        np.testing.assert_allclose(got, log_norm[finite], rtol=1e-14)
        # Responsibilities: every weight to 1e-13 of the column's largest (1).
        assert np.abs(resp - exact[:, finite]).max() < 1e-13
    # What is dropped is exactly zero, and only what is below e^-40 of the peak.
    e = w.copy()
    exp_normalize_columns(e, NEGLIGIBLE_LOG)
    shifted = w - np.where(np.isfinite(w.max(axis=0)), w.max(axis=0), 0.0)
    assert (e[shifted <= NEGLIGIBLE_LOG] == 0.0).all()
    assert (e[shifted > NEGLIGIBLE_LOG] > 0.0).all()


def test_dropping_negligible_terms_moves_a_sum_by_at_most_an_ulp():
    # 26 terms at e^-40 beside a 1: below half an ulp of the sum, as documented.
    w = np.full((27, 1), NEGLIGIBLE_LOG - 1e-9)
    w[0] = 0.0
    total, _ = exp_normalize_columns(w.copy(), NEGLIGIBLE_LOG)
    full, _ = exp_normalize_columns(w.copy())
    assert abs(total[0] - full[0]) <= np.spacing(1.0)
