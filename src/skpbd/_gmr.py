"""Gaussian mixture regression: the one conditioning kernel.

Conditioning a mixture on some of its columns is split in two:

* a **term builder** turns a model into per-component terms, :class:`GMRTerms`:
  the input marginals (whitening factor, mean, log-determinant, log-weight) and
  the per-component linear regressions ``mu_i^O(x) = A_i x + b_i`` with their
  Schur complements (eq. 3.1.1-3.1.3, 3.0.4). :func:`precompute` builds them
  from a joint Gaussian (GMM, MFA through its full covariances),
  :func:`precompute_information` from the Cholesky factor of joint precisions
  and the whitened means (a TP product, :func:`skpbd._gauss.information_factor`;
  :func:`precompute_precision` factorizes precisions for it); the wrapped model
  adds its lattice images on top (``mixture._wrapped_gmr``);
* the **kernel** below turns terms and queries into the log input weights
  ``log h_i(x)`` (eq. 3.0.5, normalized in the log domain), the component means
  (eq. 3.0.3) and the moment-matched mean (eq. 3.0.8) and covariance (eq. 3.0.14
  in the centred form of the law of total covariance,
  ``sum_i h_i Sigma_i^O + sum_i h_i (mu_i^O - mu)(mu_i^O - mu)^T``, which equals
  eq. 3.0.14 algebraically but does not subtract two large numbers), or the
  whole conditional mixture (eq. 3.0.7).

One query and a batch are two sizes of the same code path: arrays are
component-major with the queries last, ``(K, ..., B)``, so that one matrix
product gives every component's whitened input and mean for a block of B
queries (B = 1 for a control tick).

Far queries. The whitened distance ``|W_i (x - mu_i)|^2`` overflows once the
query is about 1e154 standard deviations away, and long before that
``x - mu_i`` rounds to ``x`` and forgets the means. Queries whose best component
is more than :data:`FAR_MAHALANOBIS` away get their log-weights as quadratics in
``s``, the query's distance from the centre of the inputs, with O(1)
coefficients: ``log p_i = A_i s^2 + B_i s + C_i``; differences to the best
component are taken coefficient by coefficient before ``s`` multiplies them, so
equal covariances (whose quadratic terms cancel exactly) are decided by the
linear term as the exact arithmetic decides them.

Terms may carry a leading query axis ``(N, K, ...)`` (one mixture per query, as in
the task-parameterized model with moving frames); queries are then matched to the
mixtures row by row.
"""

from __future__ import annotations

import contextlib
import functools
import math
from typing import NamedTuple

import numpy as np

from . import _gauss
from ._numeric import EXP_FLOOR, exp_normalize, exp_normalize_columns
from ._parallel import single_threaded_blas, thread_buffer

__all__ = [
    "FAR_MAHALANOBIS",
    "GMRTerms",
    "conditional_mixture",
    "log_input_weights",
    "moments",
    "normalize",
    "precompute",
    "precompute_information",
    "precompute_precision",
    "total_covariance",
]

# Half squared Mahalanobis distance of a query to its best component beyond which
# the log-weights are taken as quadratics in the query's scale (module notes):
# the direct form loses about EPS * 1e8 ~ 2e-8 in a log-weight there, and every
# other component is then more than 1e4 standard deviations away as well.
FAR_MAHALANOBIS = 1e8

# Elements of a block's lifted inputs and means, (K D_in + K D_out) x block:
# 2**18 (2 MiB; K = 10, D = 1 + 3: 6553 queries) amortizes the ~30 numpy calls
# per block: for 10k queries 6-8% less CPU than 2**17 and 12-15% less than
# 2**16 (measured, interleaved), the caches notwithstanding. The block's
# buffers are kept by the thread between calls (:func:`_kept_buffer`).
_BLOCK_ELEMENTS = 2**18

# Fewest queries in a block (a few numpy calls per block amortized).
_MIN_BLOCK = 256

# Queries of a block whose lift is an einsum rather than a GEMM: OpenBLAS
# writes a GEMM's output 2-3x slower when its row stride is a multiple of 4 KiB
# (cache-set aliasing: 512, 1024, 2048 queries, measured); elsewhere the GEMM
# takes half the einsum's time (one BLAS thread, K = 10, D_in = 1 and 2).
_ALIASED_COLUMNS = 512

