"""The log-domain normalizer of skpbd._numeric against scipy's logsumexp."""

import numpy as np
from scipy.special import logsumexp, softmax

from skpbd._numeric import EXP_FLOOR, exp_normalize_columns


def _columns(rng, k=6, n=400):
    """Log-values whose columns mix near, far (below EXP_FLOOR) and -inf entries."""
    w = rng.normal(scale=300.0, size=(k, n)) - 5.0
    w[0, :50] = -np.inf  # a zero weight
    w[:, 50] = -np.inf  # a column of zero weights
    w[1, 60:70] = 1e5  # one term dominating by far
    return w


def test_normalizer_matches_logsumexp_and_softmax():
    w = _columns(np.random.default_rng(0))
    with np.errstate(invalid="ignore"):  # the column of zero weights
        exact = softmax(w, axis=0)
        log_norm = logsumexp(w, axis=0)
    e = w.copy()
    total, peak = exp_normalize_columns(e)
    finite = np.isfinite(log_norm)  # all but the column of zero weights
    assert np.isfinite(e).all() and np.isfinite(peak).all()
    assert (total[finite] >= 1.0).all()
    # The all -inf column: every entry at the floor, a tiny positive total.
    floor_total = w.shape[0] * np.exp(EXP_FLOOR)
    np.testing.assert_allclose(total[~finite], floor_total, rtol=1e-14)
    # The log-normalizer to a few ulp of its magnitude.
    got = np.log(total[finite]) + peak[finite]
    np.testing.assert_allclose(got, log_norm[finite], rtol=1e-14)
    # Responsibilities: every weight to 1e-13 of the column's largest (1); what
    # the floor clips is below exp(EXP_FLOOR) ~ 1e-304.
    resp = e[:, finite] / total[finite]
    assert np.abs(resp - exact[:, finite]).max() < 1e-13
