"""The wrapped GMM estimator (report §2.3 and §3.2).

The density and its EM kernels are in :mod:`._wrapped_density`; wrapped GMR in
:mod:`._wrapped_gmr`.
"""

from __future__ import annotations

import numpy as np
from sklearn.utils.validation import check_is_fitted

from .._numeric import TINY_COUNT
from .._validation import check_int
from ._em import BaseMixture, ConditionalMixture
from ._gmm import GMM
from ._wrapped_density import (
    MAX_OFFSETS,
    check_period,
    circular_mean,
    lattice,
    lattice_stats,
    m_step_from_stats,
    wrap,
    wrap_signed,
    wrapped_log_prob,
)
from ._wrapped_gmr import (
    WrappedGMRTerms,
    gmr_conditional,
    gmr_log_marginal,
    gmr_moments,
    gmr_terms,
)


class WrappedGMM(GMM):
    """Gaussian mixture model for data with periodic columns (report §2.3, §3.2).

    Each component is a wrapped normal on the periodic columns of ``[X, y]``: the
    Gaussian replicated on a lattice of period offsets (eq. 2.3.1-2.3.4). EM
    (eq. 2.3.5-2.3.8) normalizes the responsibilities over the lattice offsets
    and the components together (DESIGN.md erratum) and keeps the means inside
    one period. ``predict`` is wrapped GMR (eq. 3.2.1): a periodic input such as
    a gait phase drives the outputs without a jump where the phase wraps, and
    periodic outputs are averaged on the circle.

    With no periodic column (``period=None``), every computation is that of
    :class:`~skpbd.mixture.GMM`, whose results it then reproduces exactly.

    Parameters
    ----------
    n_components : int, default=1
        Number of wrapped Gaussians K.
    period : None, float or sequence of (float or None), default=None
        Period ``r_j`` of each column of the joint data ``[X, y]`` (inputs first,
        then outputs). ``None`` or ``0`` marks a column as not periodic; a scalar
        makes every column periodic with that period; a sequence must have one
        entry per column. Values of a periodic column are taken modulo its period
        (data in ``[-pi, pi)`` and in ``[0, 2 pi)`` are the same data).
    n_tiles : int, default=1
        ``u`` of eq. 2.3.1: neighbouring periods summed on each side of the nearest
        image, for every periodic column; the lattice has
        ``(2 n_tiles + 1) ** n_periodic`` offsets. The nearest image is always
        used, so ``n_tiles=0`` is still periodic (the "nearest image"
        approximation); 1 or 2 suffice when the component standard deviations are
        below about a quarter of the period. At most ``MAX_OFFSETS`` (10,000)
        offsets are accepted.
    covariance_type, reg_covar, eigenvalue_floor, max_iter, tol, n_init, \
init_params, init_column, weights_init, means_init, precisions_init, \
random_state, warm_start, verbose, verbose_interval, learning_decay, \
learning_offset, forgetting, n_jobs
        As in :class:`~skpbd.mixture.GMM`. The ``'kmeans'`` and ``'k-means++'``
        initializations cluster periodic columns through their embedding on a
        circle of the same circumference, so clusters that straddle the wrap stay
        whole; ``means_init`` is wrapped into one period.

    Attributes
    ----------
    weights_ : ndarray of shape (K,)
    means_ : ndarray of shape (K, D)
        Periodic columns in ``[0, r_j)``.
    covariances_ : ndarray of shape (K, D, D)
        Covariances of the Gaussians before wrapping.
    precisions_, precisions_cholesky_ : ndarray of shape (K, D, D)
    period_ : ndarray of shape (D,)
        Validated periods, ``0.0`` for non-periodic columns.
    lattice_ : ndarray of shape (M, D)
        Offsets ``v_m`` of eq. 2.3.2, relative to the nearest image.
    converged_, n_iter_, lower_bound_, n_features_in_, feature_names_in_, \
n_outputs_
        As in :class:`~skpbd.mixture.GMM`.

    Notes
    -----
    Departures from the report, each checked numerically in the tests:

    * the responsibilities of eq. 2.3.5 and the GMR weights of eq. 3.2.1
      normalize over offsets and components together;
    * the lattice is centred on the nearest image of every component mean, so
      the truncated density is exactly periodic in the data and the means (see
      the module docstring); with enough tiles it integrates to 1 over one period;
    * periodic outputs of GMR are averaged on the circle (eq. 3.2.1 as printed
      averages them linearly).

    ``sample`` wraps the Gaussian draws into one period, which samples the exact
    (untruncated) wrapped mixture.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.mixture import WrappedGMM
    >>> phase = np.linspace(0, 2 * np.pi, 300, endpoint=False)[:, None]
    >>> y = np.c_[np.sin(phase[:, 0]), np.cos(2 * phase[:, 0])]
    >>> model = WrappedGMM(8, period=[2 * np.pi, None, None], random_state=0)
    >>> mean = model.fit(phase, y).predict(np.array([[0.0], [2 * np.pi - 1e-9]]))
    >>> bool(np.abs(mean[0] - mean[1]).max() < 1e-6)
    True
    """

    def __init__(
        self,
        n_components=1,
        *,
        period=None,
        n_tiles=1,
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
        super().__init__(
            n_components,
            covariance_type=covariance_type,
            reg_covar=reg_covar,
            eigenvalue_floor=eigenvalue_floor,
            max_iter=max_iter,
            tol=tol,
            n_init=n_init,
            init_params=init_params,
            init_column=init_column,
            weights_init=weights_init,
            means_init=means_init,
            precisions_init=precisions_init,
            random_state=random_state,
            warm_start=warm_start,
            verbose=verbose,
            verbose_interval=verbose_interval,
            learning_decay=learning_decay,
            learning_offset=learning_offset,
            forgetting=forgetting,
            n_jobs=n_jobs,
        )
        self.period = period
        self.n_tiles = n_tiles

    # ----------------------------------------------------------------- hooks
    @property
    def _periodic(self) -> bool:
        return bool((self.period_ > 0).any())

    def _check_model_params(self, Z):
        super()._check_model_params(Z)
        self.period_ = check_period(self.period, Z.shape[1])
        self._n_tiles = check_int(self.n_tiles, "n_tiles", low=0)
        n_periodic = int((self.period_ > 0).sum())
        n_offsets = (2 * self._n_tiles + 1) ** n_periodic
        if n_offsets > MAX_OFFSETS:
            raise ValueError(
                f"n_tiles={self._n_tiles} with {n_periodic} periodic columns makes a "
                f"lattice of (2 * n_tiles + 1) ** {n_periodic} = {n_offsets} offsets; "
                f"at most {MAX_OFFSETS} are supported. Lower n_tiles or mark fewer "
                "columns as periodic in period."
            )
        self.lattice_ = lattice(self.period_, self._n_tiles)

    def _em_data(self, Z):
        return wrap(Z, self.period_) if self._periodic else super()._em_data(Z)

    def _init_matrix(self, Z) -> np.ndarray:
        """Periodic columns as points on a circle of circumference ``r``."""
        periodic = self.period_ > 0
        if not periodic.any():
            return Z
        r = self.period_[periodic]
        theta = (2.0 * np.pi / r) * Z[:, periodic]
        radius = r / (2.0 * np.pi)
        circle = np.hstack([radius * np.cos(theta), radius * np.sin(theta)])
        return np.hstack([Z[:, ~periodic], circle])

    def _init_from_resp(self, data, resp) -> None:
        if not self._periodic:
            super()._init_from_resp(data, resp)
            return
        # Images around each cluster's circular mean, so a cluster that straddles
        # the wrap is not averaged to the middle of the period.
        nk = resp.sum(axis=0) + TINY_COUNT
        weights = resp / nk  # (N, K), columns sum to one
        values = np.broadcast_to(data[:, :, None], data.shape + (resp.shape[1],))
        ref = circular_mean(values, weights, self.period_).T
        zero = np.zeros((1, data.shape[1]))
        self._update(data, resp[:, None, :], ref, zero)

    def _apply_user_init(self) -> None:
        super()._apply_user_init()
        if self._periodic:
            self.means_ = wrap(self.means_, self.period_)

    def _stats_from_resp(self, data, resp):
        """Statistics of the lattice images weighted by the E-step (eq. 2.3.6-2.3.8)."""
        if not self._periodic:
            return super()._stats_from_resp(data, resp)
        return lattice_stats(data, resp, self.means_, self.period_, self.lattice_)

    def _m_step_from_stats(self, stats) -> None:
        """Shared M-step on the images' statistics; periodic means wrapped (2.3.6)."""
        if not self._periodic:
            super()._m_step_from_stats(stats)
            return
        self.weights_, self.means_, cov = m_step_from_stats(
            stats,
            self.period_,
            self.reg_covar,
            self.covariance_type,
            self.eigenvalue_floor,
        )
        self._set_covariances(cov)

    def _add_stats(self, a, b):
        """Merge statistics taken in charts of the circle that may differ by a period.

        Each statistic is about centres in an unwrapped chart (online EM merges
        statistics of different iterations, whose centres may lie on either side
        of the wrap): ``b`` is moved by whole periods to the chart of ``a`` first.
        """
        if self._periodic:
            shift = wrap_signed(b.location - a.location, self.period_) - (
                b.location - a.location
            )
            b = b._replace(origin=b.origin + shift)
        return super()._add_stats(a, b)

    def _update(self, data, resp, ref, offsets) -> None:
        """M-step on the images of ``offsets`` around ``ref`` (the initialization's)."""
        self._m_step_from_stats(lattice_stats(data, resp, ref, self.period_, offsets))

    def _e_step(self, data):
        # The lattice axis takes the engine's generic normalization over offsets
        # and components together; without periodic columns, GMM's blocked one.
        if not self._periodic:
            return super()._e_step(data)
        return BaseMixture._e_step(self, data)

    def _log_likelihood(self, data) -> np.ndarray:
        if not self._periodic:
            return super()._log_likelihood(data)
        return BaseMixture._log_likelihood(self, data)

    def _weighted_log_prob(self, data):
        """Summands of eq. 2.3.3-2.3.4, shape (N, M, K) (or (N, K) if not periodic)."""
        if not self._periodic:
            return super()._weighted_log_prob(data)
        u = self.precisions_cholesky_  # U = L^{-T}
        log_det = -2.0 * np.log(np.diagonal(u, axis1=1, axis2=2)).sum(axis=1)
        return wrapped_log_prob(
            data,
            self.weights_,
            self.means_,
            np.swapaxes(u, -1, -2),
            log_det,
            self.period_,
            self.lattice_,
        )

    def _input_log_marginal(self, X) -> np.ndarray:
        """The wrapped marginal ``log P(x)`` of the inputs (eq. 2.3.3)."""
        if self._wrapped_terms_ is None:
            return super()._input_log_marginal(X)
        return gmr_log_marginal(self._wrapped_terms_, X)

    # ------------------------------------------------------------ generating
    def sample(self, n_samples: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Draw samples of ``[X, y]``, periodic columns wrapped into one period.

        Parameters
        ----------
        n_samples : int, default=1

        Returns
        -------
        Z : ndarray of shape (n_samples, n_features + n_outputs)
        labels : ndarray of shape (n_samples,)
        """
        Z, labels = super().sample(n_samples)
        return wrap(Z, self.period_), labels

    # ------------------------------------------------------------ regression
    def _after_fit(self) -> None:
        # A periodic model regresses through the lattice terms only; the plain
        # GMR terms would be built for nothing.
        self._wrapped_terms_ = None
        if not self._periodic:
            super()._after_fit()
        elif self.n_outputs_:
            n_in = self.n_features_in_
            self._wrapped_terms_ = self._wrapped_gmr_terms(
                np.arange(n_in), np.arange(n_in, self._n_joint)
            )
            # The per-component regressions of the images, the plain GMR terms
            # of the same split (predict's fitted check looks for them).
            self._gmr_terms_ = self._wrapped_terms_.gmr

    def _wrapped_gmr_terms(self, in_idx, out_idx) -> WrappedGMRTerms:
        return gmr_terms(
            self.weights_,
            self.means_,
            self.covariances_,
            self.period_,
            self._n_tiles,
            in_idx,
            out_idx,
        )

    def _regress(self, X, return_cov: bool):
        """Wrapped GMR (eq. 3.2.1) for validated queries.

        Periodic outputs are returned inside one period, averaged on the circle;
        the covariance is then that of the unwrapped displacement from the
        returned mean (see :func:`gmr_moments`).
        """
        if self._wrapped_terms_ is None:
            return super()._regress(X, return_cov)
        return gmr_moments(self._wrapped_terms_, X, return_cov)

    def _input_resp(self, X):
        """None with periodic columns: the lattice E-step starts partial_fit."""
        return None if self._periodic else super()._input_resp(X)

    def _input_posterior(self, X) -> np.ndarray:
        """Posterior of each component given x, summed over the lattice."""
        if self._wrapped_terms_ is None:
            return super()._input_posterior(X)
        h, _ = gmr_conditional(self._wrapped_terms_, X)
        return h.reshape(len(X), self.n_components, -1).sum(axis=2)

    def marginalize(self, features):
        """The exact marginal density of some columns.

        Integrating a wrapped normal over one period of a periodic column, or
        over the real line of another, leaves the wrapped normal of the
        Gaussian's marginal: the kept columns keep their periods.

        Parameters
        ----------
        features : sequence of int or str, or boolean mask
            As in :meth:`GMM.marginalize <skpbd.mixture.GMM.marginalize>`.

        Returns
        -------
        WrappedGMM or GMM
            A fitted ``WrappedGMM`` over the kept columns (same ``n_tiles``),
            or a plain ``GMM`` when none of them is periodic.
        """
        marginal = super().marginalize(features)
        period = self.period_[self._resolve_columns(features, "features")]
        if not (period > 0).any():
            return marginal
        wrapped = WrappedGMM(
            self.n_components,
            period=[float(r) if r > 0 else None for r in period],
            n_tiles=self.n_tiles,
            reg_covar=self.reg_covar,
            random_state=self.random_state,
        )
        wrapped._check_model_params(np.empty((0, len(period))))  # period_, lattice_
        vars(wrapped).update(
            (name, value)
            for name, value in vars(marginal).items()
            if name.endswith("_") or name in ("_y_ndim", "_n_joint", "_output_names")
        )
        wrapped._after_fit()
        return wrapped

    def condition(self, X_in, in_features, out_features=None) -> ConditionalMixture:
        """Condition the fitted wrapped density on any of its columns.

        Parameters
        ----------
        X_in : array-like of shape (N, len(in_features))
        in_features : sequence of int or str
        out_features : sequence of int or str, default=None

        Returns
        -------
        ConditionalMixture
            With ``K * M_in`` components, one per component and input offset
            (column ``i * M_in + m``); their means are in each component's
            unwrapped chart, while ``mean`` and ``covariance`` are those of
            :meth:`predict`.
        """
        check_is_fitted(self)
        if not self._periodic:
            return super().condition(X_in, in_features, out_features)
        in_idx, out_idx, X_in = self._condition_args(X_in, in_features, out_features)
        terms = self._wrapped_gmr_terms(in_idx, out_idx)
        weights, means = gmr_conditional(terms, X_in)
        mean, cov = gmr_moments(terms, X_in, return_cov=True)
        covs = np.repeat(terms.gmr.cond_cov, terms.offsets_in.shape[0], axis=0)
        return ConditionalMixture(weights, means, covs, mean, cov)
