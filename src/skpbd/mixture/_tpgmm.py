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

* The product is computed in square-root information form (eq. 6.0.5-6.0.7
  without one inverse per factor). With ``M_j`` the map from the global ``[y, x]``
  to frame j's local ``[x, A_j^{-1} y]`` and ``c_j = [0, A_j^{-1} b_j]``, each
  factor's exponent is ``|U_ij^T (M_j g - mu_i^(j) - c_j)|^2`` (``U U^T`` its
  precision). The whitened systems ``[U^T M_j, U^T (mu + c_j)]`` of all frames,
  stacked, are an affine function of the inverse frames, precomputed at fit time
  (one matrix product per situation, or per query for moving frames, gives
  both operands of the Gram products); one Cholesky factorization of their Gram
  matrix gives ``L`` with summed precision ``L L^T`` and information ``L s``.
  With the outputs ordered first, ``L = [[L_OO, 0], [L_IO, L_II]]`` holds GMR
  directly: ``Sigma^O|I = L_OO^{-T} L_OO^{-1}``, component mean ``L_OO^{-T}
  (s_O - L_IO^T x)``, and the input marginal has precision ``L_II L_II^T`` (the
  Schur complement of ``Lambda_OO``) and whitened mean ``s_I``. The Gram matrix
  is factorized augmented by ``D`` rows ``[I_D, 0]`` (see
  ``_gauss._augmented_template``), so that the same LAPACK call returns
  ``L_OO^{-T}``: per situation, one Cholesky factorization batched over
  components (and queries) and no separate inverse. GMR then runs on the factor
  itself (no mixture-level terms are built per situation), in a lane of a few
  dozen numpy calls for one query (the control tick).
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
from sklearn.utils.validation import check_is_fitted, validate_data

from .. import _gauss, _gmr
from .._numeric import EXP_FLOOR, logsumexp_rows, shifted_exp
from .._validation import check_array_finite, check_real, fast_rows
from ..frames import _check_and_invert
from . import _estep, _stats
from ._em import BaseMixture, ConditionalMixture, check_precisions
from ._gmm import GMM

# Value of the constant row appended to every stacked system (see
# TPGMM._factor): it puts at least this squared on the last pivot of the
# Cholesky factorization, which no other entry of the factor depends on, so
# that the pivot stays positive when the frames agree exactly (one frame) and
# whatever the rounding of the squared residual (up to ~1e31).
_PIVOT_GUARD = 1e8
# exp() of arguments below about -708 takes numpy's slow subnormal path; weights
# that small are zero to every digit that GMR keeps (same floor as the engine).
_DEGENERATE_PRODUCT = (
    "the product of the transformed frame Gaussians is degenerate; check the "
    "frames for extreme scales."
)
_NOT_FINITE = (
    "the prediction is not finite: the frames are too ill-conditioned for the "
    "fitted model (extreme scale or shear in A)."
)