# Queries up to which the between-term of the covariance is one einsum over
# every entry instead of D_out einsums over the rows of its upper triangle: for
# small blocks the calls cost more than the entries (one row, D_out = 2: 4.4
# us instead of 9.3 us; 200 queries, K = 5-10, D_out = 2-3: 11-24 us instead of
# 15-27 us; the rows win from ~1000 queries on: 60 against 89 us, measured).
_FEW_QUERIES = 256

_HALF = float(np.sqrt(0.5))


class GMRTerms(NamedTuple):
    """Everything GMR needs about one mixture and one input/output split.

    Shapes are given without the optional leading query axis ``N``.

    Attributes
    ----------
    log_weights : ndarray of shape (K,)
    mean_in : ndarray of shape (K, D_in)
    inv_chol_in : ndarray of shape (K, D_in, D_in)
        A whitening factor ``W_i`` of the input marginals,
        ``W_i^T W_i = (Sigma_i^I)^{-1}`` (the inverse Cholesky factor when built
        by :func:`precompute`).
    log_det_in : ndarray of shape (K,)
        ``log |Sigma_i^I|``.
    slope : ndarray of shape (K, D_out, D_in)
        ``A_i = Sigma_i^OI (Sigma_i^I)^{-1}`` (eq. 3.1.17).
    offset : ndarray of shape (K, D_out)
        ``b_i = mu_i^O - A_i mu_i^I`` (eq. 3.1.18).
    cond_cov : ndarray of shape (K, D_out, D_out)
        Schur complements (eq. 3.0.4).
    log_const : ndarray of shape (K,)
        ``log pi_i - (log |Sigma_i^I| + D_in log 2 pi) / 2``.
    stacked : ndarray of shape (K * D_in + K * D_out, D_in) or None
        ``W_i / sqrt(2)`` for every component, then the slopes ``A_i``: one
        product with the queries gives the halved whitened inputs and the
        component means. None with a query axis.
    stacked_offset : ndarray of shape (K * D_in + K * D_out,) or None
        ``-W_i mu_i^I / sqrt(2)``, then the offsets ``b_i``.
    far_floor : float
        ``max(log_const) - FAR_MAHALANOBIS``: a query whose best log-weight is
        below it is far from every component (module notes).
    row_bound : float
        Queries with ``|x|_inf`` below it take the one-row lane (see
        :func:`_row_bound`); 0 with a query axis.
    cond_flat : ndarray of shape (K, D_out * D_out) or None
        ``cond_cov`` flattened (a view); None with a query axis.
    """

    log_weights: np.ndarray
    mean_in: np.ndarray
    inv_chol_in: np.ndarray
    log_det_in: np.ndarray
    slope: np.ndarray
    offset: np.ndarray
    cond_cov: np.ndarray
    log_const: np.ndarray | None = None
    stacked: np.ndarray | None = None
    stacked_offset: np.ndarray | None = None
    far_floor: float = -np.inf
    row_bound: float = 0.0
    cond_flat: np.ndarray | None = None


def _log_weights(weights: np.ndarray) -> np.ndarray:
    """``log pi_i`` (``-inf`` for a zero weight, without a warning)."""
    with np.errstate(divide="ignore"):
        return np.log(weights)


def _terms(log_weights, mean_in, whiten, log_det_in, *regression, stacked=None):
    """:class:`GMRTerms` with the derived fields filled in.

    ``regression`` is ``(slope, offset, cond_cov)``; ``stacked`` the pair
    ``(stacked, stacked_offset)`` of shared terms when the builder has them,
    else they are built here.
    """
    slope, offset, cond_cov = regression
    d_in = mean_in.shape[-1]
    log_const = log_det_in + d_in * _gauss.LOG_2PI
    log_const *= -0.5
    log_const += log_weights
    stacked_offset = cond_flat = None
    if mean_in.ndim == 2:
        k, d_out = offset.shape
        if stacked is None:
            white_mean = (whiten @ mean_in[..., None])[..., 0]
            stacked = (
                np.concatenate(
                    [whiten.reshape(k * d_in, d_in) * _HALF, slope.reshape(-1, d_in)]
                ),
                np.concatenate([white_mean.reshape(-1) * -_HALF, offset.reshape(-1)]),
            )
        stacked, stacked_offset = stacked
        cond_flat = cond_cov.reshape(k, d_out * d_out)
    far_floor = float(log_const.max()) - FAR_MAHALANOBIS
    bound = _row_bound(stacked, stacked_offset)
    return GMRTerms(
        log_weights, mean_in, whiten, log_det_in, slope, offset, cond_cov, log_const,
        stacked, stacked_offset, far_floor, bound, cond_flat,
    )  # fmt: skip


