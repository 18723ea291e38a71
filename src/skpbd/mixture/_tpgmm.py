"""Task-parameterized Gaussian mixture model (report §6), on the shared EM engine.

The data are one movement seen from ``P`` frames: ``X (N, n_in)`` the
frame-independent inputs (time, phase) and ``y (N, P, D)`` the outputs in the
local coordinates of every frame (the report's third-order tensor). Each
component has one Gaussian per frame over the frame's joint variable ``[x,
y^(j)]`` of dimension ``n_in + D``; the frames share the responsibilities (eq.
6.0.1-6.0.4).

To reproduce in a new situation, each component's frame Gaussians are mapped to
global coordinates by the frames ``x -> A_j x + b_j`` (acting on the outputs; the
inputs stay as they are: the augmented map is ``blkdiag(I, A_j)``, ``[0, b_j]``)
and multiplied (eq. 6.0.5-6.0.7), giving an ordinary GMM over ``[x, y]`` on which
GMR runs.

Implementation notes:

* Prediction is :mod:`._tp_product` (transform every frame's Gaussian,
  multiply, eq. 6.0.5-6.0.6, about a reference point of the situation) and the
  GMR kernel :mod:`skpbd._gmr` on the product mixture. The terms of the last
  situation are kept, so that a control loop with frames that stay put builds
  them once.
* The E-step sums the log-likelihoods of all frames (the product of eq. 6.0.1)
  by one matrix product of the weights ``[m^T Lambda m, -2 Lambda m, Lambda_ab]``
  with the data features ``[1, z, upper(z z^T)]`` of the centred data (built
  once, in place), normalized in cache-sized blocks of a work array reused
  across iterations; the M-step takes the weighted counts, means and second
  moments from one matrix product of the responsibilities with the same
  features, and the precision factors and log-determinants from one augmented
  Cholesky factorization (``_gauss._cholesky_with_inverse``).
* As in the report, each frame's Gaussian includes the inputs, so the input
  likelihood enters the E-step once per frame, and the product sharpens the
  input marginal (roughly ``Sigma^II / P``), which makes the GMR weights switch
  faster between components. With one frame all of this reduces to
  :class:`~skpbd.mixture.GMM`.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from sklearn.utils.validation import check_is_fitted, validate_data

from .. import _gauss, _gmr
from .._numeric import (
    BLOCK_ELEMENTS,
    CANCELLATION_LIMIT,
    TINY_COUNT,
    exp_normalize_columns,
)
from .._validation import check_array_finite, check_real, fast_rows
from ..frames import check_frames
from . import _tp_product
from ._em import BaseMixture, ConditionalMixture
from ._gmm import GMM


@functools.cache
def _upper_layout(dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index helpers for the upper triangle of ``dim x dim`` symmetric matrices.

    Returns the flat positions of the upper-triangle entries (row-major), the
    factor ``-1/2`` (diagonal) or ``-1`` (off-diagonal) that turns ``sum_ab
    Lambda_ab z_a z_b`` over the triangle into ``-z^T Lambda z / 2``, and for
    every entry of a full matrix its position in the triangle.
    """
    i, j = np.triu_indices(dim)
    position = np.empty((dim, dim), dtype=np.intp)
    position[i, j] = np.arange(len(i))
    position[j, i] = np.arange(len(i))
    return i * dim + j, np.where(i == j, -0.5, -1.0), position.ravel()


