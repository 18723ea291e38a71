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

* The product is computed in information form. With ``M_j = blkdiag(I,
  A_j^{-1})`` and ``c_j = [0, A_j^{-1} b_j]``, the transformed factor has
  precision ``M_j^T Lambda_i^(j) M_j`` and information vector ``M_j^T
  (Lambda_i^(j) mu_i^(j) + Lambda_i^(j) c_j)``; both sum over the frames (eq.
  6.0.6-6.0.7 without one inverse per factor). GMR then conditions the canonical
  form directly: ``Sigma^O|I = Lambda_OO^{-1}``, slope ``-Lambda_OO^{-1}
  Lambda_OI``, offset ``Lambda_OO^{-1} xi_O``, and the input marginal has precision
  ``Lambda_II - Lambda_IO Lambda_OO^{-1} Lambda_OI`` (a Schur complement). Only
  ``Lambda_OO`` (D x D) and that ``n_in x n_in`` complement are factorized.
* The E-step sums the log-likelihoods of all frames (the product of eq. 6.0.1)
  with one matrix product: the whitening factors of every component and frame are
  laid out block-diagonally against the frames' data side by side.
* As in the report, each frame's Gaussian includes the inputs, so the input
  likelihood enters the E-step once per frame, and the product sharpens the
  input marginal (roughly ``Sigma^II / P``). With one frame all of this reduces to
  :class:`~skpbd.mixture.GMM`.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from sklearn.utils.validation import check_is_fitted, validate_data

from .. import _gauss, _gmr
from .._validation import check_array_finite, check_real, fast_rows
from ..frames import _check_and_invert
from ._em import BaseMixture, ConditionalMixture, _logsumexp_rows
from ._gmm import _CANCELLATION_LIMIT, GMM


class _FrameData:
    """Every frame's joint data ``[x, y^(j)]`` side by side, centred: (N, P * Dj).

    The same statistics as the GMM's centred data (one frame: identical), built
    lazily.
    """

    def __init__(self, Z: np.ndarray, n_in: int, n_frames: int):
        n = Z.shape[0]
        x = Z[:, :n_in]
        local = Z[:, n_in:].reshape(n, n_frames, -1)
        joint = np.concatenate(
            [np.broadcast_to(x[:, None, :], (n, n_frames, n_in)), local], axis=2
        )
        self.n_frames = n_frames
        self.dim = joint.shape[2]
        joint = joint.reshape(n, -1)
        self.shift = joint.mean(axis=0)
        self.centered = joint - self.shift

    @cached_property
    def upper(self) -> tuple[np.ndarray, np.ndarray]:
        return np.triu_indices(self.dim)

    @cached_property
    def centered_t(self) -> np.ndarray:
        """The centred data with the sample axis last, (P * Dj, N)."""
        return np.ascontiguousarray(self.centered.T)

    @cached_property
    def products(self) -> np.ndarray:
        """Upper-triangular entries of ``z z^T`` per sample and frame, (N, P * T)."""
        i, j = self.upper
        z = self.centered.reshape(len(self.centered), self.n_frames, self.dim)
        return (z[:, :, i] * z[:, :, j]).reshape(len(z), -1)


