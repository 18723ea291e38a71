"""Mixture of factor analyzers fitted by EM (report §2.2), with GMR as ``predict``."""

from __future__ import annotations

import numpy as np

from .._validation import check_choice, check_int
from . import _lowrank, _stats
from ._em import BaseMixture

NOISE_TYPES = ("diagonal", "isotropic")


class MFA(BaseMixture):
    """Mixture of factor analyzers (MFA), or of probabilistic PCA, with GMR.

    Each component explains the data by ``d`` latent factors (report eq. 2.2.2-
    2.2.3), ``y = Lambda_k x + mu_k + eps`` with ``x ~ N(0, I_d)`` and
    ``eps ~ N(0, Psi_k)``, ``Psi_k`` diagonal, so that its covariance is
    ``Sigma_k = Lambda_k Lambda_k^T + Psi_k`` (eq. 2.2.4). With
    ``noise='isotropic'`` (``Psi_k = sigma_k^2 I``) it is the mixture of
    probabilistic principal component analyzers of Tipping & Bishop. The
    covariance then costs ``O(D d)`` parameters instead of ``O(D^2)``, which is
    what makes high-dimensional data with few samples tractable where a full GMM
    overfits.

    EM with a conditional-maximization M-step (ECME; Liu & Rubin 1998, Zhao &
    Yu 2008): with the responsibilities of the E-step fixed, the weights and
    means are the weighted ones, and each component's ``(Lambda_k, Psi_k)`` is
    the factor analysis of its weighted scatter ``S_k``, advanced far towards its
    optimum rather than by the single EM step on the latent factors of
    Ghahramani & Hinton. Isotropic noise has the closed-form maximum
    (probabilistic PCA); diagonal noise maximizes the profile likelihood of the
    uniquenesses, the loadings being maximized out by an eigendecomposition
    (Joreskog 1967), with bounded L-BFGS-B from the current noise. Each M-step
    raises the likelihood, so the log-likelihood never decreases; one component
    reaches ``sklearn.decomposition.FactorAnalysis``' optimum in a few EM
    iterations, and mixtures need several times fewer iterations than with the
    single EM step. The M-step needs only the weighted moments (``nk``, means,
    scatters), ``O(N K D^2)`` to form; above
    ``_lowrank.SCATTER_MAX_FEATURES`` features the single EM step from the
    data, ``O(N K D d)`` per iteration, is used instead. Log-likelihoods use
    Woodbury's identity and the matrix determinant lemma, never ``O(D^3)``.

    ``fit(X, y)`` learns the joint density of ``[X, y]`` and ``predict(X)`` is
    GMR on the reconstructed full covariances ``covariances_``, so GMR,
    ``transform`` and the controllers take an MFA unchanged; ``fit(X)`` alone
    learns a density.

    Parameters
    ----------
    n_components : int, default=1
        Number of factor analyzers K.
    n_factors : int, default=1
        Number of latent factors d of every component, ``1 <= d < D`` with
        ``D = n_features + n_outputs``.
    noise : {'diagonal', 'isotropic'}, default='diagonal'
        ``Psi_k`` diagonal (factor analysis) or ``sigma_k^2 I`` (probabilistic
        PCA).
    reg_covar : float, default=1e-6
        Added to the diagonal of each component's weighted scatter before its
        factor analysis in every M-step (Tikhonov, eq. 2.1.2): on what the
        M-step computed from the data, never on the noise carried over from the
        previous iteration, where it would compound. Uniquenesses
        ``psi_j / S_jj`` are also kept above 1e-6 (Heywood cases).
    max_iter : int, default=100
        Maximum number of EM iterations per initialization.
    tol : float, default=1e-3
        Stop when the mean log-likelihood changes by less than ``tol``.
    n_init : int, default=1
        Number of initializations; the one with the highest log-likelihood is kept.
    init_params : {'kmeans', 'k-means++', 'random', 'time'}, default='kmeans'
        How the initial responsibilities are made; each initial cluster then gets
        its maximum-likelihood probabilistic PCA (noise from the residual
        diagonal when ``noise='diagonal'``). ``'time'`` splits the data into K
        groups of equal size along column ``init_column`` of ``[X, y]``.
    init_column : int, default=0
        Column of ``[X, y]`` used by ``init_params='time'``.
    weights_init : array-like of shape (K,), default=None
    means_init : array-like of shape (K, D), default=None
        User initial weights and means; loadings and noise still come from the
        initial clusters.
    random_state : int, RandomState instance or None, default=None
    warm_start : bool, default=False
        Start from the previous fit's parameters (with one initialization); the
        previous fit must have the same K, d and D.
    verbose : int, default=0
        1 prints the initializations and iterations, 2 adds timings.
    verbose_interval : int, default=10
        Iterations between two printed lines.
    learning_decay, learning_offset, forgetting, n_jobs
        As in :class:`~skpbd.mixture.GMM` (:meth:`partial_fit`, threads).

    Attributes
    ----------
    weights_ : ndarray of shape (K,)
    means_ : ndarray of shape (K, D)
    loadings_ : ndarray of shape (K, D, d)
        Factor loadings ``Lambda_k``, defined up to a rotation ``Lambda_k R``.
    noise_variance_ : ndarray of shape (K, D)
        Diagonals of ``Psi_k`` (constant along each row when isotropic).
    covariances_ : ndarray of shape (K, D, D)
        Reconstructed ``Lambda_k Lambda_k^T + Psi_k``.
    converged_ : bool
    n_iter_ : int
    lower_bound_ : float
        Mean log-likelihood of the last E-step of the best initialization.
    n_features_in_ : int
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Only when X has feature names.
    n_outputs_ : int
        Columns of ``y`` (0 when fitted on X alone).

    Notes
    -----
    ``bic`` and ``aic`` count the MFA's own free parameters. The density depends
    on ``Lambda_k`` only through ``Lambda_k Lambda_k^T``, which is invariant under
    ``Lambda_k -> Lambda_k R`` for any orthogonal ``d x d`` matrix ``R``; of the
    ``D d`` loadings, ``D d - d (d - 1) / 2`` are free. With ``D`` (diagonal) or
    ``1`` (isotropic) noise variances and ``D`` means per component, and ``K - 1``
    weights:
    ``p = K (D d - d (d - 1) / 2 + D + n_noise) + K - 1``.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.mixture import MFA
    >>> rng = np.random.default_rng(0)
    >>> latent = rng.normal(size=(100, 2))
    >>> X = latent @ rng.normal(size=(2, 30)) + 0.1 * rng.normal(size=(100, 30))
    >>> mfa = MFA(n_components=1, n_factors=2, random_state=0).fit(X)
    >>> mfa.loadings_.shape, mfa.covariances_.shape
    ((1, 30, 2), (1, 30, 30))
    """

    def __init__(
        self,
        n_components=1,
        n_factors=1,
        *,
        noise="diagonal",
        reg_covar=1e-6,
        max_iter=100,
        tol=1e-3,
        n_init=1,
        init_params="kmeans",
        init_column=0,
        weights_init=None,
        means_init=None,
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
        self.n_factors = n_factors
        self.noise = noise
        self.reg_covar = reg_covar
        self.max_iter = max_iter
        self.tol = tol
        self.n_init = n_init
        self.init_params = init_params
        self.init_column = init_column
        self.weights_init = weights_init
        self.means_init = means_init
        self.random_state = random_state
        self.warm_start = warm_start
        self.verbose = verbose
        self.verbose_interval = verbose_interval
        self.learning_decay = learning_decay
        self.learning_offset = learning_offset
        self.forgetting = forgetting
        self.n_jobs = n_jobs

    # ----------------------------------------------------------------- hooks
    def _check_model_params(self, Z):
        n_features = Z.shape[1]
        d = check_int(self.n_factors, "n_factors", low=1)
        if d >= n_features:
            raise ValueError(
                f"n_factors={d} must be smaller than n_features={n_features} (the "
                "columns of [X, y]): with as many factors as features the noise is "
                "not identifiable. Use fewer factors, or GMM for full covariances."
            )
        check_choice(self.noise, "noise", NOISE_TYPES)
        shape = (self.n_components, n_features, d)
        if self.warm_start and hasattr(self, "converged_"):
            if self.loadings_.shape != shape:
                raise ValueError(
                    "warm_start=True resumes the previous fit, whose loadings have "
                    f"shape {self.loadings_.shape}; n_components, n_factors and the "
                    f"data width now ask for {shape}. Set warm_start=False."
                )

    def _init_from_resp(self, data, resp):
        self._store(
            *_lowrank.init_from_resp(
                data,
                resp,
                self.n_factors,
                isotropic=self.noise == "isotropic",
                reg_covar=self.reg_covar,
            )
        )

    # The M-step kernel: ECME from the weighted moments, or one EM step from the
    # data for many features (_lowrank.m_step chooses).
    _m_step_kernel = staticmethod(_lowrank.m_step)

    def _m_step(self, data, resp):
        """ECME update of weights, means, loadings and noise (eq. 2.2.2-2.2.4)."""
        self._store(
            *self._m_step_kernel(
                data,
                resp,
                self.loadings_,
                self.noise_variance_,
                isotropic=self.noise == "isotropic",
                reg_covar=self.reg_covar,
            )
        )

    # partial_fit and skpbd.distributed run the moments path on the shared
    # statistics (summed over chunks or blocks).
    def _stats_from_resp(self, data, resp) -> _stats.MomentStats:
        """Weighted counts, means and scatters (the shared statistics)."""
        return _stats.accumulate(_stats.FrameData(data), resp)

    def _m_step_from_stats(self, stats: _stats.MomentStats) -> None:
        """ECME from statistics (``_lowrank.m_step_from_moments``)."""
        nk, means, scatter = _lowrank.moments_of(stats)
        self._store(
            nk,
            means,
            *_lowrank.m_step_from_moments(
                means,
                scatter,
                self.loadings_,
                self.noise_variance_,
                isotropic=self.noise == "isotropic",
                reg_covar=self.reg_covar,
            ),
        )

    def _store(self, nk, means, loadings, noise_var) -> None:
        self.weights_ = nk / nk.sum()
        self.means_ = means
        self.loadings_ = loadings
        self.noise_variance_ = noise_var

    def _weighted_log_prob(self, data):
        """``log pi_k + log N(z | mu_k, Lambda_k Lambda_k^T + Psi_k)``, (N, K)."""
        with np.errstate(divide="ignore"):
            log_w = np.log(self.weights_)
        return log_w + _lowrank.log_pdf(
            data, self.means_, self.loadings_, self.noise_variance_
        )

    def _n_parameters(self) -> int:
        return _lowrank.n_free_parameters(
            self.n_components,
            self.means_.shape[1],
            self.n_factors,
            isotropic=self.noise == "isotropic",
        )

    def _get_state(self) -> dict:
        return {
            "weights_": self.weights_.copy(),
            "means_": self.means_.copy(),
            "loadings_": self.loadings_.copy(),
            "noise_variance_": self.noise_variance_.copy(),
        }

    def _set_state(self, state: dict) -> None:
        for key, value in state.items():
            setattr(self, key, value)
        # The full matrices are built once per fit, not in every EM iteration.
        self.covariances_ = _lowrank.reconstruct_covariances(
            self.loadings_, self.noise_variance_
        )
