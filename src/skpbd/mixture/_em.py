"""The one EM engine shared by every mixture model of skpbd.

:class:`BaseMixture` owns everything that does not depend on the form of the
components: validation, initialization, restarts, the EM loop and its stopping rule,
scoring, information criteria, sampling, and Gaussian mixture regression (GMR) as
``predict``/``transform``/``condition``. A model implements the hooks listed in
``CONTRIBUTING.md``: its weighted component log-likelihoods, its M-step, its
parameter count and how to save/restore its fitted state.

The loop follows report §2 (eq. 2.0.4-2.0.8): E-step responsibilities from the
log-domain weighted likelihoods, normalized with a log-sum-exp over every axis but
the sample axis (so wrapped models normalize over lattice offsets and components
together), then the model's M-step. It stops when the mean log-likelihood changes
by less than ``tol``; like ``sklearn.mixture.GaussianMixture``, ``lower_bound_``
is the mean log-likelihood computed in the last E-step.
"""

from __future__ import annotations

import warnings
from time import perf_counter
from typing import NamedTuple

import numpy as np
from sklearn.base import BaseEstimator, DensityMixin
from sklearn.cluster import KMeans, kmeans_plusplus
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted, validate_data

from .. import _gauss, _gmr
from .._numeric import logsumexp_rows, shifted_exp
from .._validation import (
    FastTransformMixin,
    check_array_finite,
    check_choice,
    check_int,
    check_real,
    fast_fit_rows,
    fast_rows,
)

INIT_METHODS = ("kmeans", "k-means++", "random", "time")