class _FrameData:
    """Every frame's joint data ``[x, y^(j)]``, centred, and its EM features.

    ``features_t`` (1 + P Dj + P T, N), ``T = Dj (Dj + 1) / 2``, holds ``[1, z,
    upper(z z^T)]`` of every sample (frame after frame for the last two), samples
    last: the M-step's weighted counts, means and second moments, and the
    E-step's quadratic forms, are each one matrix product with it (sample-last
    and contiguous, both products run about twice as fast as with the
    sample-first layout, measured at N = 2000). It is filled in place, without
    temporaries of its size. Centring on the data mean keeps the one-pass
    moments and the expanded quadratic forms accurate (as in the GMM); with one
    frame the centred data are the GMM's.

    ``centered_t`` (P, Dj, N) is the centred data (a view of the features) and
    ``shift`` (P, Dj) the mean that was subtracted.
    """

    def __init__(self, Z: np.ndarray, n_in: int, n_frames: int):
        n = Z.shape[0]
        p, q = n_frames, n_in
        d = (Z.shape[1] - q) // p
        dj = q + d
        self.n_frames, self.dim, self.n_samples = p, dj, n
        self.upper_flat, self.half_pair_factor, self.full_from_upper = _upper_layout(dj)
        t = len(self.upper_flat)
        feats = np.empty((1 + p * dj + p * t, n))
        feats[0] = 1.0
        z_t = Z.T.copy()  # contiguous rows: the mean and the centring run 2-3x faster
        mean = z_t.mean(axis=1)
        z = feats[1 : 1 + p * dj].reshape(p, dj, n)
        np.subtract(z_t[:q], mean[:q, None], out=z[:, :q])
        np.subtract(z_t[q:].reshape(p, d, n), mean[q:].reshape(p, d, 1), out=z[:, q:])
        # Upper-triangle products z_a z_b (b >= a), a row block per a.
        products = feats[1 + p * dj :].reshape(p, t, n)
        start = 0
        for a in range(dj):
            stop = start + dj - a
            np.multiply(z[:, a : a + 1], z[:, a:], out=products[:, start:stop])
            start = stop
        self.features_t = feats
        self.centered_t = z
        self.shift = np.empty((p, dj))
        self.shift[:, :q] = mean[:q]
        self.shift[:, q:] = mean[q:].reshape(p, d)
        self._scratch = None

    def scratch(self, k: int) -> np.ndarray:
        """A (K, N) work array for the E-step, kept between EM iterations."""
        if self._scratch is None or self._scratch.shape[0] != k:
            self._scratch = np.empty((k, self.n_samples))
        return self._scratch


class _SituationCache:
    """The GMR terms of the last situation predicted in, keyed by its frames.

    A control loop queries one query at a time in a situation that changes far
    less often than the ticks: the product and its GMR terms are built once per
    distinct frames. One entry, replaced whole (a tuple assignment), so that a
    concurrent reader sees either the old or the new one.
    """

    def __init__(self):
        self._entry = (None, None)

    def get(self, key):
        entry = self._entry
        return entry[1] if entry[0] == key else None

    def put(self, key, value) -> None:
        self._entry = (key, value)


def _check_real_array(value, name: str) -> None:
    """Refuse complex input, which ``np.asarray(..., dtype=float)`` would truncate."""
    if np.iscomplexobj(value):
        raise TypeError(
            f"{name} must hold real numbers; got a complex array (a complex pose "
            "or observation has no meaning here and would be silently truncated)."
        )


def _not_finite(X: np.ndarray, frames) -> str:
    """Why a prediction is not finite, naming what was given."""
    largest = float(np.abs(X).max())
    if frames is None:
        return (
            f"X: the prediction is not finite for queries this large (largest "
            f"|X| entry {largest:.3g}); they lie too far beyond the fitted inputs "
            "for the input weights to be computed in floating point."
        )
    return (
        f"the prediction is not finite: the queries X (largest |X| entry "
        f"{largest:.3g}) or the frames (largest |entry| "
        f"{float(np.abs(np.asarray(frames, dtype=float)).max()):.3g}) are too "
        "extreme for the fitted model in floating point."
    )


