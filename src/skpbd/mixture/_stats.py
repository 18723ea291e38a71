"""Weighted sufficient statistics of Gaussian components, and the M-step from them.

Every Gaussian mixture of skpbd (GMM of any covariance type, TPGMM per frame,
WrappedGMM over its lattice images) reduces its data and responsibilities to the
same statistics per component (and frame): the weighted count ``n_k = sum_n
r_nk``, mean ``m_k = sum_n r_nk x_n / n_k`` and covariance ``C_k = sum_n r_nk
(x_n - m_k)(x_n - m_k)^T / n_k`` (report eq. 2.0.6-2.0.8). They are kept in this
centred form, never as raw second moments, so that they stay accurate far from
the origin and combine without cancellation:

* :func:`accumulate` computes them from data and responsibilities with two
  matrix products (no array of per-sample, per-component matrices; the
  cancellation fallback runs in cache-sized blocks of samples): the sums of
  :func:`moment_sums`, which the blocked E-step also takes block by block,
  finished by :func:`from_sums`;
* :func:`add` merges two statistics (two blocks of data, two workers of a
  distributed EM, the running and the new statistic of online EM): the
  statistic of two halves of the data, added, is that of the whole to round-off;
* :func:`scale` multiplies the weight of a statistic (stepwise EM, forgetting);
* :func:`m_step` turns a statistic into weights, means and regularized
  covariances of a covariance type (eq. 2.0.6-2.0.8, 2.1.1-2.1.2).

``FrameData`` is the data both steps of the blocked EM read: centred, samples
last, one block of rows per frame (one frame for a plain GMM).
"""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import numpy as np

from .. import _gauss
from .._numeric import BLOCK_ELEMENTS, CANCELLATION_LIMIT, TINY_COUNT
from .._parallel import single_threaded_blas

__all__ = [
    "COVARIANCE_TYPES",
    "FrameData",
    "MomentStats",
    "accumulate",
    "add",
    "from_sums",
    "m_step",
    "moment_sums",
    "scale",
]

COVARIANCE_TYPES = ("full", "diag", "tied", "spherical")
_TINY = float(np.finfo(float).tiny)  # a spread of 0 still flags any offset mean