class ConditionalMixture(NamedTuple):
    """A mixture conditioned on observed columns, one per query (eq. 3.0.7).

    Attributes
    ----------
    weights : ndarray of shape (N, K)
        ``h_i(x)`` of eq. 3.0.5; rows sum to one.
    means : ndarray of shape (N, K, D_out)
        Component means of eq. 3.0.3.
    covariances : ndarray of shape (K, D_out, D_out) or (N, K, D_out, D_out)
        Component covariances of eq. 3.0.4.
    mean : ndarray of shape (N, D_out)
        Moment-matched mean, eq. 3.0.8.
    covariance : ndarray of shape (N, D_out, D_out)
        Moment-matched covariance, eq. 3.0.14.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.mixture import GMM
    >>> rng = np.random.default_rng(0)
    >>> t = rng.uniform(0, 1, 400)
    >>> y = np.c_[np.sin(6 * t), np.cos(6 * t)] + 0.05 * rng.normal(size=(400, 2))
    >>> gmm = GMM(5, init_params="time", random_state=0).fit(t[:, None], y)
    >>> cond = gmm.condition([[0.25], [0.5]], in_features=[0])
    >>> cond.mean.shape, cond.covariance.shape
    ((2, 2), (2, 2, 2))
    >>> density = cond.to_gmm(1)  # p(y | t = 0.5) as a fitted GMM
    >>> density.sample(3)[0].shape
    (3, 2)
    >>> bool(np.isfinite(density.score_samples(cond.mean[1:])).all())
    True
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    mean: np.ndarray
    covariance: np.ndarray

    def to_gmm(self, query: int = 0, **params):
        """The conditional mixture of one query as a fitted density ``GMM``.

        Parameters
        ----------
        query : int, default=0
            Row of the queries given to ``condition``.
        **params
            Constructor parameters of the returned model (``random_state`` for
            its ``sample``, say).

        Returns
        -------
        GMM
            A density over the conditioned-on columns ``out_features`` (in
            their order), fitted without EM: ``score_samples``, ``sample``,
            ``condition`` and ``marginalize`` work on it as on any fitted GMM.
            Its ``weights_``, ``means_`` and ``covariances_`` are ``weights[query]``,
            ``means[query]`` and the (query's) ``covariances``.
        """
        from ._gmm import GMM  # _gmm builds on this module

        n = self.weights.shape[0]
        query = check_int(query, "query", low=-n, high=n - 1)
        covs = self.covariances
        if covs.ndim == 4:  # one mixture per query (moving frames)
            covs = covs[query]
        return GMM.from_parameters(
            self.weights[query], self.means[query], covs, **params
        )


class BaseMixture(FastTransformMixin, DensityMixin, BaseEstimator):
    """Base class of the skpbd mixtures: the EM engine and GMR.

    Not meant to be instantiated; see :class:`skpbd.mixture.GMM`. Its
    ``transform`` and any subclass's skip scikit-learn's ``set_output`` wrapper
    while no container is configured (:class:`skpbd._validation.FastTransformMixin`).
    """

    # ------------------------------------------------------------------ hooks
    def _check_model_params(self, Z):  # pragma: no cover - every model overrides
        raise NotImplementedError

    def _m_step(self, data, resp):  # pragma: no cover
        raise NotImplementedError

    def _weighted_log_prob(self, data):  # pragma: no cover
        raise NotImplementedError

    def _n_parameters(self) -> int:  # pragma: no cover
        raise NotImplementedError

    def _get_state(self) -> dict:  # pragma: no cover
        raise NotImplementedError

    def _set_state(self, state: dict) -> None:  # pragma: no cover
        raise NotImplementedError

    def _em_data(self, Z):
        """What the E- and M-steps receive; models may precompute statistics."""
        return Z

    def _init_matrix(self, Z) -> np.ndarray:
        """The 2-D matrix that the clustering initializations partition."""
        return Z

    def _init_from_resp(self, data, resp) -> None:
        self._m_step(data, resp)

    def _means_shape(self) -> tuple[int, ...]:
        """Shape of ``means_`` for the data being fitted (default (K, D))."""
        return (self.n_components, self._n_joint)

    def _apply_user_init(self) -> None:
        """Override the initial parameters with ``weights_init``/``means_init``."""
        if self.weights_init is not None:
            self.weights_ = self._checked_weights_init()
        if self.means_init is not None:
            self.means_ = check_array_finite(
                self.means_init, "means_init", self._means_shape()
            )

    # --------------------------------------------------------------- fitting
    def _fit_data(self, X, y):
        """Validate the training data and return the joint matrix ``[X, y]``."""
        out_names = None
        if y is not None and hasattr(y, "columns"):
            out_names = [str(c) for c in y.columns]
        elif y is not None and getattr(y, "name", None) is not None:
            out_names = [str(y.name)]
        if y is None:
            X = fast_fit_rows(self, X)
            self.n_outputs_ = 0
            self._y_ndim = 0
            Z = X
        else:
            X, y = validate_data(
                self, X, y, dtype=np.float64, multi_output=True, y_numeric=True
            )
            y = np.asarray(y, dtype=np.float64)
            self._y_ndim = y.ndim
            y2 = y.reshape(len(y), -1)
            self.n_outputs_ = y2.shape[1]
            Z = np.hstack([X, y2])
        self._n_joint = Z.shape[1]
        if out_names is None:
            out_names = [f"y{j}" for j in range(self.n_outputs_)]
        self._output_names = out_names
        return Z

    def _check_common_params(self, n_samples: int) -> None:
        k = check_int(self.n_components, "n_components", low=1)
        if k > n_samples:
            raise ValueError(
                f"n_components={k} must be <= n_samples={n_samples}: every component "
                "needs data. Use fewer components or more samples."
            )
        check_real(self.tol, "tol", low=0.0)
        check_real(self.reg_covar, "reg_covar", low=0.0)
        check_int(self.max_iter, "max_iter", low=1)
        check_int(self.n_init, "n_init", low=1)
        check_int(self.verbose, "verbose", low=0)
        check_int(self.verbose_interval, "verbose_interval", low=1)
        check_choice(self.init_params, "init_params", INIT_METHODS)
        check_int(self.init_column, "init_column", low=0, high=self._n_joint - 1)
        if self.weights_init is not None:
            self._checked_weights_init()
        if self.means_init is not None:
            check_array_finite(self.means_init, "means_init", self._means_shape())

    def _checked_weights_init(self) -> np.ndarray:
        w = check_array_finite(self.weights_init, "weights_init", (self.n_components,))
        if (w < 0).any() or abs(w.sum() - 1.0) > 1e-6:
            raise ValueError(
                "weights_init must be non-negative and sum to 1; "
                f"got sum {w.sum():.6g}."
            )
        return w / w.sum()

    def _initial_resp(self, Z, rng) -> np.ndarray:
        """Initial responsibilities (N, K) from ``init_params``."""
        n, k = Z.shape[0], self.n_components
        resp = np.zeros((n, k))
        if self.init_params == "time":
            # Equal split along one column (PbDlib's time-based init), by rank so
            # that repeated time stamps or uneven sampling never leave a bin empty.
            order = np.argsort(Z[:, self.init_column], kind="stable")
            labels = np.empty(n, dtype=np.intp)
            labels[order] = (np.arange(n) * k) // n
        elif self.init_params == "random":
            resp = rng.uniform(size=(n, k))
            return resp / resp.sum(axis=1, keepdims=True)
        else:
            M = self._init_matrix(Z)
            if self.init_params == "kmeans":
                labels = KMeans(n_clusters=k, n_init=1, random_state=rng).fit(M).labels_
            else:
                centers, _ = kmeans_plusplus(M, k, random_state=rng)
                d2 = ((M[:, None, :] - centers[None, :, :]) ** 2).sum(-1)
                labels = d2.argmin(axis=1)
        resp[np.arange(n), labels] = 1.0
        return resp

    def _log_likelihood(self, data) -> np.ndarray:
        """``log p(z)`` per sample (eq. 2.0.2), (N,)."""
        return logsumexp_rows(self._weighted_log_prob(data))

    def _e_step(self, data) -> tuple[np.ndarray, np.ndarray]:
        """Log-normalizer (N,) and responsibilities (eq. 2.0.5, 2.3.5)."""
        e, total, peak = shifted_exp(self._weighted_log_prob(data))
        e /= total.reshape((-1,) + (1,) * (e.ndim - 1))
        return np.log(total) + peak, e

    def _verbose_print(self, level: int, message: str) -> None:
        if self.verbose >= level:
            print(message, flush=True)  # verbose-gated

    def fit(self, X, y=None):
        """Estimate the model parameters with the EM algorithm.

        Parameters
        ----------
        X : array-like of shape (N, n_features)
            Inputs (for regression) or the whole data (for density estimation).
        y : array-like of shape (N,) or (N, n_outputs), default=None
            Outputs. When given, the joint density of ``[X, y]`` is learned and
            ``predict(X)`` returns ``E[y | X]`` by GMR.

        Returns
        -------
        self : object
        """
        Z = self._fit_data(X, y)
        self._check_common_params(Z.shape[0])
        self._check_model_params(Z)
        data = self._em_data(Z)
        resume = self.warm_start and hasattr(self, "converged_")
        if resume and self.means_.shape != self._means_shape():
            raise ValueError(
                "warm_start=True resumes the previous fit, whose means have shape "
                f"{self.means_.shape}; n_components and the data width now ask for "
                f"{self._means_shape()}. Set warm_start=False."
            )
        n_init = 1 if resume else self.n_init
        # The 'time' split draws nothing: building a RandomState costs ~0.14 ms.
        rng = (
            None
            if self.init_params == "time"
            else check_random_state(self.random_state)
        )

        best = (-np.inf, None, 0, False)
        for init in range(n_init):
            self._verbose_print(1, f"Initialization {init}")
            if not resume:
                self._init_from_resp(data, self._initial_resp(Z, rng))
                self._apply_user_init()
            lower_bound, converged, n_iter = -np.inf, False, 0
            start = perf_counter()
            for n_iter in range(1, self.max_iter + 1):
                previous = lower_bound
                log_norm, resp = self._e_step(data)
                self._m_step(data, resp)
                lower_bound = float(log_norm.mean())
                change = lower_bound - previous
                if self.verbose and n_iter % self.verbose_interval == 0:
                    detail = (
                        f"\t time lapse {perf_counter() - start:.5f}s\t "
                        f"ll change {change:.5f}"
                        if self.verbose >= 2
                        else ""
                    )
                    self._verbose_print(1, f"  Iteration {n_iter}{detail}")
                if abs(change) < self.tol:
                    converged = True
                    break
            self._verbose_print(
                1,
                f"Initialization {'converged' if converged else 'did not converge'}."
                f" time lapse {perf_counter() - start:.5f}s\t lower bound "
                f"{lower_bound:.5f}",
            )
            if best[1] is None or lower_bound > best[0]:
                best = (lower_bound, self._get_state(), n_iter, converged)

        self.lower_bound_, state, self.n_iter_, self.converged_ = best
        self._set_state(state)
        if not self.converged_:
            warnings.warn(
                "EM did not converge in the best initialization: increase max_iter "
                "or tol, try another init_params, or check the data for degenerate "
                "columns.",
                ConvergenceWarning,
                stacklevel=2,
            )
        self._after_fit()
        return self

    def _after_fit(self) -> None:
        """Precompute the GMR terms for the fitted split (inputs X, outputs y)."""
        if self.n_outputs_:
            n_in = self.n_features_in_
            self._gmr_terms_ = self._gmr_terms(
                np.arange(n_in), np.arange(n_in, self._n_joint)
            )

    # GMR of the fitted split (inputs X, outputs y), all through the one kernel
    # (skpbd._gmr) for one query and for a batch alike. A model whose regression
    # differs (wrapped outputs, say) overrides these three on validated X.
    def _regress(self, X, return_cov: bool):
        """GMR moments (eq. 3.0.8, 3.0.14) for validated queries (N, n_in)."""
        return _gmr.moments(self._gmr_terms_, X, return_cov)

    def _input_posterior(self, X) -> np.ndarray:
        """GMR input weights ``h_i(x)`` (eq. 3.0.5), (N, K)."""
        return _gmr.input_weights(self._gmr_terms_, X)

    def _input_log_marginal(self, X) -> np.ndarray:
        """``log p(x)`` under the inputs' marginal mixture, (N,)."""
        return _gmr.log_input_weights(self._gmr_terms_, X)[1]

    def _gmr_terms(self, in_idx, out_idx) -> _gmr.GMRTerms:
        return _gmr.precompute(
            self.weights_, self.means_, self.covariances_, in_idx, out_idx
        )

    # --------------------------------------------------------------- scoring
    def _joint_rows(self, X, y) -> np.ndarray:
        """Validated ``[X, y]`` rows for scoring."""
        y = check_array_finite(y, "y")
        y2 = y.reshape(len(y), -1) if y.ndim else y.reshape(1, 1)
        if y2.shape != (X.shape[0], self.n_outputs_):
            raise ValueError(
                f"y must have {X.shape[0]} rows (one per row of X) and "
                f"{self.n_outputs_} output columns; got shape {y.shape}."
            )
        return np.hstack([X, y2])

    def score_samples(self, X, y=None) -> np.ndarray:
        """Log-likelihood of each sample (eq. 2.0.2).

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        y : array-like of shape (N,) or (N, n_outputs), default=None
            For a model fitted with outputs: with ``y``, the joint
            ``log p([x, y])``; without it, the marginal ``log p(x)`` of the
            inputs. Ignored by a density model fitted on X alone.

        Returns
        -------
        ndarray of shape (N,)
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        if not self.n_outputs_:
            Z = X
        elif y is None:
            return self._input_log_marginal(X)
        else:
            Z = self._joint_rows(X, y)
        return self._log_likelihood(self._em_data(Z))

    def score(self, X, y=None) -> float:
        """Mean log-likelihood per sample (eq. 2.0.4 divided by N).

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        y : array-like of shape (N,) or (N, n_outputs), default=None
            As in :meth:`score_samples`.

        Returns
        -------
        float
        """
        return float(self.score_samples(X, y).mean())

    def bic(self, X, y=None) -> float:
        """Bayesian information criterion ``-2 log L + p log N`` (lower is better).

        ``p`` is the model's own number of free parameters.
        """
        n = np.shape(X)[0]
        return -2.0 * self.score(X, y) * n + self._n_parameters() * np.log(n)

    def aic(self, X, y=None) -> float:
        """Akaike information criterion ``-2 log L + 2 p`` (lower is better)."""
        n = np.shape(X)[0]
        return -2.0 * self.score(X, y) * n + 2.0 * self._n_parameters()

    # ------------------------------------------------------------ generating
    def sample(self, n_samples: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Draw samples of the joint variable ``[X, y]`` from the fitted mixture.

        Parameters
        ----------
        n_samples : int, default=1

        Returns
        -------
        Z : ndarray of shape (n_samples, n_features + n_outputs)
            Samples grouped by component, as in ``GaussianMixture.sample``.
        labels : ndarray of shape (n_samples,)
            Component of each sample.
        """
        check_is_fitted(self)
        n_samples = check_int(n_samples, "n_samples", low=1)
        rng = check_random_state(self.random_state)
        counts = rng.multinomial(n_samples, self.weights_)
        labels = np.repeat(np.arange(self.n_components), counts)
        chol = _gauss.cholesky(self.covariances_)
        noise = rng.standard_normal((n_samples, self.means_.shape[1]))
        Z = self.means_[labels] + np.einsum("nij,nj->ni", chol[labels], noise)
        return Z, labels

    # ------------------------------------------------------------ regression
    def _require_outputs(self) -> None:
        if not getattr(self, "n_outputs_", 0):
            raise ValueError(
                f"{type(self).__name__} was fitted as a density on X alone, so there "
                "is no y to predict. Fit with fit(X, y) to regress y on X, or use "
                "condition(X_in, in_features, out_features) to condition the "
                "density on any of its columns."
            )

    def predict(self, X, return_cov: bool = False):
        """GMR: conditional mean of ``y`` given ``X`` (eq. 3.0.8).

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        return_cov : bool, default=False
            Also return the conditional covariance (eq. 3.0.14).

        Returns
        -------
        mean : ndarray of shape (N,) or (N, n_outputs)
            Shaped as the ``y`` given to ``fit``.
        cov : ndarray of shape (N, n_outputs, n_outputs)
            Only when ``return_cov`` is True.
        """
        if not hasattr(self, "_gmr_terms_"):
            check_is_fitted(self)
            self._require_outputs()
        X = fast_rows(self, X, self.n_features_in_)
        mean, cov = self._regress(X, return_cov)
        if self._y_ndim == 1:
            mean = mean[:, 0]
        return (mean, cov) if return_cov else mean

    def predict_proba(self, X) -> np.ndarray:
        """Posterior probability of each component given the observed columns.

        For a model fitted with outputs these are the GMR input weights
        ``h_i(x)`` of eq. 3.0.5 (the outputs are not observed); for a density
        model, the responsibilities of eq. 2.0.5.

        Parameters
        ----------
        X : array-like of shape (N, n_features)

        Returns
        -------
        ndarray of shape (N, K)
        """
        check_is_fitted(self)
        if self.n_outputs_:
            return self._input_posterior(fast_rows(self, X, self.n_features_in_))
        X = validate_data(self, X, reset=False, dtype=np.float64)
        _, resp = self._e_step(self._em_data(X))
        return resp.reshape(resp.shape[0], -1, resp.shape[-1]).sum(axis=1)

    def transform(self, X) -> np.ndarray:
        """GMR mean and covariance flattened into rows, for a Pipeline.

        Parameters
        ----------
        X : array-like of shape (N, n_features)

        Returns
        -------
        ndarray of shape (N, n_outputs + n_outputs**2)
            ``[mean, vec(cov)]`` with ``vec`` row-major; names from
            :meth:`get_feature_names_out`.
        """
        mean, cov = self.predict(X, return_cov=True)
        mean = mean.reshape(len(cov), -1)
        return np.hstack([mean, cov.reshape(len(cov), -1)])

    def get_feature_names_out(self, input_features=None) -> np.ndarray:
        """Names of the :meth:`transform` columns: means, then covariances."""
        check_is_fitted(self)
        self._require_outputs()
        names = self._output_names
        cov = [f"cov_{a}_{b}" for a in names for b in names]
        return np.asarray(list(names) + cov, dtype=object)

    def _joint_names(self) -> list[str]:
        if hasattr(self, "feature_names_in_"):
            inputs = [str(c) for c in self.feature_names_in_]
        else:
            inputs = [f"x{j}" for j in range(self.n_features_in_)]
        return inputs + list(self._output_names)

    def _resolve_columns(self, features, name: str) -> np.ndarray:
        """Column indices of ``features``: indices, names, or a boolean mask."""
        names = self._joint_names()
        values = np.atleast_1d(np.asarray(features, dtype=object))
        is_bool = [isinstance(f, (bool, np.bool_)) for f in values]
        if values.ndim == 1 and all(is_bool) and len(values) == len(names):
            values = np.flatnonzero(values.astype(bool)).astype(object)
        elif any(is_bool):
            raise TypeError(
                f"{name} must hold column indices or feature names, or be a "
                f"boolean mask of length {len(names)}; got {features!r}."
            )
        idx = []
        for f in values:
            if isinstance(f, str):
                if f not in names:
                    raise ValueError(f"{name}: unknown feature {f!r}; known: {names}.")
                idx.append(names.index(f))
            elif isinstance(f, (int, np.integer)) and 0 <= f < len(names):
                idx.append(int(f))
            else:
                raise ValueError(
                    f"{name} must hold column indices in [0, {len(names)}) or "
                    f"feature names; got {f!r}."
                )
        idx = np.asarray(idx, dtype=np.intp)
        if len(np.unique(idx)) != len(idx) or len(idx) == 0:
            raise ValueError(f"{name} must list distinct columns; got {features!r}.")
        return idx

    def condition(self, X_in, in_features, out_features=None) -> ConditionalMixture:
        """Condition the fitted joint density on any of its columns (eq. 3.0.7).

        Parameters
        ----------
        X_in : array-like of shape (N, len(in_features))
            Observed values of the conditioning columns.
        in_features : sequence of int or str, or boolean mask
            Columns of the joint variable ``[X, y]`` that are observed, as indices
            or feature names (``x0, x1, ..., y0, ...`` unless names were given),
            or a boolean mask of length ``n_features_in_ + n_outputs_``. A bool
            is never read as the index 0 or 1 (TypeError).
        out_features : sequence of int or str, or boolean mask, default=None
            Columns to predict; default: all the others.

        Returns
        -------
        ConditionalMixture
            Per-query weights, component means and covariances, and the
            moment-matched mean and covariance;
            :meth:`ConditionalMixture.to_gmm` turns one query's mixture into a
            fitted :class:`~skpbd.mixture.GMM` to score or sample.

        Examples
        --------
        >>> import numpy as np
        >>> from skpbd.mixture import GMM
        >>> rng = np.random.default_rng(0)
        >>> Z = rng.normal(size=(300, 3)) @ [[1, 0.5, 0], [0, 1, 0.3], [0, 0, 1]]
        >>> gmm = GMM(2, random_state=0).fit(Z)
        >>> cond = gmm.condition([[0.0, 1.0]], in_features=[0, 2])
        >>> cond.mean.shape, cond.weights.shape
        ((1, 1), (1, 2))
        >>> cond.to_gmm().n_features_in_
        1
        """
        check_is_fitted(self)
        in_idx, out_idx, X_in = self._condition_args(X_in, in_features, out_features)
        terms = self._split_terms(in_idx, out_idx)
        return ConditionalMixture(
            *_gmr.conditional_mixture(terms, X_in), *_gmr.moments(terms, X_in)
        )

    def _split_terms(self, in_idx, out_idx) -> _gmr.GMRTerms:
        """GMR terms of one split, built once per split and fitted state.

        ``condition`` is called again and again with the same split (once per
        control tick, say); the terms (Cholesky factors, slopes) cost most of
        a call. The cache holds copies of the parameters it was built from and
        is used only while they are equal to the current ones, so a refit or
        an edited parameter rebuilds it.
        """
        params = (self.weights_, self.means_, self.covariances_)
        cache = getattr(self, "_split_cache", None)
        if cache is None or not all(
            np.array_equal(a, b) for a, b in zip(cache[0], params, strict=True)
        ):
            cache = self._split_cache = (tuple(np.copy(a) for a in params), {})
        key = (tuple(in_idx.tolist()), tuple(out_idx.tolist()))
        if key not in cache[1]:
            cache[1][key] = self._gmr_terms(in_idx, out_idx)
        return cache[1][key]

    def marginalize(self, features):
        """The exact marginal density of some columns, as a fitted ``GMM``.

        The marginal of a Gaussian mixture keeps the weights and takes each
        component's mean and covariance on the kept columns (integrating a
        Gaussian over the other columns leaves its marginal Gaussian).

        Parameters
        ----------
        features : sequence of int or str, or boolean mask
            Columns of the joint variable ``[X, y]`` to keep, in the order
            given, as indices, feature names (``x0, ..., y0, ...`` unless names
            were given) or a boolean mask of length ``n_features_in_ +
            n_outputs_``.

        Returns
        -------
        GMM
            A density over the kept columns (``n_features_in_`` of them, no
            outputs), fitted without EM, with the same ``reg_covar`` and
            ``random_state``; its ``covariance_type`` is ``"full"`` whatever
            this model's (the covariances of a diagonal, tied or spherical, or
            factor-analysis model, restricted to the kept columns).

        Examples
        --------
        >>> import numpy as np
        >>> from skpbd.mixture import GMM
        >>> rng = np.random.default_rng(0)
        >>> Z = rng.normal(size=(300, 3)) @ [[1, 0.5, 0], [0, 1, 0.3], [0, 0, 1]]
        >>> gmm = GMM(2, random_state=0).fit(Z)
        >>> marginal = gmm.marginalize([2, 0])
        >>> marginal.means_.shape, marginal.covariances_.shape
        ((2, 2), (2, 2, 2))
        >>> bool(np.allclose(marginal.means_, gmm.means_[:, [2, 0]]))
        True
        """
        from ._gmm import GMM  # _gmm builds on this module

        check_is_fitted(self)
        if np.ndim(self.means_) != 2:
            raise TypeError(
                f"{type(self).__name__}.marginalize needs one joint Gaussian per "
                "component; build one first (e.g. TPGMM.to_gmm(frames))."
            )
        idx = self._resolve_columns(features, "features")
        marginal = GMM.from_parameters(
            self.weights_,
            self.means_[:, idx],
            self.covariances_[:, idx[:, None], idx],
            reg_covar=self.reg_covar,
            random_state=self.random_state,
        )
        if hasattr(self, "feature_names_in_"):
            names = self._joint_names()
            marginal.feature_names_in_ = np.asarray(
                [names[i] for i in idx], dtype=object
            )
        return marginal

    def _condition_args(self, X_in, in_features, out_features):
        """Resolved column indices and validated queries for :meth:`condition`."""
        in_idx = self._resolve_columns(in_features, "in_features")
        if out_features is None:
            out_idx = np.setdiff1d(np.arange(self._n_joint), in_idx)
        else:
            out_idx = self._resolve_columns(out_features, "out_features")
        if np.intersect1d(in_idx, out_idx).size or out_idx.size == 0:
            raise ValueError(
                "in_features and out_features must be disjoint and out_features "
                "must not be empty."
            )
        X_in = check_array_finite(X_in, "X_in")
        if X_in.ndim == 1 and len(in_idx) == 1:
            X_in = X_in[:, None]
        if X_in.ndim != 2 or X_in.shape[1] != len(in_idx):
            raise ValueError(
                f"X_in must have shape (N, {len(in_idx)}); got {X_in.shape}."
            )
        return in_idx, out_idx, X_in

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = False
        tags.non_deterministic = False
        return tags