class TPGMM(BaseMixture):
    """Task-parameterized Gaussian mixture model (TP-GMM) with GMR.

    ``fit(X, y)`` learns, by EM (report eq. 6.0.1-6.0.4), one Gaussian per
    component and per frame over ``[x, y^(j)]`` from the frame-independent inputs
    ``X`` and the local observations ``y``. ``predict(X, frames)`` builds, for the
    given frames, the product of the linearly transformed frame Gaussians of every
    component (eq. 6.0.5-6.0.7) and regresses ``y`` on ``X`` with GMR: a global
    mean ``(N, D)`` and, on request, covariance ``(N, D, D)``. The frames may be
    the same for all queries, ``(P, D+1, D+1)``, or one set per query,
    ``(N, P, D+1, D+1)`` (moving objects); :meth:`to_gmm` returns the ordinary
    :class:`~skpbd.mixture.GMM` of one situation.

    A 2-D (or 1-D) ``y`` is one frame, the identity: the model is then exactly a
    :class:`~skpbd.mixture.GMM` with ``covariance_type='full'`` (same EM, same
    parameters, same predictions), and ``frames`` may be omitted.

    Parameters
    ----------
    n_components : int, default=1
        Number of components K.
    reg_covar : float, default=1e-6
        Tikhonov term added to every frame covariance after each M-step (eq.
        2.1.2), on the covariance computed from the data.
    eigenvalue_floor : float or None, default=None
        If set, the eigenvalues of every frame covariance are raised to at least
        this value after each M-step (eq. 2.1.1).
    max_iter : int, default=100
    tol : float, default=1e-3
        Stop when the mean log-likelihood changes by less than ``tol``.
    n_init : int, default=1
    init_params : {'time', 'kmeans', 'k-means++', 'random'}, default='time'
        ``'time'`` splits the samples into K groups of equal size along column
        ``init_column`` of ``X``; ``'kmeans'`` clusters the inputs together with
        the observations in every frame (the tensor seen as one matrix).
    init_column : int, default=0
        Column of ``[X, y[:, 0]]`` used by ``init_params='time'``.
    weights_init : array-like of shape (K,), default=None
    random_state : int, RandomState instance or None, default=None
    warm_start : bool, default=False
    verbose : int, default=0
    verbose_interval : int, default=10

    Attributes
    ----------
    weights_ : ndarray of shape (K,)
    means_ : ndarray of shape (K, P, Dj)
        ``mu_i^(j)``, ``Dj = n_features_in_ + n_outputs_``: the component centres
        in every frame (unlike a plain mixture's ``(K, D)``; :meth:`to_gmm` gives
        those of one situation).
    covariances_ : ndarray of shape (K, P, Dj, Dj)
        ``Sigma_i^(j)``.
    precisions_ : ndarray of shape (K, P, Dj, Dj)
    precisions_cholesky_ : ndarray of shape (K, P, Dj, Dj)
        Triangular ``U`` with ``precisions_ = U U^T``.
    n_frames_ : int
        Number of frames P.
    converged_ : bool
    n_iter_ : int
    lower_bound_ : float
    n_features_in_ : int
    feature_names_in_ : ndarray of shape (n_features_in_,)
        Only when X has feature names.
    n_outputs_ : int
        Output dimension D.

    Examples
    --------
    >>> from skpbd.datasets import make_tp_demonstrations
    >>> from skpbd.frames import project
    >>> from skpbd.mixture import TPGMM
    >>> data = make_tp_demonstrations(n_demos=6, n_steps=100, random_state=0)
    >>> local = project(data.y, data.frames)
    >>> tp = TPGMM(n_components=5, random_state=0).fit(data.X, local)
    >>> new = data.task.sample_frames(random_state=1)
    >>> mean, cov = tp.predict(data.X[:100], new, return_cov=True)
    >>> mean.shape, cov.shape
    ((100, 2), (100, 2, 2))
    """

    # The engine's user-initialization checks read these; TP means and
    # precisions carry a frame axis that the engine's shape check does not know.
    means_init = None
    precisions_init = None

    def __init__(
        self,
        n_components=1,
        *,
        reg_covar=1e-6,
        eigenvalue_floor=None,
        max_iter=100,
        tol=1e-3,
        n_init=1,
        init_params="time",
        init_column=0,
        weights_init=None,
        random_state=None,
        warm_start=False,
        verbose=0,
        verbose_interval=10,
    ):
        self.n_components = n_components
        self.reg_covar = reg_covar
        self.eigenvalue_floor = eigenvalue_floor
        self.max_iter = max_iter
        self.tol = tol
        self.n_init = n_init
        self.init_params = init_params
        self.init_column = init_column
        self.weights_init = weights_init
        self.random_state = random_state
        self.warm_start = warm_start
        self.verbose = verbose
        self.verbose_interval = verbose_interval

    # ------------------------------------------------------------ data hooks
    def _fit_data(self, X, y):
        """``[X, y^(1), ..., y^(P)]`` as one matrix (N, n_in + P * D)."""
        ndim = None if y is None else getattr(y, "ndim", None)
        if ndim is None and y is not None:
            ndim = np.asarray(y).ndim
        if y is None or ndim < 3:
            Z = super()._fit_data(X, y)
            self.n_frames_ = 1
            return Z
        _check_real_array(y, "y")
        y = np.asarray(y, dtype=np.float64)
        if y.ndim != 3 or 0 in y.shape:
            raise ValueError(
                "y must hold the local observations, shape (N, P, D), or one "
                f"frame's outputs, shape (N, D) or (N,); got shape {y.shape}."
            )
        X = self._fit_inputs(X)
        n, p, d = y.shape
        if n != X.shape[0]:
            raise ValueError(
                f"y has {n} samples (axis 0) but X has {X.shape[0]}; pass one row "
                "of local observations per row of X."
            )
        y = y.reshape(n, p * d)
        # A finite sum proves every entry finite; only otherwise look at each.
        if not np.isfinite(y.sum()) and not np.isfinite(y).all():
            raise ValueError("y contains NaN or infinite values.")
        self.n_frames_ = p
        self.n_outputs_ = d
        self._y_ndim = 2
        self._n_joint = self.n_features_in_ + d
        self._output_names = [f"y{j}" for j in range(d)]
        return np.hstack([X, y])

    def _fit_inputs(self, X) -> np.ndarray:
        """``X`` validated for fitting with the tensor ``y`` (which scikit-learn's
        validation does not take; it is checked by the caller).

        A plain float64 2-D array takes a lane that does what
        ``validate_data(self, X, reset=True)`` does for it (finite entries, at
        least one row and column, ``n_features_in_`` set, a stale
        ``feature_names_in_`` removed) for a tenth of the cost (it was 5% of the
        whole fit in place, measured); anything else (lists, DataFrames, other
        dtypes) goes through ``validate_data``.
        """
        if (
            type(X) is np.ndarray
            and X.dtype == np.float64
            and X.ndim == 2
            and X.shape[0] > 0
            and X.shape[1] > 0
        ):
            if not np.isfinite(X.sum()) and not np.isfinite(X).all():
                raise ValueError("Input X contains NaN or infinity.")
            self.n_features_in_ = X.shape[1]
            if hasattr(self, "feature_names_in_"):
                del self.feature_names_in_
            return X
        return validate_data(self, X, dtype=np.float64, ensure_min_samples=1)

    def _joint_rows(self, X, y) -> np.ndarray:
        """Validated ``[X, y^(1), ..., y^(P)]`` rows for scoring."""
        y = check_array_finite(y, "y")
        p, d, n = self.n_frames_, self.n_outputs_, X.shape[0]
        allowed = [(n, p, d)]
        if p == 1:
            allowed += [(n, d)] + ([(n,)] if d == 1 else [])
        if y.shape not in allowed:
            raise ValueError(
                f"y must have shape {' or '.join(map(str, allowed))} (one row per "
                f"row of X, {p} frame(s), {d} outputs); got shape {y.shape}."
            )
        return np.hstack([X, y.reshape(n, p * d)])

    def _em_data(self, Z):
        return _FrameData(Z, self.n_features_in_, self.n_frames_)

    # --------------------------------------------------------------- EM hooks
    def _check_model_params(self, Z):
        if self.eigenvalue_floor is not None:
            check_real(self.eigenvalue_floor, "eigenvalue_floor", low=0.0)

    def _means_shape(self) -> tuple[int, ...]:
        """One mean per component and frame: (K, P, Dj)."""
        return (self.n_components, self.n_frames_, self._n_joint)

    def _m_step(self, data, resp):
        """M-step, eq. 6.0.2-6.0.4, then regularization (eq. 2.1.1-2.1.2)."""
        k, p, dj = resp.shape[1], data.n_frames, data.dim
        # Counts, first and second moments of every frame at once, (K, F).
        sums = resp.T @ data.features_t.T
        nk = sums[:, 0] + TINY_COUNT
        sums /= nk[:, None]
        means_c = sums[:, 1 : 1 + p * dj].reshape(k, p, dj)
        second = sums[:, 1 + p * dj :].reshape(k, p, -1)
        cov = np.take(second, data.full_from_upper, axis=2).reshape(k, p, dj, dj)
        cov -= means_c[..., :, None] * means_c[..., None, :]
        diag = cov.reshape(k, p, dj * dj)[..., :: dj + 1]  # a view
        # One-pass moments cancel for tight components far from the data centre:
        # recompute those from centred differences (same rule as the GMM).
        spread = np.maximum(diag, 0.0)
        spread += self.reg_covar
        bad = np.square(means_c) > CANCELLATION_LIMIT * spread
        if bad.any():
            kk, pp = np.nonzero(bad.any(axis=-1))
            diff = data.centered_t[pp] - means_c[kk, pp][:, :, None]  # (B, Dj, N)
            diff *= np.sqrt(resp[:, kk].T)[:, None, :]
            cov[kk, pp] = diff @ np.swapaxes(diff, 1, 2) / nk[kk, None, None]
        diag += self.reg_covar  # eq. 2.1.2, in place; symmetric by construction
        if self.eigenvalue_floor is not None:
            cov = _gauss.eigenvalue_floor(cov, self.eigenvalue_floor)
        total = nk.sum()
        self.weights_ = nk / total
        self._log_weights_ = np.log(nk) - np.log(total)  # nk > 0
        self.means_ = means_c + data.shift
        self._set_covariances(cov)

    def _apply_user_init(self) -> None:
        super()._apply_user_init()
        with np.errstate(divide="ignore"):  # weights_init may hold zeros
            self._log_weights_ = np.log(self.weights_)

    def _set_covariances(self, cov):
        """``covariances_`` and the factors derived from them (one LAPACK call),
        with the constant of the summed log-densities, ``(log|Lambda_k| - P Dj
        log 2 pi) / 2`` summed over the frames."""
        _, factor, log_det = _gauss._cholesky_with_inverse(
            cov, name="component covariance"
        )
        p, dj = cov.shape[1:3]
        self.covariances_ = cov
        self.precisions_cholesky_ = factor  # U = L^{-T}, a view
        self.precisions_ = factor @ np.swapaxes(factor, -1, -2)
        self._log_density_const = -0.5 * (log_det.sum(axis=1) + p * dj * _gauss.LOG_2PI)

    def _blocks(self, data):
        """Yield ``(columns, log pi_k + sum_j log N(z^(j) | mu_kj, Sigma_kj))``.

        Eq. 6.0.1 in the log domain. The Mahalanobis distances of all frames,
        ``sum_j (z_j - m_kj)^T Lambda_kj (z_j - m_kj)``, expand into one matrix
        product of the weights ``[m^T Lambda m, -2 Lambda m, (1|2) Lambda_ab]``
        with the data features ``[1, z, upper(z z^T)]`` of the centred data,
        scaled by -1/2 and with the constant of the log-density on the first.
        The (K, block) arrays, samples last, are views of one work array reused
        across iterations, each small enough to stay in cache while the caller
        normalizes it.
        """
        k, p, dj = self.means_.shape
        lam = self.precisions_
        centre = self.means_ - data.shift
        feats = data.features_t
        weights = np.empty((k, feats.shape[0]))
        eta = weights[:, 1 : 1 + p * dj].reshape(k, p, dj, 1)  # Lambda m, in place
        np.matmul(lam, centre[..., None], out=eta)
        const = self._log_weights_ + self._log_density_const
        weights[:, 0] = const - 0.5 * np.einsum("kpi,kpi->k", eta[..., 0], centre)
        np.multiply(
            np.take(lam.reshape(k, p, dj * dj), data.upper_flat, axis=2),
            data.half_pair_factor,
            out=weights[:, 1 + p * dj :].reshape(k, p, -1),
        )
        const = const[:, None]
        out = data.scratch(k)
        step = max(256, BLOCK_ELEMENTS // k)
        for start in range(0, data.n_samples, step):
            cols = slice(start, start + step)
            block = out[:, cols]
            np.matmul(weights, feats[:, cols], out=block)
            # maha >= 0: clip what the rounding of the expanded form pushed above.
            np.minimum(block, const, out=block)
            yield cols, block

    def _weighted_log_prob(self, data):
        """``log pi_k + sum_j log N(z^(j) | mu_k^(j), Sigma_k^(j))``, (N, K)."""
        out = np.empty((self.n_components, data.n_samples))
        for cols, block in self._blocks(data):
            out[:, cols] = block
        return out.T

    def _e_step(self, data) -> tuple[np.ndarray, np.ndarray]:
        """Log-normalizer (N,) and responsibilities (N, K) (eq. 6.0.1), normalized
        block by block while in cache; the responsibilities are a view of the
        work array, valid until the next E-step."""
        log_norm = np.empty(data.n_samples)
        for cols, block in self._blocks(data):
            total, peak = exp_normalize_columns(block)
            log_norm[cols] = np.log(total) + peak
            np.reciprocal(total, out=total)
            block *= total  # a multiplication is cheaper than a division
        return log_norm, data.scratch(self.n_components).T

    def _log_likelihood(self, data) -> np.ndarray:
        """``log p(z)`` per sample (eq. 6.0.1), block by block."""
        out = np.empty(data.n_samples)
        for cols, block in self._blocks(data):
            total, peak = exp_normalize_columns(block)
            out[cols] = np.log(total) + peak
        return out

    def _n_parameters(self) -> int:
        """``K - 1`` weights and, per component and frame, a mean and a full
        covariance over ``[x, y^(j)]``."""
        k, p, dj = self.n_components, self.n_frames_, self._n_joint
        return int(k - 1 + k * p * (dj + dj * (dj + 1) // 2))

    def _get_state(self) -> dict:
        return {
            "weights_": self.weights_.copy(),
            "means_": self.means_.copy(),
            "covariances_": self.covariances_.copy(),
        }

    def _set_state(self, state: dict) -> None:
        self.weights_ = state["weights_"]
        self.means_ = state["means_"]
        self._set_covariances(state["covariances_"])
        self.precisions_cholesky_ = np.ascontiguousarray(self.precisions_cholesky_)
        with np.errstate(divide="ignore"):
            self._log_weights_ = np.log(self.weights_)

    def _after_fit(self) -> None:
        """The engine's GMR terms serve ``frames=None`` of one-frame models; the
        situation cache starts empty."""
        self._situation_cache_ = _SituationCache()
        if self.n_frames_ == 1:
            super()._after_fit()

    def _gmr_terms(self, in_idx, out_idx) -> _gmr.GMRTerms:
        """GMR terms of a one-frame model's identity situation (the only models
        whose engine terms exist, see :meth:`_after_fit`)."""
        return _gmr.precompute(
            self.weights_, self.means_[:, 0], self.covariances_[:, 0], in_idx, out_idx
        )

    # ------------------------------------------- the situation (eq. 6.0.5-6.0.6)
    def _identity_frames(self) -> np.ndarray:
        d = self.n_outputs_
        return np.broadcast_to(np.eye(d + 1), (self.n_frames_, d + 1, d + 1))

    def _check_frames(self, frames, n_queries: int | None) -> np.ndarray:
        """Validated real frames, (P, D+1, D+1) or (N, P, D+1, D+1); ``None``
        means identity (one-frame models only)."""
        if frames is None:
            if self.n_frames_ != 1:
                raise ValueError(
                    f"frames is required: the model was fitted with "
                    f"{self.n_frames_} frames; pass their poses in the new "
                    f"situation, shape ({self.n_frames_}, {self.n_outputs_ + 1}, "
                    f"{self.n_outputs_ + 1}) or (N, {self.n_frames_}, "
                    f"{self.n_outputs_ + 1}, {self.n_outputs_ + 1})."
                )
            return self._identity_frames()
        _check_real_array(frames, "frames")
        return check_frames(
            frames, n_samples=n_queries, n_frames=self.n_frames_, n_dims=self.n_outputs_
        )

    def _situation(self, frames: np.ndarray) -> _tp_product.Situation:
        """The product mixture of validated frames (:mod:`._tp_product`)."""
        return _tp_product.situation(
            self.weights_, self.means_, self.covariances_, frames
        )

    def _terms(self, frames, n_queries: int):
        """GMR terms and reference point of the situation of ``frames``.

        Shared frames (and the frames of a single query) are one situation; the
        terms of the last one are kept (:class:`_SituationCache`), so that a
        control loop whose frames stay put builds them once. Per-query frames
        give terms with a leading query axis.
        """
        arr = None if frames is None else np.asarray(frames)
        if arr is not None and arr.ndim == 4 and arr.shape[0] == 1 == n_queries:
            arr = arr[0]
        key = None
        if arr is not None and arr.ndim == 3 and arr.dtype == np.float64:
            key = (arr.shape, arr.tobytes())
            hit = self._situation_cache_.get(key)
            if hit is not None:
                return hit
        arr = self._check_frames(arr, n_queries)
        sit = self._situation(arr)
        value = (_tp_product.situation_terms(sit, self.n_features_in_), sit.reference)
        if key is not None:
            self._situation_cache_.put(key, value)
        return value

    # ---------------------------------------------------------- public API
    def to_gmm(self, frames=None) -> GMM:
        """The ordinary GMM over ``[x, y]`` of one situation (eq. 6.0.5-6.0.7).

        Parameters
        ----------
        frames : array-like of shape (P, D+1, D+1), default=None
            The frames of the situation; may be omitted for a one-frame model
            (identity).

        Returns
        -------
        GMM
            Fitted, with ``covariance_type='full'``, this model's weights and the
            product Gaussians in global coordinates, ready for ``predict``,
            ``condition``, ``sample``, plotting and the controllers. Its
            ``converged_``, ``n_iter_`` and ``lower_bound_`` are this model's.
        """
        check_is_fitted(self)
        if frames is not None and np.ndim(frames) != 3:
            raise ValueError(
                "to_gmm takes the frames of one situation, shape (P, D+1, D+1); got "
                f"shape {np.shape(frames)}."
            )
        sit = self._situation(self._check_frames(frames, None))
        gmm = GMM.from_parameters(
            sit.weights,
            sit.global_means(),
            sit.covariances,
            n_features_in=self.n_features_in_,
            reg_covar=self.reg_covar,
            eigenvalue_floor=self.eigenvalue_floor,
            max_iter=self.max_iter,
            tol=self.tol,
            n_init=self.n_init,
            init_params=self.init_params,
            init_column=self.init_column,
            random_state=self.random_state,
        )
        if hasattr(self, "feature_names_in_"):
            gmm.feature_names_in_ = self.feature_names_in_
        gmm._y_ndim = self._y_ndim
        gmm._output_names = list(self._output_names)
        return gmm

    def predict(self, X, frames=None, return_cov: bool = False):
        """Product of the transformed frame Gaussians, then GMR (eq. 6.0.5-6.0.7).

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        frames : array-like of shape (P, D+1, D+1) or (N, P, D+1, D+1)
            Frames of the situation, shared by all queries or one set per query.
            May be omitted for a one-frame model (identity).
        return_cov : bool, default=False
            Also return the conditional covariance.

        Returns
        -------
        mean : ndarray of shape (N, D), or (N,) for a 1-D ``y``
            In global coordinates.
        cov : ndarray of shape (N, D, D)
            Only when ``return_cov`` is True.
        """
        mean, cov = self._regress_in(X, frames, return_cov)
        if self._y_ndim == 1:
            mean = mean[:, 0]
        return (mean, cov) if return_cov else mean

    def _regress_in(self, X, frames, return_cov: bool):
        """GMR mean (N, D) and covariance (N, D, D) or None of the queries ``X``
        in the situation of ``frames``: transform -> multiply -> regress."""
        if not hasattr(self, "_situation_cache_"):
            check_is_fitted(self)
        self._require_outputs()
        X = fast_rows(self, X, self.n_features_in_)
        if frames is None and self.n_frames_ == 1:
            mean, cov = super()._regress(X, return_cov)
        else:
            terms, reference = self._terms(frames, len(X))
            mean, cov = _tp_product.regress(terms, reference, X, return_cov)
        total = mean.sum() if cov is None else mean.sum() + cov.sum()
        if not math.isfinite(total):
            raise ValueError(_not_finite(X, frames))
        return mean, cov

    def predict_proba(self, X, frames=None) -> np.ndarray:
        """GMR input weights ``h_i(x)`` in a situation (eq. 3.0.5), shape (N, K).

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        frames : array-like of shape (P, D+1, D+1) or (N, P, D+1, D+1), optional
            As in :meth:`predict`; ignored by a density model fitted on X alone.
        """
        check_is_fitted(self)
        if not self.n_outputs_:
            return super().predict_proba(X)
        X = fast_rows(self, X, self.n_features_in_)
        if frames is None and self.n_frames_ == 1:
            proba = self._input_posterior(X)
        else:
            terms, _ = self._terms(frames, len(X))
            proba = np.exp(_gmr.log_input_weights(terms, X)[0])
        if not np.isfinite(proba).all():
            raise ValueError(_not_finite(X, frames))
        return proba

    def transform(self, X, frames=None) -> np.ndarray:
        """GMR mean and covariance in a situation, flattened for a Pipeline.

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        frames : array-like of shape (P, D+1, D+1) or (N, P, D+1, D+1), optional
            As in :meth:`predict`; route it in a Pipeline with
            ``set_transform_request(frames=True)``.

        Returns
        -------
        ndarray of shape (N, D + D**2)
            ``[mean, vec(cov)]``, names from :meth:`get_feature_names_out`.
        """
        mean, cov = self._regress_in(X, frames, True)
        return np.concatenate([mean, cov.reshape(len(cov), -1)], axis=1)

    def fit_transform(self, X, y=None, frames=None) -> np.ndarray:
        """Fit on the local observations, then :meth:`transform` with ``frames``.

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        y : array-like of shape (N, P, D), (N, D) or (N,)
        frames : array-like of shape (N, P, D+1, D+1) or (P, D+1, D+1), optional
            The training frames, for the transform.
        """
        return self.fit(X, y).transform(X, frames)

    def score_samples(self, X, y=None) -> np.ndarray:
        """Log-likelihood of each sample under the TP model (eq. 6.0.1).

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        y : array-like of shape (N, P, D), default=None
            Local observations (for one frame also ``(N, D)``): the summed
            log-likelihood over the frames, ``log sum_k pi_k prod_j N(z^(j))``.
            Without ``y``, the same with every frame's outputs integrated out,
            ``log sum_k pi_k prod_j N(x | mu_k^(j),I, Sigma_k^(j),II)``.

        Returns
        -------
        ndarray of shape (N,)
        """
        return super().score_samples(X, y)

    def _input_log_marginal(self, X) -> np.ndarray:
        """``log sum_k pi_k prod_j N(x | mu_k^(j),I, Sigma_k^(j),II)``, (N,)."""
        if self.n_frames_ == 1:
            return super()._input_log_marginal(X)
        return _tp_product.input_log_likelihood(
            self._log_weights_, self.means_, self.covariances_, X
        )

    def condition(
        self, X_in, in_features, out_features=None, frames=None
    ) -> ConditionalMixture:
        """Condition the mixture of a situation on any of its columns.

        ``self.to_gmm(frames).condition(X_in, in_features, out_features)``; see
        :meth:`skpbd.mixture.GMM.condition`. ``frames`` has shape (P, D+1, D+1)
        and may be omitted for a one-frame model.
        """
        return self.to_gmm(frames).condition(X_in, in_features, out_features)

    def sample(self, n_samples: int = 1, frames=None) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``[x, y]`` in global coordinates from the mixture of a situation.

        ``self.to_gmm(frames).sample(n_samples)``; ``frames`` has shape
        (P, D+1, D+1) and may be omitted for a one-frame model.
        """
        return self.to_gmm(frames).sample(n_samples)
