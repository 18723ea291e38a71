"""Gaussian mixture model fitted by EM (report §2), with GMR as ``predict``."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from .. import _gauss
from .._numeric import (
    BLOCK_ELEMENTS,
    CANCELLATION_LIMIT,
    TINY_COUNT,
    exp_normalize_columns,
)
from .._validation import check_array_finite, check_choice, check_real
from ._em import BaseMixture

COVARIANCE_TYPES = ("full", "diag", "tied", "spherical")


class _CenteredData:
    """Training or query data centred on its mean, with lazily built statistics.

    Centring makes the one-pass second moments of the M-step and the expanded
    products of the E-step accurate; the shift is undone in the means.

    Attributes
    ----------
    Z : ndarray of shape (N, D)
    shift : ndarray of shape (D,)
    augmented_t : ndarray of shape (D + 1, N)
        ``(Z - shift)^T`` with a last row of ones (for the E-step product),
        C-contiguous, built in one pass.
    centered : ndarray of shape (N, D)
        ``Z - shift``, a view of ``augmented_t``.
    """

    def __init__(self, Z: np.ndarray):
        n, d = Z.shape
        self.Z = Z
        self.shift = Z.mean(axis=0)
        self.augmented_t = np.empty((d + 1, n))
        np.subtract(Z.T, self.shift[:, None], out=self.augmented_t[:d])
        self.augmented_t[d] = 1.0
        self.centered = self.augmented_t[:d].T

    @cached_property
    def upper(self) -> tuple[np.ndarray, np.ndarray]:
        return np.triu_indices(self.Z.shape[1])

    @cached_property
    def squares(self) -> np.ndarray:
        return self.centered**2

    @cached_property
    def products(self) -> np.ndarray:
        """Upper-triangular entries of ``z z^T`` per sample, (N, D(D+1)/2)."""
        i, j = self.upper
        return self.centered[:, i] * self.centered[:, j]


class GMM(BaseMixture):
    """Gaussian mixture model with Gaussian mixture regression.

    ``fit(X, y)`` learns the joint density of ``[X, y]`` by EM (report eq.
    2.0.4-2.0.8); ``predict(X)`` is GMR, ``E[y | X]`` (eq. 3.0.8), with the
    conditional covariance on request (eq. 3.0.14). ``fit(X)`` alone learns a
    density; :meth:`condition` then serves any split of its columns.

    Parameters
    ----------
    n_components : int, default=1
        Number of Gaussians K.
    covariance_type : {'full', 'diag', 'tied', 'spherical'}, default='full'
        Form of the component covariances. ``covariances_`` always holds the
        full ``(K, D, D)`` matrices (unlike ``GaussianMixture``, whose array shape
        depends on the type), so GMR and the controllers take any of them.
    reg_covar : float, default=1e-6
        Tikhonov term added to the diagonal of every covariance after each M-step
        (eq. 2.1.2), on the covariance computed from the data.
    eigenvalue_floor : float or None, default=None
        If set, the covariances' eigenvalues are raised to at least this value
        after each M-step (eq. 2.1.1).
    max_iter : int, default=100
        Maximum number of EM iterations per initialization.
    tol : float, default=1e-3
        Stop when the mean log-likelihood changes by less than ``tol``.
    n_init : int, default=1
        Number of initializations; the one with the highest log-likelihood is kept.
    init_params : {'kmeans', 'k-means++', 'random', 'time'}, default='kmeans'
        How the initial responsibilities are made. ``'time'`` splits the data into
        K groups of equal size along column ``init_column`` of ``[X, y]`` (PbDlib's
        time-based initialization; the natural choice for time-indexed
        demonstrations).
    init_column : int, default=0
        Column of ``[X, y]`` used by ``init_params='time'``.
    weights_init : array-like of shape (K,), default=None
    means_init : array-like of shape (K, D), default=None
    precisions_init : array-like, default=None
        User initial parameters, as in ``GaussianMixture`` (precisions shaped by
        ``covariance_type``: (K, D, D), (K, D), (D, D) or (K,)).
    random_state : int, RandomState instance or None, default=None
    warm_start : bool, default=False
        Start from the previous fit's parameters (with one initialization).
    verbose : int, default=0
        1 prints the initializations and iterations, 2 adds timings.
    verbose_interval : int, default=10
        Iterations between two printed lines.

    Attributes
    ----------
    weights_ : ndarray of shape (K,)
    means_ : ndarray of shape (K, D)
        ``D = n_features_in_ + n_outputs_``.
    covariances_ : ndarray of shape (K, D, D)
    precisions_ : ndarray of shape (K, D, D)
    precisions_cholesky_ : ndarray of shape (K, D, D)
        Triangular ``U`` with ``precisions_ = U U^T``.
    converged_ : bool
    n_iter_ : int
    lower_bound_ : float
        Mean log-likelihood of the last E-step of the best initialization.
    n_features_in_ : int
    feature_names_in_ : ndarray of shape (n_features_in_,)
        Only when X has feature names.
    n_outputs_ : int
        Columns of ``y`` (0 when fitted on X alone).

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.mixture import GMM
    >>> t = np.linspace(0, 1, 200)[:, None]
    >>> y = np.c_[np.sin(2 * np.pi * t[:, 0]), np.cos(2 * np.pi * t[:, 0])]
    >>> gmm = GMM(n_components=6, init_params="time", random_state=0).fit(t, y)
    >>> mean, cov = gmm.predict(t, return_cov=True)
    >>> mean.shape, cov.shape
    ((200, 2), (200, 2, 2))
    """

    def __init__(
        self,
        n_components=1,
        *,
        covariance_type="full",
        reg_covar=1e-6,
        eigenvalue_floor=None,
        max_iter=100,
        tol=1e-3,
        n_init=1,
        init_params="kmeans",
        init_column=0,
        weights_init=None,
        means_init=None,
        precisions_init=None,
        random_state=None,
        warm_start=False,
        verbose=0,
        verbose_interval=10,
    ):
        self.n_components = n_components
        self.covariance_type = covariance_type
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

    @classmethod
    def from_parameters(
        cls,
        weights,
        means,
        covariances,
        *,
        n_features_in: int | None = None,
        **params,
    ) -> GMM:
        """A fitted GMM built from known parameters, without EM.

        Parameters
        ----------
        weights : array-like of shape (K,)
            Non-negative, summing to one.
        means : array-like of shape (K, D)
        covariances : array-like of shape (K, D, D)
            Symmetric positive definite.
        n_features_in : int, default=None
            If given, the first ``n_features_in`` columns are the inputs X and the
            others the outputs y, so that ``predict`` regresses y on X (GMR); if
            None, the model is a density over all D columns.
        **params
            Other constructor parameters (``reg_covar``, ``random_state``, ...).

        Returns
        -------
        GMM
            Ready for ``predict``, ``score``, ``sample``, ``condition``.
        """
        weights = check_array_finite(weights, "weights")
        means = check_array_finite(means, "means")
        covariances = check_array_finite(covariances, "covariances")
        if weights.ndim != 1 or means.ndim != 2 or means.shape[0] != len(weights):
            raise ValueError(
                "weights must have shape (K,) and means (K, D); got "
                f"{weights.shape} and {means.shape}."
            )
        k, d = means.shape
        if covariances.shape != (k, d, d):
            raise ValueError(
                f"covariances must have shape {(k, d, d)}; got {covariances.shape}."
            )
        if (weights < 0).any() or abs(weights.sum() - 1.0) > 1e-6:
            raise ValueError("weights must be non-negative and sum to 1.")
        n_in = d if n_features_in is None else n_features_in
        if not isinstance(n_in, (int, np.integer)) or not 1 <= n_in <= d:
            raise ValueError(
                f"n_features_in must be an integer in [1, {d}] or None; got "
                f"{n_features_in!r}."
            )
        gmm = cls(n_components=k, **params)
        gmm.weights_ = weights.copy()
        gmm.means_ = means.copy()
        gmm._set_covariances(_gauss.symmetrize(covariances))
        gmm.n_features_in_ = int(n_in)
        gmm.n_outputs_ = d - int(n_in)
        gmm._y_ndim = 2 if gmm.n_outputs_ else 0
        gmm._n_joint = d
        gmm._output_names = [f"y{j}" for j in range(gmm.n_outputs_)]
        gmm.converged_, gmm.n_iter_, gmm.lower_bound_ = True, 0, -np.inf
        gmm._after_fit()
        return gmm

    # ----------------------------------------------------------------- hooks
    def _check_model_params(self, Z):
        check_choice(self.covariance_type, "covariance_type", COVARIANCE_TYPES)
        if self.eigenvalue_floor is not None:
            check_real(self.eigenvalue_floor, "eigenvalue_floor", low=0.0)
        if self.precisions_init is not None:
            self._full_precisions_init()

    def _em_data(self, Z):
        return _CenteredData(Z)

    def _full_precisions_init(self) -> np.ndarray:
        """``precisions_init`` as full (K, D, D) matrices."""
        k, d = self.n_components, self._n_joint
        shapes = {"full": (k, d, d), "diag": (k, d), "tied": (d, d), "spherical": (k,)}
        p = check_array_finite(
            self.precisions_init, "precisions_init", shapes[self.covariance_type]
        )
        if self.covariance_type == "diag":
            p = p[:, :, None] * np.eye(d)
        elif self.covariance_type == "tied":
            p = np.broadcast_to(p, (k, d, d))
        elif self.covariance_type == "spherical":
            p = p[:, None, None] * np.eye(d)
        return np.array(p)

    def _apply_user_init(self):
        super()._apply_user_init()
        if self.precisions_init is not None:
            p = self._full_precisions_init()
            factor = _gauss.cholesky(p, name="precisions_init")
            inv_factor = _gauss.inv_cholesky(factor)
            self._set_covariance_state(
                np.swapaxes(inv_factor, -1, -2) @ inv_factor, factor, p
            )

    def _m_step(self, data, resp):
        """M-step, eq. 2.0.6-2.0.8, then regularization (eq. 2.1.1-2.1.2)."""
        nk = resp.sum(axis=0) + TINY_COUNT
        means_c = (resp.T @ data.centered) / nk[:, None]
        cov = self._scatter(data, resp, nk, means_c)
        cov = _gauss.tikhonov(cov, self.reg_covar)
        if self.eigenvalue_floor is not None:
            cov = _gauss.eigenvalue_floor(cov, self.eigenvalue_floor)
        self.weights_ = nk / nk.sum()
        self.means_ = means_c + data.shift
        self._set_covariances(cov)

    def _scatter(self, data, resp, nk, means_c):
        """Weighted covariances around the component means, (K, D, D)."""
        d = data.Z.shape[1]
        ctype = self.covariance_type
        if ctype in ("diag", "spherical"):
            var = (resp.T @ data.squares) / nk[:, None] - means_c**2
            bad = self._cancelling(means_c, var)
            if bad.any():
                diff = data.centered[None] - means_c[bad][:, None]
                var[bad] = (
                    np.einsum("nk,knd->kd", resp[:, bad], diff**2) / nk[bad, None]
                )
            var = np.maximum(var, 0.0)
            if ctype == "spherical":
                var = np.repeat(var.mean(axis=1, keepdims=True), d, axis=1)
            return var[:, :, None] * np.eye(d)
        i, j = data.upper
        second = (resp.T @ data.products) / nk[:, None]
        cov = np.empty((len(nk), d, d))
        cov[:, i, j] = second
        cov[:, j, i] = second
        cov -= means_c[:, :, None] * means_c[:, None, :]
        bad = self._cancelling(means_c, np.diagonal(cov, axis1=1, axis2=2))
        if bad.any():
            diff = (data.centered[None] - means_c[bad][:, None]) * np.sqrt(
                resp[:, bad].T
            )[:, :, None]
            cov[bad] = np.swapaxes(diff, 1, 2) @ diff / nk[bad, None, None]
        if ctype == "tied":
            cov = np.broadcast_to(
                (nk[:, None, None] * cov).sum(0) / nk.sum(), cov.shape
            )
        return _gauss.symmetrize(cov)

    def _cancelling(self, means_c, var) -> np.ndarray:
        """Components whose one-pass moments would cancel badly, (K,) bool."""
        spread = np.maximum(var, 0.0) + self.reg_covar + np.finfo(float).tiny
        return (means_c**2 > CANCELLATION_LIMIT * spread).any(axis=1)

    def _set_covariances(self, cov):
        chol = _gauss.cholesky(cov, name="component covariance")
        factor = np.swapaxes(_gauss.inv_cholesky(chol), -1, -2)  # U = L^{-T}
        self._set_covariance_state(cov, factor, factor @ np.swapaxes(factor, -1, -2))

    def _set_covariance_state(self, cov, factor, precisions):
        self.covariances_ = np.ascontiguousarray(cov)
        self.precisions_cholesky_ = np.ascontiguousarray(factor)
        self.precisions_ = precisions

    def _blocks(self, data):
        """Yield ``(columns, log pi_k + log N(z | mu_k, Sigma_k))`` block by block.

        All K Mahalanobis distances of a block come from one matrix product,
        ``[U_k^T, -U_k^T (mu_k - c)] [z - c; 1]`` on the centred data (eq. 2.0.3),
        with the sample axis last: each yielded array is (K, block), fresh, and
        small enough to stay in cache while the caller normalizes it. The
        E-step is memory-bound, and the peak memory stays O(N K).
        """
        z_aug = data.augmented_t
        d, n = z_aug.shape[0] - 1, z_aug.shape[1]
        k = self.n_components
        u = self.precisions_cholesky_
        # Rows U_k^T / sqrt(2) and a last column -U_k^T (mu_k - c) / sqrt(2), so
        # the squares sum to half the Mahalanobis distances.
        u_aug = np.empty((k * d, d + 1))
        u_aug[:, :d] = np.swapaxes(u, -1, -2).reshape(k * d, d)
        u_aug[:, d] = -np.einsum("kd,kde->ke", self.means_ - data.shift, u).ravel()
        u_aug *= np.sqrt(0.5)
        log_det_prec = 2.0 * np.log(np.abs(np.diagonal(u, axis1=1, axis2=2))).sum(1)
        with np.errstate(divide="ignore"):
            log_w = np.log(self.weights_)
        const = (log_w + 0.5 * (log_det_prec - d * _gauss.LOG_2PI))[:, None]
        step = max(256, BLOCK_ELEMENTS // (k * d))
        for start in range(0, n, step):
            cols = slice(start, start + step)
            proj = u_aug @ z_aug[:, cols]
            np.square(proj, out=proj)
            half_maha = np.add.reduce(proj.reshape(k, d, -1), axis=1)
            yield cols, np.subtract(const, half_maha, out=half_maha)

    def _weighted_log_prob(self, data):
        """``log pi_k + log N(z | mu_k, Sigma_k)``, (N, K) (eq. 2.0.5).

        A Fortran-ordered view of the (K, N) blocks, so that reductions over
        components run along contiguous memory.
        """
        out = np.empty((self.n_components, data.Z.shape[0]))
        for cols, block in self._blocks(data):
            out[:, cols] = block
        return out.T

    def _log_likelihood(self, data) -> np.ndarray:
        """``log p(z)`` (eq. 2.0.2), normalized block by block while in cache."""
        out = np.empty(data.Z.shape[0])
        for cols, block in self._blocks(data):
            total, peak = exp_normalize_columns(block)
            out[cols] = np.log(total) + peak
        return out

    def _e_step(self, data) -> tuple[np.ndarray, np.ndarray]:
        """Log-normalizer and responsibilities (eq. 2.0.5), block by block."""
        n = data.Z.shape[0]
        log_norm = np.empty(n)
        resp = np.empty((self.n_components, n))
        for cols, block in self._blocks(data):
            total, peak = exp_normalize_columns(block)
            log_norm[cols] = np.log(total) + peak
            np.divide(block, total, out=resp[:, cols])
        return log_norm, resp.T

    def _n_parameters(self) -> int:
        k, d = self.n_components, self._n_joint
        cov_params = {
            "full": k * d * (d + 1) // 2,
            "diag": k * d,
            "tied": d * (d + 1) // 2,
            "spherical": k,
        }[self.covariance_type]
        return int(cov_params + k * d + k - 1)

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