def _row_bound(stacked: np.ndarray | None, stacked_offset: np.ndarray | None) -> float:
    """A ``|x|_inf`` below which the one-row lane cannot overflow.

    Below it every entry of ``stacked @ x + stacked_offset`` is under 1e150 in
    magnitude, so its squares are finite; the row lane hands larger queries to
    the block path, which handles them (module notes). The row sums of
    ``|stacked|`` are bounded by ``sqrt(D_in)`` times its Frobenius norm, and the
    largest offset by the offsets' norm (two dot products).
    """
    if stacked is None:
        return 0.0
    norm = math.sqrt(stacked.shape[1] * np.vdot(stacked, stacked))
    room = 1e150 - math.sqrt(np.vdot(stacked_offset, stacked_offset))
    return room / norm if room > 0 and norm > 0 else 0.0


def precompute(
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    in_idx,
    out_idx,
) -> GMRTerms:
    """Term builder of a joint Gaussian mixture for one input/output split.

    Parameters
    ----------
    weights : ndarray of shape (..., K)
    means : ndarray of shape (..., K, D)
    covariances : ndarray of shape (..., K, D, D)
    in_idx, out_idx : sequence of int
        Disjoint column indices of the inputs and outputs.

    Returns
    -------
    GMRTerms
    """
    in_idx = np.asarray(in_idx, dtype=np.intp)
    out_idx = np.asarray(out_idx, dtype=np.intp)
    slope, offset, cond_cov, chol_in = _gauss.regression(
        means, covariances, in_idx, out_idx
    )
    return _terms(
        _log_weights(weights),
        np.ascontiguousarray(means[..., in_idx]),
        _gauss.inv_cholesky(chol_in),
        _gauss.log_det_from_cholesky(chol_in),
        slope,
        offset,
        cond_cov,
    )


def precompute_precision(
    weights: np.ndarray,
    means: np.ndarray,
    precisions: np.ndarray,
    in_idx,
    out_idx,
) -> GMRTerms:
    """Term builder from joint precision matrices ``Lambda_i = Sigma_i^{-1}``.

    The precisions, outputs first, are factorized and handed with the means to
    :func:`precompute_information`.

    Parameters
    ----------
    weights : ndarray of shape (..., K)
    means : ndarray of shape (..., K, D)
    precisions : ndarray of shape (..., K, D, D)
        Symmetric positive definite.
    in_idx, out_idx : sequence of int
        Disjoint column indices of the inputs and outputs.

    Returns
    -------
    GMRTerms
        Equal to ``precompute(weights, means, inv(precisions), ...)`` up to
        rounding.
    """
    order = np.concatenate([np.asarray(out_idx, np.intp), np.asarray(in_idx, np.intp)])
    chol = _gauss.cholesky(
        precisions[..., order[:, None], order], name="joint precision"
    )
    neg_inv_t = -_gauss.inv_cholesky(chol).swapaxes(-1, -2)
    factor = np.concatenate(
        [chol, -(means[..., None, order] @ chol), neg_inv_t], axis=-2
    )
    return precompute_information(_log_weights(weights), factor, len(out_idx))