def _terms_from_information(
    log_weights: np.ndarray, lam: np.ndarray, info: np.ndarray, n_in: int
) -> _gmr.GMRTerms:
    """GMR terms of Gaussians given in canonical form, conditioned on the inputs.

    Parameters
    ----------
    log_weights : ndarray of shape (..., K)
    lam : ndarray of shape (..., K, Dj, Dj)
        Precision matrices; the first ``n_in`` coordinates are the inputs.
    info : ndarray of shape (..., K, Dj)
        Information vectors ``Lambda mu``.
    n_in : int

    Returns
    -------
    GMRTerms
        ``inv_chol_in`` holds ``R^T`` for the Cholesky factor ``R`` of the input
        marginal's precision, any square root of ``Sigma_I^{-1}`` serving GMR.
    """
    q = n_in
    l_ii, l_oi, l_oo = lam[..., :q, :q], lam[..., q:, :q], lam[..., q:, q:]
    chol_oo = _gauss.cholesky(l_oo, name="product precision (outputs)")
    inv_oo = _gauss.inv_cholesky(chol_oo)
    cond_cov = _gauss.symmetrize(np.swapaxes(inv_oo, -1, -2) @ inv_oo)
    slope = -cond_cov @ l_oi
    info_o = info[..., q:]
    offset = np.einsum("...ij,...j->...i", cond_cov, info_o)
    prec_in = _gauss.symmetrize(l_ii + np.swapaxes(l_oi, -1, -2) @ slope)
    info_in = info[..., :q] + np.einsum("...ji,...j->...i", slope, info_o)
    chol_in = _gauss.cholesky(prec_in, name="product precision (inputs)")
    inv_in = _gauss.inv_cholesky(chol_in)
    mean_in = np.einsum(
        "...ji,...j->...i", inv_in, np.einsum("...ij,...j->...i", inv_in, info_in)
    )
    return _gmr.GMRTerms(
        log_weights=log_weights,
        mean_in=mean_in,
        inv_chol_in=np.swapaxes(chol_in, -1, -2),
        log_det_in=-_gauss.log_det_from_cholesky(chol_in),
        slope=slope,
        offset=offset,
        cond_cov=cond_cov,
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
        y = np.asarray(y, dtype=np.float64)
        if y.ndim != 3 or 0 in y.shape:
            raise ValueError(
                "y must hold the local observations, shape (N, P, D), or one "
                f"frame's outputs, shape (N, D) or (N,); got shape {y.shape}."
            )
        n, p, d = y.shape
        Z = super()._fit_data(X, y.reshape(n, p * d))
        self.n_frames_ = p
        self.n_outputs_ = d
        self._n_joint = self.n_features_in_ + d
        self._output_names = [f"y{j}" for j in range(d)]
        return Z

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

    def _m_step(self, data, resp):
        """M-step, eq. 6.0.2-6.0.4, then regularization (eq. 2.1.1-2.1.2)."""
        k, p, dj = resp.shape[1], data.n_frames, data.dim
        nk = resp.sum(axis=0) + 10 * np.finfo(float).eps
        means_c = ((resp.T @ data.centered) / nk[:, None]).reshape(k, p, dj)
        i, j = data.upper
        second = ((resp.T @ data.products) / nk[:, None]).reshape(k, p, -1)
        cov = np.empty((k, p, dj, dj))
        cov[:, :, i, j] = second
        cov[:, :, j, i] = second
        cov -= means_c[..., :, None] * means_c[..., None, :]
        # One-pass moments cancel for tight components far from the data centre:
        # recompute those from centred differences (same rule as the GMM).
        var = np.maximum(np.diagonal(cov, axis1=-2, axis2=-1), 0.0)
        bad = (means_c**2 > _CANCELLATION_LIMIT * (var + self.reg_covar)).any(-1)
        if bad.any():
            kk, pp = np.nonzero(bad)
            z = data.centered.reshape(-1, p, dj)[:, pp, :]  # (N, B, Dj)
            diff = (np.swapaxes(z, 0, 1) - means_c[kk, pp][:, None, :]) * np.sqrt(
                resp[:, kk].T
            )[:, :, None]
            cov[kk, pp] = np.swapaxes(diff, 1, 2) @ diff / nk[kk, None, None]
        cov = _gauss.tikhonov(_gauss.symmetrize(cov), self.reg_covar)
        if self.eigenvalue_floor is not None:
            cov = _gauss.eigenvalue_floor(cov, self.eigenvalue_floor)
        chol = _gauss.cholesky(cov, name="component covariance")
        factor = np.swapaxes(_gauss.inv_cholesky(chol), -1, -2)  # U = L^{-T}
        self.weights_ = nk / nk.sum()
        self.means_ = means_c + data.shift.reshape(p, dj)
        self.covariances_ = cov
        self.precisions_cholesky_ = factor
        self.precisions_ = factor @ np.swapaxes(factor, -1, -2)

    def _weighted_log_prob(self, data):
        """``log pi_k + sum_j log N(z^(j) | mu_k^(j), Sigma_k^(j))``, (N, K).

        Eq. 6.0.1 in the log domain. The whitening factors ``U_kj^T`` sit in a
        block matrix of shape (K * P * Dj, P * Dj), frame j's block in column
        block j, so one matrix product whitens every frame for every component.
        """
        z_t = data.centered_t
        n = z_t.shape[1]
        k, p, dj = self.means_.shape
        u_t = np.swapaxes(self.precisions_cholesky_, -1, -2)
        blocks = np.zeros((k, p, dj, p, dj))
        frame = np.arange(p)
        blocks[:, frame, :, frame, :] = np.swapaxes(u_t, 0, 1)
        proj = blocks.reshape(k * p * dj, p * dj) @ z_t
        centre = self.means_ - data.shift.reshape(p, dj)
        proj -= np.einsum("kpij,kpj->kpi", u_t, centre).reshape(-1, 1)
        np.square(proj, out=proj)
        maha = np.add.reduce(proj.reshape(k, p * dj, n), axis=1)
        diag = np.diagonal(self.precisions_cholesky_, axis1=-2, axis2=-1)
        log_det_prec = 2.0 * np.log(np.abs(diag)).sum(axis=(1, 2))
        with np.errstate(divide="ignore"):
            log_w = np.log(self.weights_)
        const = log_w + 0.5 * (log_det_prec - p * dj * _gauss.LOG_2PI)
        maha *= -0.5
        maha += const[:, None]
        return maha.T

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
            "precisions_cholesky_": self.precisions_cholesky_.copy(),
            "precisions_": self.precisions_.copy(),
        }

    def _set_state(self, state: dict) -> None:
        for key, value in state.items():
            setattr(self, key, value)
        # Information vectors Lambda mu of every frame Gaussian, for eq. 6.0.7.
        self._info_ = np.einsum("kpij,kpj->kpi", self.precisions_, self.means_)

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
        """Validated frames and their ``A^{-1}``; ``None`` means identity (P=1)."""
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

    def _transformed_information(self, frames, a_inv):
        """Summed precision (..., K, Dj, Dj) and information (..., K, Dj).

        Eq. 6.0.6-6.0.7 in information form (module notes); ``...`` is the
        query axis of per-query frames, or nothing.
        """
        q, d = self.n_features_in_, self.n_outputs_
        lead = frames.shape[:-3]
        p = self.n_frames_
        m = np.zeros(lead + (1, p, q + d, q + d))
        m[..., 0, :, :q, :q] = np.eye(q)
        m[..., 0, :, q:, q:] = a_inv
        c = np.einsum("...ij,...j->...i", a_inv, frames[..., :d, d])
        lam = self.precisions_
        # Lambda (mu + c) with c = [0, A^{-1} b]: only Lambda's output columns act.
        info = self._info_ + np.einsum(
            "...ij,...j->...i", lam[..., q:], c[..., None, :, :]
        )
        m_t = np.swapaxes(m, -1, -2)
        lam_sum = (m_t @ lam @ m).sum(axis=-3)
        info_sum = np.einsum("...ij,...j->...i", m_t, info).sum(axis=-2)
        return _gauss.symmetrize(lam_sum), info_sum

    def _situation_terms(self, frames, a_inv) -> _gmr.GMRTerms:
        lam, info = self._transformed_information(frames, a_inv)
        with np.errstate(divide="ignore"):
            log_w = np.log(self.weights_)
        log_w = np.broadcast_to(log_w, lam.shape[:-2])
        return _terms_from_information(log_w, lam, info, self.n_features_in_)

    def _situation_mixture(self, frames, a_inv=None):
        """Weights (K,), means (K, Dj) and covariances (K, Dj, Dj) of a situation."""
        if a_inv is None:
            frames, a_inv = self._check_frames(frames, None)
        lam, info = self._transformed_information(frames, a_inv)
        chol = _gauss.cholesky(lam, name="product precision")
        inv_l = _gauss.inv_cholesky(chol)
        cov = _gauss.symmetrize(np.swapaxes(inv_l, -1, -2) @ inv_l)
        mean = np.einsum("...ij,...j->...i", cov, info)
        return self.weights_, mean, cov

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
        gmm = GMM(
            n_components=self.n_components,
            covariance_type="full",
            reg_covar=self.reg_covar,
            eigenvalue_floor=self.eigenvalue_floor,
            max_iter=self.max_iter,
            tol=self.tol,
            n_init=self.n_init,
            init_params=self.init_params,
            init_column=self.init_column,
            random_state=self.random_state,
        )
        # Fitted state of a GMM, set from outside its fit (see the report to the
        # lead: the engine would better offer a constructor from parameters).
        gmm.weights_ = weights.copy()
        gmm.means_ = means
        gmm._set_covariances(covs)
        gmm.n_features_in_ = self.n_features_in_
        if hasattr(self, "feature_names_in_"):
            gmm.feature_names_in_ = self.feature_names_in_
        gmm.n_outputs_ = self.n_outputs_
        gmm._y_ndim = self._y_ndim
        gmm._n_joint = self._n_joint
        gmm._output_names = list(self._output_names)
        gmm.converged_ = self.converged_
        gmm.n_iter_ = self.n_iter_
        gmm.lower_bound_ = self.lower_bound_
        gmm._after_fit()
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
        if not hasattr(self, "_info_"):
            check_is_fitted(self)
        self._require_outputs()
        X = fast_rows(self, X, self.n_features_in_)
        if frames is None and self.n_frames_ == 1:
            terms = self._gmr_terms_
        else:
            terms = self._situation_terms(*self._check_frames(frames, X.shape[0]))
        mean, cov = _gmr.moments(terms, X, return_cov)
        if self._y_ndim == 1:
            mean = mean[:, 0]
        return (mean, cov) if return_cov else mean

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
        terms = self._situation_terms(*self._check_frames(frames, X.shape[0]))
        return np.exp(_gmr.log_input_weights(terms, X)[0])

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
        mean, cov = self.predict(X, frames, return_cov=True)
        return np.hstack([mean.reshape(len(cov), -1), cov.reshape(len(cov), -1)])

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
        check_is_fitted(self)
        if y is not None or self.n_frames_ == 1 or not self.n_outputs_:
            return super().score_samples(X, y)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        q = self.n_features_in_
        mean = self.means_[:, :, :q]  # (K, P, q)
        chol = _gauss.cholesky(self.covariances_[:, :, :q, :q])
        inv_l = _gauss.inv_cholesky(chol)
        log_det = _gauss.log_det_from_cholesky(chol)  # (K, P)
        z = np.einsum("kpij,nkpj->nkpi", inv_l, X[:, None, None, :] - mean)
        log_n = -0.5 * ((z**2).sum(-1) + log_det + q * _gauss.LOG_2PI)  # (N, K, P)
        with np.errstate(divide="ignore"):
            log_w = np.log(self.weights_)
        return _logsumexp_rows(log_w + log_n.sum(axis=-1))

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