def _product_gmr_terms(factor: np.ndarray, n_out: int, log_const: np.ndarray):
    """GMR of every component's product, read from its augmented factor.

    Parameters
    ----------
    factor : ndarray of shape (..., K, Dj + 1 + D, Dj + 1 + D)
        Lower Cholesky factor of the augmented Gram matrix of
        :meth:`TPGMM._factor`, variables ordered ``[y, x, 1, aux]``: its leading
        block is ``L = [[L_OO, 0, 0], [L_IO, L_II, 0], [s_O^T, s_I^T, .]]`` with
        ``Lambda = L' L'^T`` (``L'`` the leading ``Dj x Dj`` block) and ``xi =
        L' s``, and its last ``D`` rows start with ``L_OO^{-T}``.
    n_out : int
    log_const : ndarray of shape (K,)
        ``log pi_i - n_in log(2 pi) / 2``.

    Returns
    -------
    coef : ndarray of shape (..., K, D + n_in, n_in + 1)
        With ``v = [-x, 1]``, ``coef @ v`` stacks the component mean of eq.
        3.0.3, ``mu_i(x) = L_OO^{-T} (s_O - L_IO^T x)``, and the negated
        whitened input ``s_I - L_II^T x``, whose squared norm is the input
        marginal's Mahalanobis distance (precision ``L_II L_II^T``, the Schur
        complement of ``Lambda_OO``).
    cond_cov : ndarray of shape (..., K, D, D)
        ``Lambda_OO^{-1} = L_OO^{-T} L_OO^{-1}`` (eq. 3.0.4).
    log_norm : ndarray of shape (..., K)
        ``log pi_i + log|L_II| - n_in log(2 pi) / 2``.
    """
    d = n_out
    dj = factor.shape[-1] - 1 - d
    # Stacks of small matrices multiply 1.5-2x faster with contiguous operands
    # (measured for 1000 of them, moving frames), hence the copies.
    x_oo = np.ascontiguousarray(factor[..., dj + 1 :, :d])  # L_OO^{-T}, upper
    x_oo_t = np.ascontiguousarray(np.swapaxes(x_oo, -1, -2))
    # [[L_IO, L_II], [s_O^T, s_I^T]], transposed: (..., K, Dj, n_in + 1).
    rows_t = np.ascontiguousarray(np.swapaxes(factor[..., d : dj + 1, :dj], -1, -2))
    coef = np.concatenate([x_oo @ rows_t[..., :d, :], rows_t[..., d:, :]], axis=-2)
    cond_cov = x_oo @ x_oo_t
    diag_in = np.diagonal(factor[..., d:dj, d:dj], axis1=-2, axis2=-1)
    return coef, cond_cov, log_const + np.log(diag_in).sum(axis=-1)


def _input_weights(coef, log_norm, X, n_out):
    """GMR weights ``h_i(x)`` (eq. 3.0.5) and component means (eq. 3.0.3).

    ``coef``, ``log_norm`` from :func:`_product_gmr_terms`, for one situation
    ``(K, ...)`` or one per query ``(N, K, ...)``. Returns ``h`` (K, N), summing
    to one over components (normalized in the log domain), and the means
    (K, D, N); queries last, so that the sums over components run along
    contiguous rows.
    """
    n, q = X.shape
    v = np.empty((q + 1, n))
    np.negative(X.T, out=v[:q])
    v[q] = 1.0
    if coef.ndim == 3:
        k, e = coef.shape[:2]
        out = (coef.reshape(k * e, q + 1) @ v).reshape(k, e, n)
        log_p = log_norm[:, None]
    else:
        k, e = coef.shape[1:3]
        out = np.matmul(coef.reshape(n, k * e, q + 1), v.T[:, :, None])
        out = np.moveaxis(out.reshape(n, k, e), 0, -1)
        log_p = log_norm.T
    white = out[:, n_out:]
    log_p = log_p - 0.5 * np.einsum("kqn,kqn->kn", white, white)
    log_p -= log_p.max(axis=0)
    np.maximum(log_p, EXP_FLOOR, out=log_p)
    h = np.exp(log_p, out=log_p)
    h /= h.sum(axis=0)
    return h, out[:, :n_out]