def precompute_information(
    log_weights: np.ndarray, factor: np.ndarray, n_out: int
) -> GMRTerms:
    """Term builder from the Cholesky factor of joint precisions, outputs first.

    Conditioning in the information form. With the joint precision ``Lambda =
    L L^T`` over ``[x_O, x_I]``, ``L = [[L_OO, 0], [L_IO, L_II]]``, and the
    whitened mean ``w = L^T mu``: ``p(x_O | x_I)`` has the precision
    ``Lambda_OO = L_OO L_OO^T``, so the Schur complement (eq. 3.0.4) is
    ``L_OO^{-T} L_OO^{-1}``, the slope ``A_i = -Lambda_OO^{-1} Lambda_OI =
    -L_OO^{-T} L_IO^T`` and the offset ``b_i = mu_O - A_i mu_I = L_OO^{-T}
    w_O``; the input marginal has the precision ``L_II L_II^T`` (the Schur
    complement of ``Lambda_OO``), whitening factor ``W_i = L_II^T``, whitened
    mean ``w_I`` and mean ``L_II^{-T} w_I``. A product of Gaussians
    (:func:`skpbd._gauss.information_factor`) yields these factors directly,
    and nothing is inverted here. Slope, offset and Schur complement are one
    product: the rows ``[L_IO; -w_O^T; -L_OO^{-T}]`` of ``factor`` (consecutive)
    times ``-L_OO^{-1}`` are ``[A_i^T; b_i^T; Sigma_i^O|I]``, written for shared
    terms with ``[W_i, -W_i mu_i^I] / sqrt(2)`` straight into the layout of
    :attr:`GMRTerms.stacked` (transposed).

    Parameters
    ----------
    log_weights : ndarray of shape (..., K)
        ``log pi_i``.
    factor : ndarray of shape (..., K, 2 D + 1, D)
        ``L`` (lower, ``L L^T`` the joint precision with the ``n_out`` outputs
        first), then the row ``-w^T = -mu^T L``, then ``-L^{-T}``: the layout
        of :func:`skpbd._gauss.information_factor`.
    n_out : int

    Returns
    -------
    GMRTerms
    """
    o = n_out
    d = factor.shape[-1]
    q = d - o
    neg_inv_t = factor[..., d + 1 :, :]  # -L^{-T}
    block = factor[..., o : d + 1 + o, :o]  # [L_IO; -w_O^T; -L_OO^{-T}]
    white = factor[..., o : d + 1, o:]  # [L_II; -w_I^T], (..., K, q + 1, D_in)
    right = neg_inv_t[..., :o, :o].swapaxes(-1, -2)  # -L_OO^{-1}
    stacked = None
    if factor.ndim == 3:  # shared terms: [stacked, stacked_offset] transposed
        k = factor.shape[0]
        both = np.empty((q + 1 + o, k * d))
        halved = both[: q + 1, : k * q].reshape(q + 1, k, q)
        np.multiply(white.transpose(1, 0, 2), _HALF, out=halved)
        regression = both[:, k * q :].reshape(q + 1 + o, k, o).transpose(1, 0, 2)
        np.matmul(block, right, out=regression)
        stacked = both[:q].T, both[q]
    else:
        regression = block @ right  # (..., K, q + 1 + o, o)
    # mu_I = L_II^{-T} w_I, from -L_II^{-T} and -w_I.
    mean_in = (neg_inv_t[..., o:, o:] @ factor[..., d, o:, None])[..., 0]
    log_det_in = np.log(white[..., :q, :].diagonal(0, -2, -1)).sum(axis=-1)
    log_det_in *= -2.0
    return _terms(
        log_weights,
        mean_in,
        white[..., :q, :].swapaxes(-1, -2),  # W^T W = L_II L_II^T
        log_det_in,
        regression[..., :q, :].swapaxes(-1, -2),
        regression[..., q, :],
        regression[..., q + 1 :, :],
        stacked=stacked,
    )


# ------------------------------------------------------------------ kernel
def _per_query(terms: GMRTerms) -> bool:
    return terms.mean_in.ndim == 3


def _kept_buffer(n: int, name: str) -> np.ndarray:
    """A float64 work buffer of ``n`` elements kept by this thread between calls
    (:func:`skpbd._parallel.thread_buffer`).

    A block's buffers are up to :data:`_BLOCK_ELEMENTS` (2 MiB) each: fresh
    ones page-fault (515 faults, +70% CPU, per 10k-query predict after a small
    fit; none when kept). Up to twice :data:`_BLOCK_ELEMENTS` are kept: ~5 MiB
    per thread that predicted (K = 10, D = 1 + 3). Under 128 KiB (glibc's
    smallest threshold for mapping fresh pages) they are fresh: they come from
    the heap without faults. Only a caller that copies its results out before
    returning may use them (:func:`_moments_blocks`).
    """
    return thread_buffer(f"gmr.{name}", n, low=2**14, high=2 * _BLOCK_ELEMENTS)