class FrameData:
    """Data of one or more frames, centred on the data mean, samples last.

    The joint rows ``[x, y^(1), ..., y^(P)]`` of a TPGMM are seen as ``P``
    frames ``z^(j) = [x, y^(j)]`` of ``Dj = n_in + D`` columns each (the inputs
    repeated in every frame); a plain mixture is one frame of all its columns.
    Centring makes the one-pass moments of :func:`accumulate` and the
    Mahalanobis distances of the E-step accurate; the shift is undone in the
    means.

    Parameters
    ----------
    Z : ndarray of shape (N, n_in + P * D)
    n_frames : int, default=1
        ``P``.
    n_in : int, default=0
        Columns shared by every frame (the inputs ``x``); ignored for one frame.

    Attributes
    ----------
    augmented : ndarray of shape (P, Dj + 1, N)
        ``[z^(j) - shift_j; 1]`` per frame, C-contiguous (a view of
        :meth:`moment_features` once those are built).
    centered : ndarray of shape (P, Dj, N)
        ``z^(j) - shift_j``, a view of ``augmented``.
    shift : ndarray of shape (P, Dj)
        The subtracted mean.
    n_samples, n_frames, dim : int
        ``N``, ``P`` and ``Dj``.
    """

    def __init__(self, Z: np.ndarray, n_frames: int = 1, n_in: int = 0):
        n, width = Z.shape
        p = n_frames
        q = n_in if p > 1 else 0
        d = (width - q) // p
        dj = q + d
        self.n_samples, self.n_frames, self.dim = n, p, dj
        self.augmented = np.empty((p, dj + 1, n))
        z = self.augmented[:, :dj]
        if p == 1:
            mean = Z.mean(axis=0)
            np.subtract(Z.T, mean[:, None], out=z[0])
        else:
            # Contiguous rows: the mean (pairwise sums) and the centring run
            # several times faster than on the rows of Z (measured).
            z_t = Z.T.copy()
            mean = z_t.mean(axis=1)
            np.subtract(z_t[:q], mean[:q, None], out=z[:, :q])
            np.subtract(
                z_t[q:].reshape(p, d, n), mean[q:].reshape(p, d, 1), out=z[:, q:]
            )
        self.augmented[:, dj] = 1.0
        self.centered = z
        self.shift = np.empty((p, dj))
        self.shift[:, :q] = mean[:q]
        self.shift[:, q:] = mean[q:].reshape(p, d)
        self._features: dict[bool, np.ndarray] = {}
        self._work: dict[str, np.ndarray] = {}

    def work(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A work array of the E-step, kept between EM iterations.

        Re-allocating the (K, N) responsibilities at every iteration costs page
        faults that, for a few thousand samples, took longer than the
        normalization itself (measured).
        """
        arr = self._work.get(name)
        if arr is None or arr.shape != shape:
            arr = self._work[name] = np.empty(shape)
        return arr

    def moment_features(self, diagonal: bool = False) -> np.ndarray:
        """Every sample's features of the M-step's sums, built on first use and kept.

        Parameters
        ----------
        diagonal : bool, default=False
            Second moments: only the squares ``z_a^2``.

        Returns
        -------
        ndarray of shape (P (Dj + 1) + P T, N)
            The rows of ``augmented`` (``[z^(j) - shift_j; 1]`` frame after
            frame), then per frame ``z_a z_b`` for ``b >= a`` (row-major upper
            triangle, ``T = Dj (Dj + 1) / 2``), or ``z_a^2`` (``T = Dj``). Kept
            because EM multiplies the same features by new responsibilities in
            every M-step: one GEMM with them gives every component's count,
            mean and scatter (the O(N Dj^2) memory of the fit). The first one
            built takes ``augmented`` in (which becomes a view of it), so the
            data are not held twice.
        """
        feats = self._features.get(diagonal)
        if feats is None:
            p, dj, n = self.n_frames, self.dim, self.n_samples
            rows = p * (dj + 1)
            t = dj if diagonal else dj * (dj + 1) // 2
            feats = np.empty((rows + p * t, n))
            feats[:rows] = self.augmented.reshape(rows, n)
            if not self._features:
                self.augmented = feats[:rows].reshape(p, dj + 1, n)
                self.centered = self.augmented[:, :dj]
            z = self.centered
            second = feats[rows:].reshape(p, t, n)
            if diagonal:
                np.square(z, out=second)
            else:
                row = 0
                for a in range(dj):  # a block of rows per a: z_a z_b, b >= a
                    np.multiply(
                        z[:, a : a + 1], z[:, a:], out=second[:, row : row + dj - a]
                    )
                    row += dj - a
            self._features[diagonal] = feats
        return feats


class MomentStats(NamedTuple):
    """Weighted count, mean and covariance of every component (and frame).

    ``G`` is the frame axis ``(P,)`` of :class:`FrameData` (``P = 1`` for a
    plain mixture) or empty; every function here accepts any ``G``.

    Attributes
    ----------
    count : ndarray of shape (K,)
        ``n_k = sum_n r_nk``.
    mean : ndarray of shape (K, *G, D)
        ``sum_n r_nk x_n / n_k - origin``: the mean relative to ``origin``.
    cov : ndarray of shape (K, *G, D, D), or (K, *G, D) when diagonal
        ``sum_n r_nk (x_n - m_k)(x_n - m_k)^T / n_k`` (the biased weighted
        covariance), or its diagonal.
    origin : ndarray broadcastable to ``mean``, or float, default=0.0
        Reference point of ``mean`` (:func:`accumulate` uses the data centre).
        Keeping it apart makes the difference of two means, in :func:`add`,
        exact to round-off of the means' own size, not of the origin's: blocks
        of data far from 0 merge as accurately as data near 0.

    The divisions use ``n_k + TINY_COUNT`` so that an empty component has a
    finite statistic (mean at the origin, covariance 0).
    """

    count: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    origin: np.ndarray | float = 0.0

    @property
    def diagonal(self) -> bool:
        """True when ``cov`` holds the variances only."""
        return self.cov.ndim == self.mean.ndim

    @property
    def location(self) -> np.ndarray:
        """The component means ``origin + mean``, (K, *G, D)."""
        return self.origin + self.mean


@cache
def _full_from_upper(dim: int) -> np.ndarray:
    """For every entry of a ``dim x dim`` symmetric matrix (row-major), its
    position in the row-major upper triangle of :meth:`FrameData.products`."""
    i, j = np.triu_indices(dim)
    position = np.empty((dim, dim), dtype=np.intp)
    position[i, j] = position[j, i] = np.arange(len(i))
    return position.ravel()


def moment_sums(
    data: FrameData,
    r: np.ndarray,
    cols: slice = slice(None),
    diagonal: bool = False,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Weighted sums of the features of :meth:`FrameData.moment_features`.

    One matrix product with the samples as the inner dimension; BLAS blocks it
    for the cache. The sums of consecutive blocks of samples add up to those
    of all of them: the blocked E-step takes them block by block while the
    responsibilities are in cache (:func:`skpbd.mixture._estep.e_step_stats`).

    Parameters
    ----------
    data : FrameData
    r : ndarray of shape (K, B)
        Weights of the samples ``cols``, components first.
    cols : slice, default=slice(None)
        The samples, ``B`` of them.
    diagonal : bool, default=False
        Squares only as second moments.
    out : ndarray of shape (K, F), optional
        Where to write the sums.

    Returns
    -------
    ndarray of shape (K, F)
        ``sum_n r_kn f_n`` of the ``F = P (Dj + 1) + P T`` features: per frame
        the weighted sums of ``z`` and the count ``sum_n r_kn``, then the
        second moments.
    """
    feats = data.moment_features(diagonal)
    return np.matmul(r, feats[:, cols].T, out=out)


def accumulate(
    data: FrameData, resp: np.ndarray, diagonal: bool = False
) -> MomentStats:
    """The statistic of data weighted by responsibilities (eq. 2.0.6-2.0.8).

    One-pass moments about the data centre ``data.shift``, from two matrix
    products of the responsibilities with the data's features (built once per
    data and kept, see :meth:`FrameData.products`); components (and frames) whose
    mean is so far from that centre, relative to their spread, that the
    one-pass covariance would cancel (``CANCELLATION_LIMIT``) are recomputed
    from centred differences, also block by block.

    Parameters
    ----------
    data : FrameData
    resp : ndarray of shape (N, K)
        Non-negative weights (responsibilities); every frame shares them.
    diagonal : bool, default=False
        Accumulate the variances only (enough for ``'diag'`` and
        ``'spherical'``; ``D`` products per sample instead of ``D (D + 1) / 2``).

    Returns
    -------
    MomentStats
        ``mean`` (K, P, Dj) about ``origin = data.shift`` (1, P, Dj), ``cov``
        (K, P, Dj, Dj) or (K, P, Dj).

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.mixture._stats import FrameData, accumulate
    >>> Z = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 8.0]])
    >>> stats = accumulate(FrameData(Z), np.ones((3, 1)))
    >>> stats.location[0, 0], np.allclose(stats.cov[0, 0], np.cov(Z.T, bias=True))
    (array([2., 4.]), True)
    """
    r = resp.T
    with single_threaded_blas():  # a thin product (see single_threaded_blas)
        sums = moment_sums(data, r, diagonal=diagonal)
    # The counts are the sums of feature 1 (a sum over the samples of (N, K)
    # responsibilities costs numpy more than this whole product, measured).
    return from_sums(data, sums, sums[:, data.dim].copy(), r, diagonal)


def from_sums(
    data: FrameData,
    sums: np.ndarray,
    count: np.ndarray,
    r: np.ndarray,
    diagonal: bool = False,
) -> MomentStats:
    """The statistic from the sums of :func:`moment_sums` over all the samples.

    Parameters
    ----------
    data : FrameData
    sums : ndarray of shape (K, F)
        As :func:`moment_sums` returns them (overwritten).
    count : ndarray of shape (K,)
        ``sum_n r_kn``: the blocked E-step sums each block's apart (numpy's
        pairwise sum, the order of the M-step this replaced), :func:`accumulate`
        takes the sums of feature 1.
    r : ndarray of shape (K, N)
        The weights they were taken with: the few components (and frames)
        whose one-pass covariance would cancel are recomputed from them.
    diagonal : bool, default=False

    Returns
    -------
    MomentStats
        As :func:`accumulate`.
    """
    p, dj, _ = data.centered.shape
    k = sums.shape[0]
    nk = count + TINY_COUNT
    sums /= nk[:, None]  # every moment divided by the count at once
    means_c = sums[:, : p * (dj + 1)].reshape(k, p, dj + 1)[:, :, :dj]  # a view
    second = sums[:, p * (dj + 1) :].reshape(k, p, -1)
    if diagonal:
        cov = second - means_c**2
        var = cov
    else:
        cov = np.take(second, _full_from_upper(dj), axis=2).reshape(k, p, dj, dj)
        cov -= means_c[..., :, None] * means_c[..., None, :]
        var = cov.reshape(k, p, dj * dj)[..., :: dj + 1]  # the diagonals, a view
    spread = np.maximum(var, _TINY)
    cancels = np.square(means_c) > CANCELLATION_LIMIT * spread
    if cancels.any():
        kk, pp = np.nonzero(cancels.any(-1))
        exact = _centred_scatter(data, r, kk, pp, means_c[kk, pp], diagonal)
        exact /= nk[kk].reshape((-1,) + (1,) * (exact.ndim - 1))
        cov[kk, pp] = exact if diagonal else _gauss.symmetrize(exact)
    if diagonal:
        np.maximum(cov, 0.0, out=cov)
    return MomentStats(count, means_c, cov, data.shift[None])


def _centred_scatter(data, r, kk, pp, centre, diagonal) -> np.ndarray:
    """``sum_n r_nk (z_n - m)(z_n - m)^T`` (or its diagonal) for the pairs
    ``(kk, pp)`` of component and frame, block by block: (B, Dj, Dj) or (B, Dj)."""
    dj, n = data.dim, data.n_samples
    b = len(kk)
    out = np.zeros((b, dj) if diagonal else (b, dj, dj))
    step = max(256, BLOCK_ELEMENTS // (b * dj))
    for start in range(0, n, step):
        cols = slice(start, start + step)
        diff = data.centered[pp, :, cols] - centre[:, :, None]  # (B, Dj, block)
        weights = r[kk, cols]
        if diagonal:
            out += np.einsum("bn,bdn->bd", weights, diff**2)
        else:
            diff *= np.sqrt(weights)[:, None, :]
            out += diff @ np.swapaxes(diff, 1, 2)
    return out


def add(a: MomentStats, b: MomentStats) -> MomentStats:
    """The statistic of the union of the data behind ``a`` and ``b``.

    Chan, Golub and LeVeque's pairwise update: with ``delta = m_b - m_a``,
    ``m = m_a + (n_b / n) delta`` and ``C = (n_a C_a + n_b C_b) / n + (n_a n_b
    / n^2) delta delta^T``; no raw second moment, so no cancellation. The
    result keeps ``a``'s origin; ``delta`` is taken as ``(origin_b - origin_a)
    + (mean_b - mean_a)``.

    Parameters
    ----------
    a, b : MomentStats
        Same shapes, both full or both diagonal.

    Returns
    -------
    MomentStats

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.mixture._stats import FrameData, accumulate, add
    >>> Z = np.random.default_rng(0).normal(size=(10, 2))
    >>> r = np.ones((10, 1))
    >>> whole = accumulate(FrameData(Z), r)
    >>> halves = add(accumulate(FrameData(Z[:4]), r[:4]),
    ...              accumulate(FrameData(Z[4:]), r[4:]))
    >>> bool(np.allclose(whole.cov, halves.cov))
    True
    """
    if a.cov.shape != b.cov.shape or a.mean.shape != b.mean.shape:
        raise ValueError(
            "add takes two statistics of the same shapes; got means "
            f"{a.mean.shape} and {b.mean.shape}, covariances {a.cov.shape} and "
            f"{b.cov.shape}."
        )
    count = a.count + b.count
    total = count + TINY_COUNT
    wa, wb = a.count / total, b.count / total
    lead = (-1,) + (1,) * (a.mean.ndim - 1)
    delta = (b.origin - a.origin) + (b.mean - a.mean)
    mean = a.mean + wb.reshape(lead) * delta
    lead_cov = (-1,) + (1,) * (a.cov.ndim - 1)
    if a.diagonal:
        outer = delta**2
    else:
        outer = delta[..., :, None] * delta[..., None, :]
    cov = (
        wa.reshape(lead_cov) * a.cov
        + wb.reshape(lead_cov) * b.cov
        + (wa * wb).reshape(lead_cov) * outer
    )
    return MomentStats(count, mean, cov, a.origin)


def scale(stats: MomentStats, factor: float) -> MomentStats:
    """The statistic with every weight multiplied by ``factor`` (>= 0).

    Only the counts change: the mean and covariance are weighted averages.
    Stepwise EM's update ``(1 - rho) S + rho s`` is
    ``add(scale(S, 1 - rho), scale(s, rho))``.

    Parameters
    ----------
    stats : MomentStats
    factor : float

    Returns
    -------
    MomentStats
    """
    return stats._replace(count=stats.count * factor)


def m_step(
    stats: MomentStats,
    covariance_type: str,
    reg_covar: float,
    eigenvalue_floor: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weights, means and regularized covariances from a statistic.

    Eq. 2.0.6-2.0.8 with the covariance constrained to ``covariance_type``,
    then the Tikhonov term on what was computed (eq. 2.1.2) and, if asked, the
    eigenvalue floor (eq. 2.1.1).

    Parameters
    ----------
    stats : MomentStats
        Full, or diagonal for ``'diag'`` and ``'spherical'``.
    covariance_type : {'full', 'diag', 'tied', 'spherical'}
        ``'tied'`` pools the component covariances weighted by their counts,
        per frame.
    reg_covar : float
        Added to every diagonal entry.
    eigenvalue_floor : float or None, default=None

    Returns
    -------
    weights : ndarray of shape (K,)
        ``(n_k + TINY_COUNT) / sum``, positive.
    means : ndarray of shape (K, *G, D)
        ``origin + mean``.
    covariances : ndarray of shape (K, *G, D, D)
        Full matrices whatever ``covariance_type``; symmetric when the
        statistic's covariances are (those of :func:`accumulate` and
        :func:`add` are, exactly).
    """
    nk = stats.count + TINY_COUNT
    d = stats.mean.shape[-1]
    if covariance_type in ("diag", "spherical"):
        var = (
            stats.cov if stats.diagonal else np.diagonal(stats.cov, axis1=-2, axis2=-1)
        )
        if covariance_type == "spherical":
            var = np.repeat(var.mean(axis=-1, keepdims=True), d, axis=-1)
        cov = var[..., :, None] * np.eye(d)
    elif stats.diagonal:
        raise ValueError(
            f"covariance_type={covariance_type!r} needs full covariances; "
            "accumulate the statistic with diagonal=False."
        )
    elif covariance_type == "tied":
        pooled = np.tensordot(nk, stats.cov, axes=1) / nk.sum()
        cov = np.broadcast_to(pooled, stats.cov.shape)
    else:
        cov = stats.cov
    cov = _gauss.tikhonov(cov, reg_covar)  # a copy: the statistic is kept
    if eigenvalue_floor is not None:
        cov = _gauss.eigenvalue_floor(cov, eigenvalue_floor)
    return nk / np.add.reduce(nk), stats.location, cov