def _moments(h, mu, cond_cov, return_cov):
    """Moment-matched GMR mean (eq. 3.0.8) and covariance (eq. 3.0.14).

    ``h`` (K, N) and ``mu`` (K, D, N) from :func:`_input_weights`, ``cond_cov``
    (K, D, D) or per query (N, K, D, D). The covariance is accumulated in the
    centred form of the law of total covariance, ``sum_i h_i S_i + sum_i
    (sqrt(h_i) d_i)(sqrt(h_i) d_i)^T`` with ``d_i = mu_i - mean``, exactly
    symmetric and without cancellation. Returns mean (N, D) and cov
    (N, D, D) or None.
    """
    mean = np.einsum("kn,kdn->nd", h, mu)
    if not return_cov:
        return mean, None
    n, d = mean.shape
    k = h.shape[0]
    dev = (mu - mean.T) * np.sqrt(h)[:, None, :]
    cov = np.einsum("kin,kjn->nij", dev, dev)
    if cond_cov.ndim == 3:
        within = h.T @ cond_cov.reshape(k, d * d)
    else:
        within = np.einsum("kn,nkq->nq", h, cond_cov.reshape(n, k, d * d))
    cov += within.reshape(n, d, d)
    return mean, cov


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
        parallel, each on one core with BLAS limited to one thread, and the
        results do not depend on the count. ``None`` uses as many threads as the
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
        self._log_weights_ = np.log(weights)  # weights > 0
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
        """``covariances_`` and the factors derived from them (one LAPACK call)."""
        _, factor, _ = _gauss._cholesky_with_inverse(cov, name="component covariance")
        self.covariances_ = cov
        self.precisions_cholesky_ = factor  # U = L^{-T}, a view
        self.precisions_ = factor @ np.swapaxes(factor, -1, -2)

    # E-step (eq. 6.0.1): the blocked kernel of _estep, which sums the
    # Mahalanobis distances of the frames.
    def _components(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.weights_, self.means_, self.precisions_cholesky_

    def _weighted_log_prob(self, data):
        """``log pi_k + sum_j log N(z^(j) | mu_k^(j), Sigma_k^(j))``, (N, K)."""
        return _estep.weighted_log_prob(
            data, *self._components(), threads=self._threads()
        )

    def _e_step(self, data) -> tuple[np.ndarray, np.ndarray]:
        """Log-normalizer (N,) and responsibilities (N, K) (eq. 6.0.1)."""
        return _estep.e_step(data, *self._components(), threads=self._threads())

    def _log_likelihood(self, data) -> np.ndarray:
        """``log p(z)`` per sample (eq. 6.0.1), (N,)."""
        return _estep.log_likelihood(data, *self._components(), threads=self._threads())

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
        self.precisions_cholesky_ = np.ascontiguousarray(self.precisions_cholesky_)
        with np.errstate(divide="ignore"):
            self._log_weights_ = np.log(self.weights_)
        self._row_log_const_ = (
            self._log_weights_ - 0.5 * self.n_features_in_ * _gauss.LOG_2PI
        )
        self._situation_map_ = self._situation_map()
        template = _gauss._augmented_template(self._n_joint + 1, self.n_outputs_)
        self._gram_template_ = np.repeat(template[None], self.n_components, axis=0)

    def _situation_map(self) -> np.ndarray:
        """The stacked systems of :meth:`_factor` as a linear map of the frames.

        Every component's stacked system ``B = [U^T M, U^T (mu + c)]`` (module
        notes), with a guard row below, is affine in the entries of the top rows
        ``[A_j^{-1}, -A_j^{-1} b_j]`` of the inverse frames, and the constant
        rides on the corner entry of the first inverse frame, which is exactly 1
        (the last row ``[0, ..., 0, 1]`` of a frame passes unchanged through the
        LU solve). Returns ``T`` of shape (P * (D+1)**2 + n_in, 2 * K * (P * Dj
        + 1) * (Dj + 1)) with ``vec(H^{-1}) @ T[:-n_in] = [vec(B^T), vec(B)]``
        for every component: both operands of the Gram products, contiguous,
        from one matrix product; ``[vec(H^{-1}), x] @ T`` gives the same with the
        inputs ``x`` of one query folded into the last column
        (:meth:`_one_query_rows`).
        """
        k, p, dj = self.means_.shape
        d = self.n_outputs_
        q = dj - d
        rows = p * dj + 1
        # White: U_kj^T in frame j's block of rows and columns; the guard row (the
        # last) stays zero. Indexed (component, row, frame, local variable).
        u_t = np.swapaxes(self.precisions_cholesky_, -1, -2)
        white = np.zeros((k, rows, p, dj))
        for j in range(p):
            white[:, j * dj : (j + 1) * dj, j] = u_t[:, j]
        # Entry (j, a, b) of the inverse frames multiplies column q + a of frame
        # j's white block: into column b of B for b < D (A^{-1}), and with a minus
        # sign into the last column for b = D, as U^T c with c = A^{-1} b. The
        # last rows [0, 1] of the inverse frames enter nowhere.
        columns = white[..., q:].transpose(2, 3, 0, 1)
        linear = np.zeros((p, d + 1, d + 1, k, rows, dj + 1))
        for b in range(d):
            linear[:, :d, b, :, :, b] = columns
        linear[:, :d, d, :, :, dj] = -columns
        linear = linear.reshape(p * (d + 1) ** 2, k, rows, dj + 1)
        # Constant: the inputs pass through every frame unchanged, U^T mu in the
        # last column, and the guard row.
        const = np.zeros((k, rows, dj + 1))
        const[..., d:dj] = white[..., :q].sum(axis=2)
        const[:, :-1, dj] = np.einsum("kpij,kpj->kpi", u_t, self.means_).reshape(k, -1)
        const[:, -1, dj] = _PIVOT_GUARD
        linear[(d + 1) ** 2 - 1] = const  # the corner of the first inverse frame
        # Input rows, for one query at a time: with x known, the input columns
        # of B fold into its last column, U^T (mu + c) - B_x x (the exponent is
        # |B [g; -1]|^2); the factor's last row then holds s - L^T x directly.
        inputs = np.zeros((q, k, rows, dj + 1))
        inputs[..., dj] = -np.moveaxis(const[..., d:dj], -1, 0)
        linear = np.concatenate([linear, inputs])
        size = (len(linear), k * rows * (dj + 1))
        return np.concatenate(
            [np.swapaxes(linear, -1, -2).reshape(size), linear.reshape(size)], axis=1
        )

    def _after_fit(self) -> None:
        """The prediction state; the engine's GMR terms serve ``frames=None``, i.e.
        one-frame models."""
        self._prediction_state()
        if self.n_frames_ == 1:
            super()._after_fit()

    def _gmr_terms(self, in_idx, out_idx) -> _gmr.GMRTerms:
        """GMR terms of the identity situation (every frame at the origin)."""
        if self.n_frames_ == 1:
            return _gmr.precompute(
                self.weights_,
                self.means_[:, 0],
                self.covariances_[:, 0],
                in_idx,
                out_idx,
            )
        weights, means, covs = self._situation_mixture(self._identity_frames())
        return _gmr.precompute(weights, means, covs, in_idx, out_idx)

    # ---------------------------------------------------- the product (6.0.5)
    def _identity_frames(self) -> np.ndarray:
        d = self.n_outputs_
        return np.broadcast_to(np.eye(d + 1), (self.n_frames_, d + 1, d + 1))

    def _check_frames(self, frames, n_queries: int | None):
        """Validated frames and their inverses; ``None`` means identity (P=1)."""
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
        return _check_and_invert(
            frames, n_samples=n_queries, n_frames=self.n_frames_, n_dims=self.n_outputs_
        )

    def _factor(self, inverse, x=None) -> np.ndarray:
        """Augmented Cholesky factors of every component's product.

        Eq. 6.0.5-6.0.7 as a least-squares problem: the product's exponent is
        ``sum_j |U_kj^T (M_j g - mu_kj - c_j)|^2`` for the global variable ``g =
        [y, x]`` (outputs first), with ``M_j`` mapping ``g`` to frame j's local
        ``[x, A_j^{-1} y]`` and ``c_j = [0, A_j^{-1} b_j]``. With ``B = [U^T M,
        U^T (mu + c)]`` stacked over the frames (:meth:`_situation_map`), ``B^T B
        = [[Lambda, xi], [xi^T, rho]]`` holds the summed precision ``Lambda =
        sum_j M_j^T Lambda_kj M_j`` (eq. 6.0.6 inverted) and information ``xi =
        sum_j M_j^T Lambda_kj (mu_kj + c_j)`` (eq. 6.0.7). It is factorized
        augmented by ``D`` rows ``[I_D, 0]`` (``_gauss._augmented_template``), so
        that the same LAPACK call also returns ``L_OO^{-T}``, which GMR needs
        (:func:`_product_gmr_terms`).

        Parameters
        ----------
        inverse : ndarray of shape (..., P, D+1, D+1)
            Inverse frames; ``...`` is the query axis of per-query frames.
        x : ndarray of shape (n_in,), optional
            The inputs of one query (``inverse`` then holds one situation),
            folded into the stacked systems (:meth:`_situation_map`): the
            factor's last row is then ``[s_O - L_IO^T x, s_I - L_II^T x]``.

        Returns
        -------
        ndarray of shape (..., K, Dj + 1 + D, Dj + 1 + D)
            Without the query axis when ``x`` is given.
        """
        dj, k = self._n_joint, self.n_components
        linear = self._situation_map_
        half = linear.shape[1] // 2
        if x is None:
            lead = inverse.shape[:-3]
            flat = inverse.reshape(lead + (-1,))
            both = flat @ linear[: flat.shape[-1]]
        else:
            lead = ()
            both = np.concatenate((inverse.reshape(-1), x)) @ linear
        b_t = both[..., :half].reshape(lead + (k, dj + 1, -1))
        b = both[..., half:].reshape(lead + (k, -1, dj + 1))
        if lead:
            gram = np.empty(lead + self._gram_template_.shape)
            gram[...] = self._gram_template_
        else:
            gram = self._gram_template_.copy()
        np.matmul(b_t, b, out=gram[..., : dj + 1, : dj + 1])
        try:
            return np.linalg.cholesky(gram)
        except np.linalg.LinAlgError:
            raise ValueError(_DEGENERATE_PRODUCT) from None

    def _one_query_rows(self, inverse, x) -> np.ndarray:
        """:meth:`_factor` then GMR for one query, in few numpy calls.

        The same formulas as :func:`_product_gmr_terms`, :func:`_input_weights`
        and :func:`_moments`, on the factor with the query's inputs folded in,
        whose last row ``[s_O - L_IO^T x, s_I - L_II^T x]`` needs no product.

        Parameters
        ----------
        inverse : ndarray of shape (P, D+1, D+1) or (1, P, D+1, D+1)
        x : ndarray of shape (n_in,)

        Returns
        -------
        ndarray of shape (1, D + D**2)
            ``[mean, vec(cov)]``, finite.
        """
        k, d, dj = self.n_components, self.n_outputs_, self._n_joint
        m = dj + 1 + d
        factor = self._factor(inverse, x)
        residual = factor[:, dj, :dj]
        x_oo = factor[:, dj + 1 :, :d]  # L_OO^{-T}
        mu = (x_oo @ residual[:, :d, None])[:, :, 0]  # eq. 3.0.3
        white = residual[:, d:]
        # log|L_II| - |s_I - L_II^T x|^2 / 2, the diagonal of L_II as a strided view.
        log_p = np.log(factor.reshape(k, -1)[:, d * (m + 1) : dj * (m + 1) : m + 1])
        log_p -= 0.5 * white * white
        log_p = np.add.reduce(log_p, axis=1)
        log_p += self._row_log_const_
        log_p -= np.logaddexp.reduce(log_p)  # log-domain normalization, eq. 3.0.5
        h = np.exp(log_p, out=log_p)
        rows = np.empty((1, d + d * d))
        mean = np.matmul(h, mu, out=rows[0, :d])  # eq. 3.0.8
        # Eq. 3.0.14: sum_i (sqrt(h_i) [L_OO^{-T}, d_i]) (...)^T in one product.
        stack = np.empty((k, d + 1, d))
        stack[:, :d] = np.swapaxes(x_oo, 1, 2)
        np.subtract(mu, mean, out=stack[:, d])
        stack *= np.sqrt(h)[:, None, None]
        stack = stack.reshape(-1, d)
        np.matmul(stack.T, stack, out=rows[0, d:].reshape(d, d))
        if not math.isfinite(rows.sum()):
            raise ValueError(_NOT_FINITE)
        return rows

    def _situation_mixture(self, frames):
        """Weights (K,), means (K, Dj) and covariances (K, Dj, Dj) of a situation,
        over ``[x, y]``."""
        _, inverse = self._check_frames(frames, None)
        dj = self._n_joint
        low = self._factor(inverse)[..., : dj + 1, : dj + 1]
        q, d = self.n_features_in_, self.n_outputs_
        inv_l = _gauss.inv_cholesky(low[..., :-1, :-1])
        # Lambda = L L^T, xi = L s: mean = L^{-T} s, covariance L^{-T} L^{-1}.
        mean = np.einsum("...ji,...j->...i", inv_l, low[..., -1, :-1])
        cov = np.swapaxes(inv_l, -1, -2) @ inv_l
        order = np.r_[d : d + q, 0:d]  # back to [x, y]
        cov = _gauss.symmetrize(cov[..., order[:, None], order])
        return self.weights_, mean[..., order], cov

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
        weights, means, covs = self._situation_mixture(frames)
        gmm = GMM.from_parameters(
            weights,
            means,
            covs,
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
        X, inverse = self._queries(X, frames)
        d = self.n_outputs_
        if inverse is not None and len(X) == 1:  # the online lane
            rows = self._one_query_rows(inverse, X[0])
            mean, cov = rows[:, :d], rows[:, d:].reshape(1, d, d)
        else:
            mean, cov = self._regress_in(X, inverse, return_cov)
        if self._y_ndim == 1:
            mean = mean[:, 0]
        return (mean, cov) if return_cov else mean

    def _queries(self, X, frames) -> tuple[np.ndarray, np.ndarray | None]:
        """Validated queries (N, n_in) and inverse frames, or None for the
        identity of a one-frame model."""
        if not hasattr(self, "_situation_map_"):
            check_is_fitted(self)
        self._require_outputs()
        X = fast_rows(self, X, self.n_features_in_)
        if frames is None and self.n_frames_ == 1:
            return X, None
        return X, self._check_frames(frames, len(X))[1]

    def _regress_in(self, X, inverse, return_cov: bool):
        """Batched GMR mean (N, D) and covariance (N, D, D) or None of validated
        queries in the situation of ``inverse`` (see :meth:`_queries`)."""
        if inverse is None:
            mean, cov = super()._regress(X, return_cov)
        else:
            d = self.n_outputs_
            coef, cond_cov, log_norm = _product_gmr_terms(
                self._factor(inverse), d, self._row_log_const_
            )
            h, mu = _input_weights(coef, log_norm, X, d)
            mean, cov = _moments(h, mu, cond_cov, return_cov)
        if not np.isfinite(mean).all():
            raise ValueError(_NOT_FINITE)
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
            return self._input_posterior(X)
        factor = self._factor(self._check_frames(frames, X.shape[0])[1])
        coef, _, log_norm = _product_gmr_terms(
            factor, self.n_outputs_, self._row_log_const_
        )
        return np.ascontiguousarray(
            _input_weights(coef, log_norm, X, self.n_outputs_)[0].T
        )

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
        X, inverse = self._queries(X, frames)
        if inverse is not None and len(X) == 1:  # the online lane
            return self._one_query_rows(inverse, X[0])
        mean, cov = self._regress_in(X, inverse, True)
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
        return logsumexp_rows(self._input_log_joint(X))

    def _input_resp(self, X) -> np.ndarray:
        """``h_k(x)`` of the frames' input marginals (eq. 3.0.5, 6.0.1), (N, K)."""
        if self.n_frames_ == 1:
            return super()._input_resp(X)
        e, total, _ = shifted_exp(self._input_log_joint(X))
        return e / total[:, None]

    def _input_log_joint(self, X) -> np.ndarray:
        """``log pi_k + sum_j log N(x | mu_k^(j),I, Sigma_k^(j),II)``, (N, K)."""
        q = self.n_features_in_
        mean = self.means_[:, :, :q]  # (K, P, q)
        chol = _gauss.cholesky(self.covariances_[:, :, :q, :q])
        inv_l = _gauss.inv_cholesky(chol)
        log_det = _gauss.log_det_from_cholesky(chol)  # (K, P)
        z = np.einsum("kpij,nkpj->nkpi", inv_l, X[:, None, None, :] - mean)
        log_n = -0.5 * ((z**2).sum(-1) + log_det + q * _gauss.LOG_2PI)  # (N, K, P)
        return self._log_weights_ + log_n.sum(axis=-1)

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