class _BlockWork:
    """The product of shared terms with blocks of queries, and its buffers.

    ``lift(x)`` is ``stacked @ x + stacked_offset`` in one product: the offsets
    are the last column of the matrix and the queries get a row of ones,
    giving every component's halved whitened input and mean (eq. 3.0.5,
    3.0.3). With inner size ``D_in + 1`` (OpenBLAS's GEMM is ~30x slower for
    inner size 1) the product is a GEMM, or an einsum for a multiple of
    :data:`_ALIASED_COLUMNS` queries. The buffers are reused by every block of
    one call (fresh pages are expensive here, DESIGN.md numerical notes).
    """

    def __init__(self, terms: GMRTerms, size: int, kept: bool = False):
        self.matrix = np.concatenate(
            [terms.stacked, terms.stacked_offset[:, None]], axis=1
        )
        x_size, v_size = (n * size for n in self.matrix.shape[::-1])
        if kept:
            self._x, self._v = _kept_buffer(x_size, "x"), _kept_buffer(v_size, "v")
        else:
            self._x, self._v = np.empty(x_size), np.empty(v_size)

    def lift(self, x: np.ndarray) -> np.ndarray:
        """``stacked @ x.T + stacked_offset``, (K * D_in + K * D_out, B)."""
        b, d_in = x.shape
        lifted = self._x[: (d_in + 1) * b].reshape(d_in + 1, b)
        lifted[:d_in] = x.T
        lifted[d_in] = 1.0
        v = self._v[: self.matrix.shape[0] * b].reshape(-1, b)
        if b % _ALIASED_COLUMNS:
            return np.matmul(self.matrix, lifted, out=v)
        return np.einsum("ri,ib->rb", self.matrix, lifted, out=v)


