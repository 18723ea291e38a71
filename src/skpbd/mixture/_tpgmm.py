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
* EM is the GMM's, frame by frame: the E-step (``_estep``) sums the
  Mahalanobis distances of all frames (the product of eq. 6.0.1), each from the
  Cholesky factor of the frame's precision on the centred data, in cache-sized
  blocks; the M-step (``_stats``) takes the weighted counts, means and
  covariances of every frame from one statistic of the shared responsibilities.
* As in the report, each frame's Gaussian includes the inputs, so the input
  likelihood enters the E-step once per frame, and the product sharpens the
  input marginal (roughly ``Sigma^II / P``), which makes the GMR weights switch
  faster between components. With one frame all of this reduces to
  :class:`~skpbd.mixture.GMM`.
"""

from __future__ import annotations

import math

import numpy as np
from sklearn.utils.validation import check_is_fitted

from .. import _gauss, _gmr
from .._numeric import shifted_exp
from .._validation import (
    as_float_array,
    check_array_finite,
    check_real,
    fast_fit_rows,
    fast_rows,
)
from ..frames import relative_inverse
from . import _estep, _stats, _tp_product
from ._em import BaseMixture, ConditionalMixture, check_precisions
from ._gmm import GMM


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
        Maximum number of EM iterations per initialization; 0 only initializes.
    tol : float, default=1e-3
        Stop when the mean log-likelihood rises by at most ``tol`` (or falls).
    n_init : int, default=1
    init_params : {'time', 'kmeans', 'k-means++', 'random', 'random_from_data'}, \
default='time'
        ``'time'`` splits the samples into K groups of equal size along column
        ``init_column`` of ``X``; ``'kmeans'`` clusters the inputs together with
        the observations in every frame (the tensor seen as one matrix);
        ``'random_from_data'`` centres each component on one random sample.
    init_column : int, default=0
        Column of ``[X, y[:, 0]]`` used by ``init_params='time'``.
    weights_init : array-like of shape (K,), default=None
    means_init : array-like of shape (K, P, Dj), default=None
        Initial ``mu_i^(j)``, per component and frame, over the frame's joint
        variable ``[x, y^(j)]`` (``Dj = n_features_in_ + D``: the local views
        carry the inputs too), as ``means_``.
    precisions_init : array-like of shape (K, P, Dj, Dj), default=None
        Initial precision matrices (inverse covariances), per component and
        frame, symmetric positive definite, as ``precisions_``. What is not given
        comes from ``init_params``.
    random_state : int, RandomState instance or None, default=None
    warm_start : bool, default=False
        Continue from the previous fit's parameters and lower bound (with one
        initialization).
    verbose : int or bool, default=0
        1 (or True) prints when each initialization starts and ends (iterations,
        final lower bound, convergence, time); 2 also prints the lower bound, its
        change and the elapsed time every ``verbose_interval`` iterations.
    verbose_interval : int, default=10
    learning_decay : float, default=1.0
        ``kappa`` in (0.5, 1] of the step sizes ``rho_t = (t + learning_offset)
        ** -kappa`` of :meth:`partial_fit` (stepwise EM). The defaults (1 and 1)
        weigh every chunk equally: the running statistic is the mean of the
        chunks' statistics, best for a few demonstrations given one at a time;
        a smaller ``kappa`` (0.6-0.8) forgets the first chunks, computed with
        early parameters, faster on a long stream.
    learning_offset : float, default=1.0
        ``t0 >= 1`` of the step sizes: larger makes the first steps smaller.
    forgetting : float, default=0.0
        Floor in [0, 1) on the step size of :meth:`partial_fit`: with a floor
        ``f > 0`` old chunks lose weight by at least ``(1 - f)`` per chunk, so the
        model tracks a skill that drifts.
    n_jobs : int or None, default=None
        Threads of the E-step (and of ``score_samples``): blocks of samples run in
        parallel, each on one core with BLAS limited to one thread; the results
        agree to round-off whatever the count. ``None`` uses as many threads as the
        BLAS library is allowed (by default every core; ``threadpoolctl`` limits
        apply); ``-1`` every core.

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
    lower_bounds_ : ndarray of shape (n_iterations,)
        Mean log-likelihood of every E-step of the best initialization.
    n_features_in_ : int
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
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
        means_init=None,
        precisions_init=None,
        random_state=None,
        warm_start=False,
        verbose=0,
        verbose_interval=10,
        learning_decay=1.0,
        learning_offset=1.0,
        forgetting=0.0,
        n_jobs=None,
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
        self.means_init = means_init
        self.precisions_init = precisions_init
        self.random_state = random_state
        self.warm_start = warm_start
        self.verbose = verbose
        self.verbose_interval = verbose_interval
        self.learning_decay = learning_decay
        self.learning_offset = learning_offset
        self.forgetting = forgetting
        self.n_jobs = n_jobs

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
        y = as_float_array(y, "y")
        if y.ndim != 3 or 0 in y.shape:
            raise ValueError(
                "y must hold the local observations, shape (N, P, D), or one "
                f"frame's outputs, shape (N, D) or (N,); got shape {y.shape}."
            )
        X = fast_fit_rows(self, X)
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
        return _stats.FrameData(Z, self.n_frames_, self.n_features_in_)

    # --------------------------------------------------------------- EM hooks
    def _check_model_params(self, Z):
        if self.eigenvalue_floor is not None:
            check_real(self.eigenvalue_floor, "eigenvalue_floor", low=0.0)
        if self.precisions_init is not None:
            self._checked_precisions_init()

    def _means_shape(self) -> tuple[int, ...]:
        """One mean per component and frame over ``[x, y^(j)]``: (K, P, Dj)."""
        return (self.n_components, self.n_frames_, self._n_joint)

    def _checked_precisions_init(self) -> np.ndarray:
        """``precisions_init`` validated: (K, P, Dj, Dj), symmetric, positive
        definite."""
        dj = self._n_joint
        return check_precisions(
            self.precisions_init, "precisions_init", self._means_shape() + (dj,)
        )

    def _stats_from_resp(self, data, resp) -> _stats.MomentStats:
        """Per-frame weighted statistics; the frames share the responsibilities."""
        return _stats.accumulate(data, resp)

    def _m_step_from_stats(self, stats: _stats.MomentStats) -> None:
        """M-step, eq. 6.0.2-6.0.4, from the per-frame statistics, then
        regularization (eq. 2.1.1-2.1.2)."""
        weights, means, cov = _stats.m_step(
            stats, "full", self.reg_covar, self.eigenvalue_floor
        )
        self.weights_ = weights
        self.means_ = means
        self._set_covariances(cov)

    def _apply_user_init(self) -> None:
        """Override the initial parameters with ``weights_init``, ``means_init``
        (K, P, Dj) and ``precisions_init`` (K, P, Dj, Dj), per component and frame."""
        super()._apply_user_init()
        with np.errstate(divide="ignore"):  # weights_init may hold zeros
            self._log_weights_ = np.log(self.weights_)
        if self.precisions_init is not None:
            inv_factor = _gauss.inv_cholesky(
                _gauss.cholesky(self._checked_precisions_init(), name="precisions_init")
            )
            self._set_covariances(np.swapaxes(inv_factor, -1, -2) @ inv_factor)

    def _set_covariances(self, cov):
        """``covariances_`` and the precisions' factors (one LAPACK call); EM
        reads nothing else, ``precisions_`` is set after the fit
        (:meth:`_prediction_state`)."""
        _, factor, _ = _gauss.cholesky_with_inverse(cov, name="component covariance")
        self.covariances_ = cov
        self.precisions_cholesky_ = factor  # U = L^{-T}, a view

    # E-step (eq. 6.0.1): the blocked kernel of _estep, which sums the
    # Mahalanobis distances of the frames.
    def _components(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.weights_, self.means_, self.precisions_cholesky_

    def _weighted_log_prob(self, data):
        """``log pi_k + sum_j log N(z^(j) | mu_k^(j), Sigma_k^(j))``, (N, K)."""
        return _estep.weighted_log_prob(data, *self._components(), n_jobs=self.n_jobs)

    def _e_step(self, data) -> tuple[np.ndarray, np.ndarray]:
        """Log-normalizer (N,) and responsibilities (N, K) (eq. 6.0.1)."""
        return _estep.e_step(data, *self._components(), n_jobs=self.n_jobs)

    def _e_step_stats(self, data):
        """E-step and the M-step's statistic in one threaded pass over the data."""
        return _estep.e_step_stats(data, *self._components(), n_jobs=self.n_jobs)

    def _log_likelihood(self, data) -> np.ndarray:
        """``log p(z)`` per sample (eq. 6.0.1), (N,)."""
        return _estep.log_likelihood(data, *self._components(), n_jobs=self.n_jobs)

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

    def _prediction_state(self) -> None:
        """What prediction derives from the parameters (after fit, partial_fit)."""
        factor = self.precisions_cholesky_ = np.ascontiguousarray(
            self.precisions_cholesky_
        )
        self.precisions_ = factor @ np.swapaxes(factor, -1, -2)
        with np.errstate(divide="ignore"):
            self._log_weights_ = np.log(self.weights_)
        if self.n_outputs_:
            self._frame_model_ = _tp_product.frame_model(
                self._log_weights_,
                self.means_,
                self.precisions_cholesky_,
                self.n_features_in_,
            )

    def _after_fit(self) -> None:
        """The prediction state (after fit and partial_fit): the situation
        cache starts empty; the engine's GMR terms serve ``frames=None`` of
        one-frame models."""
        self._prediction_state()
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

    def _check_frames(self, frames, n_queries: int | None):
        """Validated real frames, (P, D+1, D+1) or (N, P, D+1, D+1), inverted
        about the origin of the first (:func:`skpbd.frames.relative_inverse`);
        ``None`` means identity (one-frame models only)."""
        if frames is None:
            if self.n_frames_ != 1:
                raise ValueError(
                    f"frames is required: the model was fitted with "
                    f"{self.n_frames_} frames; pass their poses in the new "
                    f"situation, shape ({self.n_frames_}, {self.n_outputs_ + 1}, "
                    f"{self.n_outputs_ + 1}) or (N, {self.n_frames_}, "
                    f"{self.n_outputs_ + 1}, {self.n_outputs_ + 1})."
                )
            frames = self._identity_frames()
        return relative_inverse(
            frames, n_samples=n_queries, n_frames=self.n_frames_, n_dims=self.n_outputs_
        )

    def _situation(self, reference, maps) -> _tp_product.Situation:
        """The product mixture of validated frames (:mod:`._tp_product`)."""
        return _tp_product.situation(self._frame_model_, reference, maps)

    def _terms(self, frames, n_queries: int):
        """GMR terms and reference point of the situation of ``frames``.

        Shared frames (and per-query frames that are all the same, as frames
        recorded with every sample of a demonstration are) are one situation;
        the terms of the last one are kept (:class:`_SituationCache`), so that a
        control loop whose frames stay put builds them once. Per-query frames
        give terms with a leading query axis.
        """
        arr = None if frames is None else np.asarray(frames)
        if (
            arr is not None
            and arr.ndim == 4
            and arr.shape[0] == n_queries >= 1
            and (n_queries == 1 or (arr == arr[:1]).all())
        ):
            arr = arr[0]
        key = None
        if arr is not None and arr.ndim == 3 and arr.dtype == np.float64:
            key = (arr.shape, arr.tobytes())
            hit = self._situation_cache_.get(key)
            if hit is not None:
                return hit
        sit = self._situation(*self._check_frames(arr, n_queries))
        value = (_tp_product.situation_terms(sit), sit.reference)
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
        sit = self._situation(*self._check_frames(frames, None))
        gmm = GMM.from_parameters(
            self.weights_,
            sit.global_means(),
            sit.covariances(),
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
        # The GMR kernel refuses what overflows; only the means moved by the
        # reference point (TP) or extreme weights remain to be caught.
        if not math.isfinite(mean.sum()):
            raise ValueError(_not_finite(X, frames))
        return mean, cov

    def predict_proba(self, X, frames=None) -> np.ndarray:
        """GMR input weights ``h_i(x)`` in a situation (eq. 3.0.5), shape (N, K).

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        frames : array-like of shape (P, D+1, D+1) or (N, P, D+1, D+1), optional
            As in :meth:`predict`; ignored by a density model fitted on X alone.

        Returns
        -------
        ndarray of shape (N, K)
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

        Returns
        -------
        ndarray of shape (N, n_outputs + n_outputs ** 2)
            As :meth:`transform`.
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

    def _input_resp(self, X) -> np.ndarray:
        """``h_k(x)`` of the frames' input marginals (eq. 3.0.5, 6.0.1), (N, K)."""
        if self.n_frames_ == 1:
            return super()._input_resp(X)
        log_joint = _tp_product.input_log_joint(
            self._log_weights_, self.means_, self.covariances_, X
        )
        e, total, _ = shifted_exp(log_joint)
        return e / total[:, None]

    def condition(
        self, X_in, in_features, out_features=None, frames=None
    ) -> ConditionalMixture:
        """Condition the mixture of a situation on any of its columns.

        ``self.to_gmm(frames).condition(X_in, in_features, out_features)``; see
        :meth:`skpbd.mixture.GMM.condition`.

        Parameters
        ----------
        X_in : array-like of shape (N, len(in_features))
            Values of the conditioning columns.
        in_features : array-like of int
            Columns of the joint ``[x, y]`` (global coordinates) to condition on.
        out_features : array-like of int, optional
            Columns to return; default: every column not in ``in_features``.
        frames : array-like of shape (P, D+1, D+1), optional
            The situation; may be omitted for a one-frame model.

        Returns
        -------
        ConditionalMixture
        """
        return self.to_gmm(frames).condition(X_in, in_features, out_features)

    def sample(self, n_samples: int = 1, frames=None) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``[x, y]`` in global coordinates from the mixture of a situation.

        ``self.to_gmm(frames).sample(n_samples)``.

        Parameters
        ----------
        n_samples : int, default=1
        frames : array-like of shape (P, D+1, D+1), optional
            The situation; may be omitted for a one-frame model.

        Returns
        -------
        Z : ndarray of shape (n_samples, n_features + D)
            Samples of ``[x, y]``.
        labels : ndarray of shape (n_samples,)
            The component of each sample.
        """
        return self.to_gmm(frames).sample(n_samples)
