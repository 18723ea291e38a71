"""Gaussian mixture model fitted by EM (report §2), with GMR as ``predict``."""

from __future__ import annotations

import numpy as np

from .. import _gauss
from .._validation import check_array_finite, check_choice, check_real
from . import _estep, _stats
from ._em import BaseMixture, check_precisions
from ._stats import COVARIANCE_TYPES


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
        Maximum number of EM iterations per initialization; 0 only initializes
        (as in ``GaussianMixture``).
    tol : float, default=1e-3
        Stop when the mean log-likelihood rises by at most ``tol`` (or falls);
        ``tol=0`` stops once it no longer rises.
    n_init : int, default=1
        Number of initializations; the one with the highest log-likelihood is kept.
    init_params : {'kmeans', 'k-means++', 'random', 'random_from_data', 'time'}, \
default='kmeans'
        How the initial responsibilities are made. ``'time'`` splits the data into
        K groups of equal size along column ``init_column`` of ``[X, y]`` (PbDlib's
        time-based initialization; the natural choice for time-indexed
        demonstrations); ``'random_from_data'`` centres each component on one
        distinct random sample, with covariance ``reg_covar * I``.
    init_column : int, default=0
        Column of ``[X, y]`` used by ``init_params='time'``.
    weights_init : array-like of shape (K,), default=None
    means_init : array-like of shape (K, D), default=None
    precisions_init : array-like, default=None
        User initial parameters, as in ``GaussianMixture`` (precisions shaped by
        ``covariance_type``: (K, D, D), (K, D), (D, D) or (K,); symmetric positive
        definite). When all three are given, no clustering runs.
    random_state : int, RandomState instance or None, default=None
    warm_start : bool, default=False
        Continue from the previous fit's parameters and lower bound (with one
        initialization), as ``GaussianMixture`` does.
    verbose : int or bool, default=0
        1 (or True) prints when each initialization starts and ends (iterations,
        final lower bound, convergence, time); 2 also prints the lower bound, its
        change and the elapsed time every ``verbose_interval`` iterations.
    verbose_interval : int, default=10
        Iterations between two printed lines.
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
    lower_bounds_ : ndarray of shape (n_iterations,)
        Mean log-likelihood of every E-step of the best initialization.
    n_features_in_ : int
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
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
        learning_decay=1.0,
        learning_offset=1.0,
        forgetting=0.0,
        n_jobs=None,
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
        self.learning_decay = learning_decay
        self.learning_offset = learning_offset
        self.forgetting = forgetting
        self.n_jobs = n_jobs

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
        gmm.lower_bounds_ = np.empty(0)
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
        return _stats.FrameData(Z)

    def _full_precisions_init(self) -> np.ndarray:
        """``precisions_init`` validated, as full symmetric (K, D, D) matrices."""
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
        return check_precisions(p, "precisions_init", (k, d, d))

    def _apply_user_init(self):
        super()._apply_user_init()
        if self.precisions_init is not None:
            p = self._full_precisions_init()
            factor = _gauss.cholesky(p, name="precisions_init")
            inv_factor = _gauss.inv_cholesky(factor)
            self._set_covariance_state(
                np.swapaxes(inv_factor, -1, -2) @ inv_factor, factor, p
            )

    def _diagonal_stats(self) -> bool:
        """Whether the M-step needs the variances only."""
        return self.covariance_type in ("diag", "spherical")

    def _stats_from_resp(self, data, resp) -> _stats.MomentStats:
        """Weighted statistics of the data (eq. 2.0.6-2.0.8), one frame."""
        return _stats.accumulate(data, resp, diagonal=self._diagonal_stats())

    def _m_step_from_stats(self, stats: _stats.MomentStats) -> None:
        """Parameters from statistics, regularized (eq. 2.0.6-2.0.8, 2.1.1-2.1.2)."""
        weights, means, cov = _stats.m_step(
            stats, self.covariance_type, self.reg_covar, self.eigenvalue_floor
        )
        self.weights_ = weights
        self.means_ = means[:, 0]
        self._set_covariances(cov[:, 0])

    def _set_covariances(self, cov):
        chol = _gauss.cholesky(cov, name="component covariance")
        factor = np.swapaxes(_gauss.inv_cholesky(chol), -1, -2)  # U = L^{-T}
        self._set_covariance_state(cov, factor, factor @ np.swapaxes(factor, -1, -2))

    def _set_covariance_state(self, cov, factor, precisions):
        self.covariances_ = np.ascontiguousarray(cov)
        self.precisions_cholesky_ = np.ascontiguousarray(factor)
        self.precisions_ = precisions

    # E-step (eq. 2.0.3, 2.0.5): the blocked kernel of _estep on the Cholesky
    # factors of the precisions.
    def _components(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.weights_, self.means_, self.precisions_cholesky_

    def _weighted_log_prob(self, data):
        """``log pi_k + log N(z | mu_k, Sigma_k)``, (N, K) (eq. 2.0.5)."""
        return _estep.weighted_log_prob(data, *self._components(), n_jobs=self.n_jobs)

    def _log_likelihood(self, data) -> np.ndarray:
        """``log p(z)`` (eq. 2.0.2), (N,)."""
        return _estep.log_likelihood(data, *self._components(), n_jobs=self.n_jobs)

    def _e_step(self, data) -> tuple[np.ndarray, np.ndarray]:
        """Log-normalizer (N,) and responsibilities (N, K) (eq. 2.0.5)."""
        return _estep.e_step(data, *self._components(), n_jobs=self.n_jobs)

    def _e_step_stats(self, data):
        """E-step and the M-step's statistic in one threaded pass over the data.

        None for data that are not a :class:`~skpbd.mixture._stats.FrameData`
        (WrappedGMM's wrapped lattice takes the engine's generic steps).
        """
        if not isinstance(data, _stats.FrameData):
            return None
        return _estep.e_step_stats(
            data,
            *self._components(),
            n_jobs=self.n_jobs,
            diagonal=self._diagonal_stats(),
        )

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