def _log_joint_and_means(
    terms: GMRTerms, x: np.ndarray, work: _BlockWork | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``log pi_i + log N(x | mu_i^I, Sigma_i^I)`` (K, B), ``mu_i^O(x)`` (K, D_out, B).

    Parameters
    ----------
    terms : GMRTerms
    x : ndarray of shape (B, D_in)
    work : _BlockWork, optional
        For shared terms, with buffers for blocks of at least B queries; both
        results are then views of its buffer.
    """
    b, d_in = x.shape
    if not _per_query(terms):
        k, d_out = terms.offset.shape
        nw = k * d_in
        v = (work or _BlockWork(terms, b)).lift(x)
        z = v[:nw]
        z *= z
        if d_in > 1:
            z = z.reshape(k, d_in, b).sum(axis=1)
        log_p = np.subtract(terms.log_const[:, None], z, out=z)
        return log_p, v[nw:].reshape(k, d_out, b)
    diff = x[:, None, :] - terms.mean_in  # (B, K, D_in)
    z = (terms.inv_chol_in @ diff[..., None])[..., 0]
    log_p = terms.log_const.T - 0.5 * np.einsum("bki,bki->kb", z, z)
    mu = (terms.slope @ x[:, None, :, None])[..., 0] + terms.offset  # (B, K, D_out)
    return log_p, np.moveaxis(mu, 0, -1)


def _far_log_joint(terms: GMRTerms, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Log-weights of far queries relative to their best component (module notes).

    Parameters
    ----------
    terms : GMRTerms
        Shared terms, or terms whose query axis matches ``x``.
    x : ndarray of shape (F, D_in)

    Returns
    -------
    rel : ndarray of shape (K, F)
        ``log p_i - log p_best``, at most ~0 (``-inf`` where it underflows).
    best : ndarray of shape (F,)
        ``log p_best`` (``-inf`` below the float range).
    """
    mean_in, whiten = terms.mean_in, terms.inv_chol_in
    centre = mean_in.mean(axis=-2)  # (D_in,) or (F, D_in)
    u = x - centre
    s = np.abs(u).max(axis=1)
    s[s == 0] = 1.0
    v = u / s[:, None]
    if _per_query(terms):
        wv = np.einsum("fkij,fj->kfi", whiten, v)
        wm = np.einsum("fkij,fkj->kfi", whiten, mean_in - centre[:, None, :])
        const = terms.log_const.T  # (K, F)
    else:
        wv = np.einsum("kij,fj->kfi", whiten, v)
        wm = np.einsum("kij,kj->ki", whiten, mean_in - centre)[:, None, :]
        const = terms.log_const[:, None]
    quad = -0.5 * (wv * wv).sum(axis=2)  # log p_i = quad s^2 + lin s + cst
    lin = (wv * wm).sum(axis=2)
    cst = const - 0.5 * (wm * wm).sum(axis=2)
    with np.errstate(over="ignore", invalid="ignore"):
        # The best component by the scaled log-weight (no overflow), then again by
        # the relative log-weights, which settle what rounding left open.
        best = np.argmax(quad + (lin + cst / s) / s, axis=0)
        for _ in range(2):
            pick = best[None, :], np.arange(len(s))[None, :]
            rel = ((quad - quad[pick]) * s + (lin - lin[pick])) * s
            rel += cst - np.broadcast_to(cst, rel.shape)[pick]
            rel[np.isnan(rel)] = -np.inf
            best = np.argmax(rel, axis=0)
        pick = best[None, :], np.arange(len(s))[None, :]
        top = (quad[pick] * s + lin[pick]) * s + np.broadcast_to(cst, rel.shape)[pick]
    return rel - rel[pick], top[0] + rel[pick][0]


def normalize(log_joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalized weights ``h_i`` of (K, B) log-weights, and the log-normalizer.

    Parameters
    ----------
    log_joint : ndarray of shape (K, B)
        ``log pi_i + log p_i(x_b)``; overwritten.

    Returns
    -------
    h : ndarray of shape (K, B)
        Columns sum to one (eq. 3.0.5); ``log_joint`` itself, reused.
    log_marginal : ndarray of shape (B,)
    """
    total, peak = exp_normalize_columns(log_joint)
    log_joint /= total
    return log_joint, np.log(total) + peak


def _weights(
    terms: GMRTerms,
    x: np.ndarray,
    with_marginal: bool = False,
    work: _BlockWork | None = None,
):
    """Normalized weights (K, B), log marginal (B,) or None, means (K, D_out, B).

    Callers silence overflow warnings (``np.errstate``): far queries overflow
    on purpose before the far-query branch takes them over.
    """
    log_p, mu = _log_joint_and_means(terms, x, work)
    total, peak = exp_normalize_columns(log_p)  # log_p <- exp(log_p - peak)
    h = log_p
    h /= total
    log_marginal = np.log(total) + peak if with_marginal else None
    # A far query, or one whose distances overflowed (its peak was not finite,
    # so total < 1), takes the far-query branch (module notes).
    if not (total.min() >= 1.0 and peak.min() > terms.far_floor):
        idx = np.flatnonzero(~((total >= 1.0) & (peak > terms.far_floor)))
        sub = terms if not _per_query(terms) else _take(terms, idx)
        rel, top = _far_log_joint(sub, x[idx])
        h_far, log_rel = normalize(rel.copy())
        # The normalizer floors at exp(EXP_FLOOR) ~ 1e-304; far away, that
        # times a squared deviation of up to 1e308 is not negligible: the
        # components it floored have weight exactly 0.
        h_far[rel < EXP_FLOOR] = 0.0
        h[:, idx] = h_far
        if with_marginal:
            log_marginal[idx] = top + log_rel
    return h, log_marginal, mu


def _take(terms: GMRTerms, idx: np.ndarray) -> GMRTerms:
    """Terms of the queries ``idx`` (terms with a query axis)."""
    return GMRTerms(*(f if f is None or np.ndim(f) == 0 else f[idx] for f in terms))


@functools.cache
def _mirror(d: int) -> np.ndarray:
    """For each flat entry ``(i, j)`` of a (d, d) matrix, the flat index of
    ``(min(i, j), max(i, j))``: gathering by it mirrors the upper triangle."""
    i, j = np.indices((d, d))
    return (np.minimum(i, j) * d + np.maximum(i, j)).ravel()


def total_covariance(
    h: np.ndarray, dev: np.ndarray, within: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """Eq. 3.0.14 in centred form: ``within + sum_i h_i d_i d_i^T``.

    Parameters
    ----------
    h : ndarray of shape (K, B)
        Normalized weights.
    dev : ndarray of shape (K, D_out, B)
        Deviations ``d_i = mu_i - mean`` of the component means from the mean.
    within : ndarray of shape (D_out * D_out, B)
        ``sum_i h_i Sigma_i^O``, flattened (symmetric per query; its upper
        triangle is read).
    out : ndarray of shape (B, D_out, D_out), optional
        Where to write the result.

    Returns
    -------
    ndarray of shape (B, D_out, D_out)
        Exactly symmetric.
    """
    total = within.copy()
    _add_between(h, dev, total)
    return _symmetric(total, out)


def _add_between(
    h: np.ndarray,
    dev: np.ndarray,
    total: np.ndarray,
    weighted: np.ndarray | None = None,
) -> None:
    """``total += sum_i h_i d_i d_i^T`` on the upper triangle, in place.

    Row ``o`` of the triangle, ``sum_i (h_i d_io) d_ip`` for ``p >= o``, is one
    contraction over the components batched over the queries (D_out calls,
    half the time of one einsum over all D_out^2 entries for D_out = 3); its
    entries are contiguous rows of the flattened matrix. Up to
    :data:`_FEW_QUERIES` queries it is that one einsum (fewer calls).

    Parameters
    ----------
    h : ndarray of shape (K, B)
    dev : ndarray of shape (K, D_out, B)
    total : ndarray of shape (D_out * D_out, B)
        Flattened matrices; the entries below the diagonal are not read (and
        not touched above :data:`_FEW_QUERIES` queries).
    weighted : ndarray of shape (K, D_out, B), optional
        A buffer for ``h_i d_i``.
    """
    d_out, b = dev.shape[1:]
    weighted = np.multiply(dev, h[:, None, :], out=weighted)
    if b <= _FEW_QUERIES:
        total += np.einsum("kob,kpb->opb", weighted, dev).reshape(d_out * d_out, b)
        return
    part = np.empty((d_out, b))
    for o in range(d_out):
        np.einsum("kb,kpb->pb", weighted[:, o], dev[:, o:], out=part[: d_out - o])
        total[o * d_out + o : (o + 1) * d_out] += part[: d_out - o]


def _symmetric(
    total: np.ndarray, out: np.ndarray | None = None, mirrored: np.ndarray | None = None
) -> np.ndarray:
    """(B, D, D) matrices from the upper triangles of flattened ones (D * D, B).

    The lower triangle is a copy of the upper: exactly symmetric. ``mirrored``
    (C-contiguous, the shape of ``total``) is an optional buffer.
    """
    b = total.shape[1]
    d = math.isqrt(len(total))
    if out is None:
        out = np.empty((b, d, d))
    # mode="clip" (the indices are in range): "raise" would buffer the output.
    mirrored = np.take(total, _mirror(d), axis=0, out=mirrored, mode="clip")
    out[...] = mirrored.T.reshape(b, d, d)
    return out


def _within(
    terms: GMRTerms, h: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """``sum_i h_i Sigma_i^O`` flattened, (D_out * D_out, B), into ``out``."""
    cov = terms.cond_cov
    k, d_out = cov.shape[-3], cov.shape[-1]
    if terms.cond_flat is not None:
        return np.matmul(terms.cond_flat.T, h, out=out)
    return np.einsum("kb,bkq->qb", h, cov.reshape(-1, k, d_out * d_out), out=out)


def _check_finite(values: np.ndarray) -> None:
    # A finite sum proves every entry finite; only otherwise look at each.
    if not math.isfinite(values.sum()) and not np.isfinite(values).all():
        raise ValueError(
            "The conditional mean or covariance overflows float64 at these "
            "queries (the regression lines grow past 1e308); query closer to "
            "the data or rescale it."
        )


def moments(
    terms: GMRTerms, x_in: np.ndarray, return_cov: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """Moment-matched GMR mean (eq. 3.0.8) and covariance (eq. 3.0.14).

    Parameters
    ----------
    terms : GMRTerms
    x_in : ndarray of shape (N, D_in)
    return_cov : bool, default=True

    Returns
    -------
    mean : ndarray of shape (N, D_out)
    cov : ndarray of shape (N, D_out, D_out) or None

    Raises
    ------
    ValueError
        If the answer overflows float64 (queries near 1e308 / slope).
    """
    if x_in.shape[0] == 1 and terms.stacked is not None:
        return _moments_row(terms, x_in[0])
    return _moments_blocks(terms, x_in, return_cov)


def _moments_blocks(terms: GMRTerms, x: np.ndarray, return_cov: bool):
    """:func:`moments` by blocks of queries (:data:`_BLOCK_ELEMENTS`)."""
    (n, d_in), (k, d_out) = x.shape, terms.offset.shape[-2:]
    size = max(_MIN_BLOCK, _BLOCK_ELEMENTS // (k * (d_in + d_out)))
    mean = np.empty((n, d_out))
    cov = np.empty((n, d_out, d_out)) if return_cov else None
    shared = not _per_query(terms)
    work = _BlockWork(terms, min(n, size), kept=True) if shared else None
    dd, most = d_out * d_out, min(n, size)
    if return_cov:  # flat buffers for every block of the call
        within, mirrored = _kept_buffer(dd * most, "w"), _kept_buffer(dd * most, "m")
        weighted = _kept_buffer(k * d_out * most, "hd")
    # The products are thin (inner size D_in + 1 or K): BLAS threads gain
    # nothing on them and wait for a core another process holds (measured:
    # 10k queries 3x slower on two threads under load); the limit costs ~8 us.
    blas = single_threaded_blas() if n > _MIN_BLOCK else contextlib.nullcontext()
    with blas, np.errstate(over="ignore", invalid="ignore"):
        for start in range(0, n, size):
            cols = slice(start, start + size)
            block = terms if shared else _take(terms, cols)
            h, _, mu = _weights(block, x[cols], work=work)
            m = np.einsum("kb,kob->ob", h, mu)  # eq. 3.0.8
            mean[cols] = m.T
            if return_cov:
                b = len(m[0])
                mu -= m  # the deviations, in place (mu is a work buffer)
                total = _within(block, h, within[: dd * b].reshape(dd, b))
                hd = weighted[: k * d_out * b].reshape(k, d_out, b)
                _add_between(h, mu, total, hd)  # eq. 3.0.14, centred
                _symmetric(total, cov[cols], mirrored[: dd * b].reshape(dd, b))
    _check_finite(mean)
    if return_cov:
        _check_finite(cov)
    return mean, cov


def _moments_row(terms: GMRTerms, x: np.ndarray):
    """:func:`moments` of one query (shared terms), in the fewest numpy calls.

    The control-tick size of :func:`_moments_blocks`: the same terms, eq. 3.0.8
    and the centred eq. 3.0.14 on (K,) weights. A query beyond
    :attr:`GMRTerms.row_bound` or far from every component is handed to the
    block path (its far-query branch and its checks), so both lanes give the
    same answer at every scale (tests/test_gmr_kernel.py).
    """
    values = x.tolist()
    if not -terms.row_bound < min(values) <= max(values) < terms.row_bound:
        return _moments_blocks(terms, x[None], True)  # far, or it may overflow
    k, d_out = terms.offset.shape
    nw = terms.stacked.shape[0] - k * d_out
    v = terms.stacked @ x
    v += terms.stacked_offset
    z = v[:nw]
    z *= z
    if nw > k:  # several input columns
        z = z.reshape(k, -1).sum(axis=1)
    log_p = np.subtract(terms.log_const, z, out=z)
    peak = max(log_p.tolist())  # K Python floats: cheaper than a reduction
    # As in _weights: a far query (or an overflowed one) takes the block path.
    if not peak > terms.far_floor:
        return _moments_blocks(terms, x[None], True)
    h = exp_normalize(log_p, peak)
    mu = v[nw:].reshape(k, d_out)
    mean = h @ mu  # eq. 3.0.8
    dev = mu - mean
    cov = (h @ terms.cond_flat).reshape(d_out, d_out)
    cov += (dev.T * h) @ dev  # eq. 3.0.14, centred; finite below row_bound
    cov = cov + cov.T  # exactly symmetric, as the gains' bitwise symmetry test wants
    cov *= 0.5
    return mean[None], cov[None]


def log_input_weights(
    terms: GMRTerms, x_in: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Normalized log input weights ``log h_i(x)`` (eq. 3.0.5).

    Parameters
    ----------
    terms : GMRTerms
    x_in : ndarray of shape (N, D_in)

    Returns
    -------
    log_h : ndarray of shape (N, K)
        Rows sum to one in the linear domain.
    log_marginal : ndarray of shape (N,)
        ``log p(x_in)`` under the input marginal of the mixture (``-inf`` only
        where it is below the float range, about -1.8e308).
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        h, log_marginal, _ = _weights(terms, x_in, with_marginal=True)
        return np.log(h.T), log_marginal


def input_weights(terms: GMRTerms, x_in: np.ndarray) -> np.ndarray:
    """Input weights ``h_i(x)`` (eq. 3.0.5), shape (N, K); rows sum to one."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(_weights(terms, x_in)[0].T)


def conditional_mixture(
    terms: GMRTerms, x_in: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The full conditional mixture ``p(x_O | x_I)`` (eq. 3.0.7).

    Parameters
    ----------
    terms : GMRTerms
    x_in : ndarray of shape (N, D_in)

    Returns
    -------
    weights : ndarray of shape (N, K)
    means : ndarray of shape (N, K, D_out)
    covariances : ndarray of shape (K, D_out, D_out) or (N, K, D_out, D_out)
        The Schur complements; they do not depend on the query unless the terms
        carry a query axis.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        h, _, mu = _weights(terms, x_in)
    _check_finite(mu)
    return np.ascontiguousarray(h.T), np.moveaxis(mu, -1, 0), terms.cond_cov
