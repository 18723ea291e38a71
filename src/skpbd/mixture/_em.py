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
together), then the model's M-step. It stops when the mean log-likelihood rises by
at most ``tol`` (see :func:`_stopped`); like ``sklearn.mixture.GaussianMixture``,
``lower_bound_`` is the mean log-likelihood computed in the last E-step and
``lower_bounds_`` holds one per iteration.
"""

from __future__ import annotations

import os
import warnings
from time import perf_counter
from typing import NamedTuple

import numpy as np
import scipy.sparse
from sklearn.base import BaseEstimator, DensityMixin
from sklearn.cluster import KMeans, kmeans_plusplus
from sklearn.exceptions import ConvergenceWarning
from sklearn.metrics import pairwise_distances_argmin
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted, validate_data

from .. import _gauss, _gmr, _parallel
from .._doc_link import DocLinkMixin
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
from . import _online, _stats

INIT_METHODS = ("kmeans", "k-means++", "random", "random_from_data", "time")

# Largest relative asymmetry, max|P - P^T| / max|P| per matrix, accepted in a
# user's precision matrix (then symmetrized): well above the rounding of an inverse
# computed in float64 (about eps * cond, 2e-7 at cond = 1e9), far below any
# asymmetry that is not rounding (a triangular factor passed by mistake is O(1)).
SYMMETRY_RTOL = 1e-6

# float64 arrays of shape (N, K) that EM holds at once: the responsibilities that
# the M-step reads, and the weighted log-likelihoods of the next E-step with the
# responsibilities normalized from them.
_RESP_ARRAYS = 3


def physical_memory() -> int | None:
    """Bytes of physical memory of this machine, or None where the OS does not say.

    The bound above which :func:`check_memory` refuses a request: what needs more
    cannot be held, whatever else runs.
    """
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # not POSIX (Windows)
        return None


def _format_bytes(n_bytes: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n_bytes < 1000 or unit == "TB":
            return f"{n_bytes:.3g} {unit}"
        n_bytes /= 1000
    raise AssertionError("unreachable")


def check_memory(n_bytes: int, request: str, advice: str) -> None:
    """Refuse a request whose arrays would not fit in this machine's memory.

    Parameters
    ----------
    n_bytes : int
        Estimated peak bytes of the request, computed before allocating.
    request : str
        What is asked, for the message (e.g. ``"sample(n_samples=10000000000)"``).
    advice : str
        How to ask for less.

    Raises
    ------
    ValueError
        If ``n_bytes`` exceeds :func:`physical_memory`; the message gives both
        figures.
    """
    limit = physical_memory()
    if limit is not None and n_bytes > limit:
        raise ValueError(
            f"{request} needs about {_format_bytes(n_bytes)} of memory, more than "
            f"this machine's {_format_bytes(limit)} of physical memory. {advice}"
        )


def check_precisions(precisions, name: str, shape: tuple) -> np.ndarray:
    """User precision matrices: shape, finite, symmetric, positive definite.

    Parameters
    ----------
    precisions : array-like of shape (..., D, D)
    name : str
        Argument name for the messages.
    shape : tuple
        The exact shape expected.

    Returns
    -------
    ndarray of shape ``shape``
        The matrices, symmetrized (their asymmetry is at most ``SYMMETRY_RTOL``
        of their largest entry).

    Raises
    ------
    ValueError
        Naming ``name``, if a matrix has the wrong shape, a non-finite entry, an
        asymmetry above ``SYMMETRY_RTOL`` or a non-positive eigenvalue.
    """
    p = check_array_finite(precisions, name, shape)
    asym = np.abs(p - np.swapaxes(p, -1, -2)).max(axis=(-2, -1))
    scale = np.abs(p).max(axis=(-2, -1))
    bad = asym > SYMMETRY_RTOL * scale
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name} must hold symmetric matrices; the one at index {where} differs "
            f"from its transpose by {asym[where]:.3g} (its largest entry is "
            f"{scale[where]:.3g})."
        )
    p = _gauss.symmetrize(p)
    _gauss.cholesky(p, name=name)  # raises, naming it, unless positive definite
    return p


def _refuse_sparse(value, name: str) -> None:
    """TypeError for a sparse matrix: the mixtures need dense arrays.

    scikit-learn refuses a sparse X for an estimator without the sparse input tag;
    its validation of y lets a sparse y through, so it is refused here, naming it.
    """
    if scipy.sparse.issparse(value):
        raise TypeError(
            f"{name} is a sparse matrix, but skpbd's mixtures need dense data; pass "
            f"{name}.toarray()."
        )


def _stopped(change: float, tol: float, first: bool) -> bool:
    """The EM stopping rule on the change of the mean log-likelihood.

    An exact EM step never lowers the likelihood, so a change of at most ``tol``
    (a rise that small, no change, or a fall: rounding at the floating-point
    floor, or the regularization of the M-step, which makes it no exact
    maximization) ends the run: even ``tol=0`` stops once the bound no longer
    rises. The first iteration of a warm start compares with the previous
    fit's bound, possibly on other data, so there only ``|change| <= tol`` counts.
    """
    return (abs(change) if first else change) <= tol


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


class BaseMixture(DocLinkMixin, FastTransformMixin, DensityMixin, BaseEstimator):
    """Base class of the skpbd mixtures: the EM engine and GMR.

    Not meant to be instantiated; see :class:`skpbd.mixture.GMM`. Its
    ``transform`` and any subclass's skip scikit-learn's ``set_output`` wrapper
    while no container is configured (:class:`skpbd._validation.FastTransformMixin`).
    """

    # ------------------------------------------------------------------ hooks
    def _check_model_params(self, Z):  # pragma: no cover - every model overrides
        raise NotImplementedError

    def _stats_from_resp(self, data, resp):  # pragma: no cover
        raise NotImplementedError

    def _m_step_from_stats(self, stats) -> None:  # pragma: no cover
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

    # The M-step is the model's update from weighted sufficient statistics
    # (mixture._stats): fit, partial_fit and skpbd.distributed all run it, on the
    # statistics of all the data, of a running average, or of summed blocks.
    def _m_step(self, data, resp) -> None:
        """M-step (eq. 2.0.6-2.0.8): the statistics of ``resp``, then the update."""
        self._m_step_from_stats(self._stats_from_resp(data, resp))

    def _add_stats(self, a, b):
        """Statistics of the union of two sets of samples (default: same chart)."""
        return _stats.add(a, b)

    def _e_step_stats(self, data):
        """The E-step's mean log-likelihood and the M-step's statistic, or None.

        A model whose E-step can hand the statistic of its responsibilities
        over block by block (one threaded pass over the data, GMM and TPGMM)
        returns ``(bound, stats)``; by default None, and :meth:`_em_step` runs
        ``_e_step`` then ``_m_step``.
        """
        return None

    def _em_step(self, data) -> float:
        """One EM iteration on in-memory data; the E-step's mean log-likelihood."""
        fused = self._e_step_stats(data)
        if fused is None:
            log_norm, resp = self._e_step(data)
            self._m_step(data, resp)
            return float(log_norm.mean())
        bound, stats = fused
        self._m_step_from_stats(stats)
        return bound

    def _init_matrix(self, Z) -> np.ndarray:
        """The 2-D matrix that the clustering initializations partition."""
        return Z

    def _init_from_resp(self, data, resp) -> None:
        self._m_step(data, resp)

    def _means_shape(self) -> tuple[int, ...]:
        """Shape of ``means_`` for the data being fitted (default (K, D))."""
        return (self.n_components, self._n_joint)

    def _user_init_complete(self) -> bool:
        """Whether the user's initial parameters set every fitted parameter.

        Then, as in scikit-learn, no responsibilities are computed to initialize
        (no clustering runs). True when ``weights_init``, ``means_init`` and
        ``precisions_init`` are all given; a model with other parameters (MFA's
        loadings) has no ``precisions_init`` and always clusters.
        """
        return all(
            getattr(self, name, None) is not None
            for name in ("weights_init", "means_init", "precisions_init")
        )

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
        _refuse_sparse(y, "y")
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
        _parallel.n_threads(getattr(self, "n_jobs", 1))  # ValueError naming n_jobs
        reg_covar = check_real(self.reg_covar, "reg_covar", low=0.0)
        check_int(self.max_iter, "max_iter", low=0)
        check_int(self.n_init, "n_init", low=1)
        if not isinstance(self.verbose, (bool, np.bool_)):
            check_int(self.verbose, "verbose", low=0)
        if not isinstance(self.warm_start, (bool, np.bool_)):
            raise ValueError(
                f"warm_start must be True or False; got {self.warm_start!r}."
            )
        check_int(self.verbose_interval, "verbose_interval", low=1)
        check_choice(self.init_params, "init_params", INIT_METHODS)
        if self.init_params == "random_from_data" and reg_covar == 0:
            raise ValueError(
                "init_params='random_from_data' starts every component at one sample, "
                "with covariance reg_covar * I; it needs reg_covar > 0."
            )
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
        elif self.init_params == "random_from_data":
            # One distinct sample per component, the others unassigned (as in
            # scikit-learn): the M-step centres component k on its sample.
            resp[rng.choice(n, size=k, replace=False), np.arange(k)] = 1.0
            return resp
        else:
            M = self._init_matrix(Z)
            if self.init_params == "kmeans":
                labels = KMeans(n_clusters=k, n_init=1, random_state=rng).fit(M).labels_
            else:
                centers, _ = kmeans_plusplus(M, k, random_state=rng)
                # Nearest seed, in blocks of samples (no (N, K, D) temporary).
                labels = pairwise_distances_argmin(M, centers)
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

    def _em_bytes(self, n_samples: int, n_columns: int) -> int:
        """Estimated peak bytes of EM on ``(n_samples, n_columns)`` data (hook).

        The engine's own arrays: ``_RESP_ARRAYS`` float64 arrays of shape (N, K)
        and two copies of the data. A model whose steps hold larger temporaries
        adds them.
        """
        k = self.n_components
        return 8 * n_samples * (_RESP_ARRAYS * k + 2 * n_columns)

    def _run_em(self, step, lower_bound: float, init: int):
        """EM from the current parameters until :func:`_stopped` or ``max_iter``.

        ``step()`` runs one iteration (E-step, M-step) and returns the E-step's
        mean log-likelihood: :meth:`_em_step` on in-memory data, or the summed
        blocks of :func:`skpbd.distributed.fit`. ``lower_bound`` is the bound to
        compare the first iteration with (the previous fit's on a warm start,
        else -inf). Returns the last bound, the bounds of every iteration, and
        whether the run converged.
        """
        bounds: list[float] = []
        converged = False
        start = perf_counter()
        first = np.isfinite(lower_bound)
        # The iterations' kernels each limit BLAS to one thread; taken once here,
        # the limit costs ~8 us per fit instead of per kernel call and iteration.
        with _parallel.single_threaded_blas():
            for n_iter in range(1, self.max_iter + 1):
                previous = lower_bound
                lower_bound = step()
                bounds.append(lower_bound)
                change = lower_bound - previous
                if self.verbose >= 2 and n_iter % self.verbose_interval == 0:
                    print(  # verbose-gated
                        f"  Iteration {n_iter}\t lower bound {lower_bound:.10g}\t "
                        f"ll change {change:.3e}\t "
                        f"elapsed {perf_counter() - start:.3f}s",
                        flush=True,
                    )
                if _stopped(change, self.tol, first and n_iter == 1):
                    converged = True
                    break
        self._verbose_print(
            1,
            f"Initialization {init} "
            f"{'converged' if converged else 'did not converge'}: "
            f"{len(bounds)} iterations, lower bound {lower_bound:.10g}, "
            f"{perf_counter() - start:.3f}s",
        )
        return lower_bound, bounds, converged

    def fit(self, X, y=None):
        """Estimate the model parameters with the EM algorithm.

        Each of ``n_init`` initializations runs EM until the mean log-likelihood
        rises by at most ``tol`` or ``max_iter`` iterations have run; the one
        with the highest final bound is kept. ``max_iter=0`` only initializes.
        With ``warm_start=True`` a fitted model continues from its parameters
        and its ``lower_bound_``, as ``sklearn.mixture.GaussianMixture`` does.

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
        return self._fit(X, y)

    def _fit(self, X, y, em_step=None):
        """:meth:`fit`, with EM iterations run by ``em_step`` when given.

        ``X, y`` are validated and initialize the model (every initialization
        method sees them); ``em_step()``, if given, runs each iteration instead of
        :meth:`_em_step` on them and returns the mean log-likelihood. That is how
        :func:`skpbd.distributed.fit` initializes from a sample of the blocks and
        iterates over all of them.
        """
        Z = self._fit_data(X, y)
        self._check_common_params(Z.shape[0])
        self._check_model_params(Z)
        resume = self.warm_start and hasattr(self, "converged_")
        if resume and self.means_.shape != self._means_shape():
            raise ValueError(
                "warm_start=True resumes the previous fit, whose means have shape "
                f"{self.means_.shape}; n_components and the data width now ask for "
                f"{self._means_shape()}. Set warm_start=False."
            )
        check_memory(
            self._em_bytes(*Z.shape),
            f"EM with n_components={self.n_components} on {Z.shape[0]} samples of "
            f"{Z.shape[1]} columns",
            "Use fewer components or fewer samples.",
        )
        data = self._em_data(Z)
        n_init = 1 if resume else self.n_init
        # The 'time' split draws nothing: building a RandomState costs ~0.14 ms.
        rng = (
            None
            if self.init_params == "time"
            else check_random_state(self.random_state)
        )

        best = None
        for init in range(n_init):
            self._verbose_print(1, f"Initialization {init}")
            if not resume:
                if not self._user_init_complete():
                    self._init_from_resp(data, self._initial_resp(Z, rng))
                self._apply_user_init()
            if self.max_iter == 0:
                # Initialization only, as in scikit-learn: no bound was computed,
                # the last initialization is kept and nothing has converged.
                best = (-np.inf, self._get_state(), [], False)
                continue
            previous = self.lower_bound_ if resume else -np.inf
            lower_bound, bounds, converged = self._run_em(
                em_step or (lambda: self._em_step(data)), previous, init
            )
            if best is None or lower_bound > best[0]:
                best = (lower_bound, self._get_state(), bounds, converged)

        self.lower_bound_, state, bounds, self.converged_ = best
        self.lower_bounds_ = np.asarray(bounds, dtype=float)
        self.n_iter_ = len(bounds)
        self._set_state(state)
        if not self.converged_ and self.max_iter > 0:
            warnings.warn(
                "EM did not converge in the best initialization: increase max_iter "
                "or tol, try another init_params, or check the data for degenerate "
                "columns.",
                ConvergenceWarning,
                stacklevel=2,
            )
        self._after_fit()
        # fit starts over: partial_fit's running statistics begin again.
        self._running_stats_ = None
        self.n_batch_iter_ = 0
        return self

    # --------------------------------------------------------- online EM
    def partial_fit(self, X, y=None):
        """Update the model with one chunk of data by stepwise EM (report §2).

        The first call (on an unfitted model) initializes by :meth:`fit` on its
        chunk; each later call, or a call after :meth:`fit`, runs one E-step on
        the chunk with the current parameters and moves the running sufficient
        statistics towards the chunk's by the step size ``rho_t = max((t +
        learning_offset) ** -learning_decay, forgetting)`` (Cappé & Moulines,
        2009; Neal & Hinton, 1998), then runs the M-step on them. Nothing but
        the statistics (O(K D^2)) is kept between calls, so a stream of any length
        fits in memory. :meth:`fit` starts over. For a model with inputs (fitted
        with ``y``), a chunk is first assigned to the components by its inputs
        (``h_k(x)``, eq. 3.0.5) and the E-step is taken at the parameters that
        assignment gives: a new demonstration in a new situation is then not
        handed to the few widest components of a model that saw few situations.

        Parameters
        ----------
        X : array-like of shape (N_chunk, n_features)
            Inputs of the chunk, with the same columns (and feature names) as in
            the first call.
        y : array-like of shape (N_chunk,) or (N_chunk, n_outputs), default=None
            Outputs, if the model learns the joint density of ``[X, y]``: given in
            every call or in none.

        Returns
        -------
        self : object

        Examples
        --------
        >>> import numpy as np
        >>> from skpbd import GMM
        >>> rng = np.random.default_rng(0)
        >>> gmm = GMM(n_components=2, random_state=0)
        >>> for _ in range(5):
        ...     chunk = np.concatenate([rng.normal(-3, 1, 100), rng.normal(3, 1, 100)])
        ...     gmm = gmm.partial_fit(chunk[:, None])
        >>> gmm.n_batch_iter_
        5
        >>> np.sort(gmm.means_.ravel()).round(0)
        array([-3.,  3.])
        """
        _online.check_schedule(self)
        if not hasattr(self, "converged_"):
            self._fit(X, y)
            # The first chunk's statistics at the fitted parameters start the
            # running average.
            Z = self._fitted_rows(X, y)
            data = self._em_data(Z)
            _, resp = self._e_step(data)
            self._running_stats_ = _online.per_sample(
                self._stats_from_resp(data, resp), Z.shape[0]
            )
            self.n_batch_iter_ = 1
            return self
        if (y is None) != (self.n_outputs_ == 0):
            raise ValueError(
                "y must be given in every call to partial_fit or in none: the model "
                f"was fitted {'with' if self.n_outputs_ else 'without'} outputs."
            )
        Z = self._fitted_rows(X, y)
        data = self._em_data(Z)
        t = getattr(self, "n_batch_iter_", 0)
        previous = getattr(self, "_running_stats_", None)
        rho = 1.0 if previous is None else _online.step_size(self, t)

        def update(resp):
            chunk = _online.per_sample(self._stats_from_resp(data, resp), len(Z))
            if previous is None:  # after fit: the chunk is the whole history
                return chunk
            return self._add_stats(
                _stats.scale(previous, 1.0 - rho), _stats.scale(chunk, rho)
            )

        input_resp = self._input_resp(Z[:, : self.n_features_in_])
        log_norm, resp = self._e_step(data)
        if input_resp is not None:
            # A chunk unlike what the model has seen (a new situation of a TP
            # skill, say) is scored by the narrow components of few earlier
            # chunks: the plain E-step hands all its samples to the widest few.
            # Its inputs (time, for a skill) assign it reliably: update with
            # those first, then take the E-step at the updated parameters.
            self._m_step_from_stats(update(input_resp))
            _, resp = self._e_step(data)
        running = update(resp)
        self._m_step_from_stats(running)
        self._running_stats_ = running
        self.n_batch_iter_ = t + 1
        self.lower_bound_ = float(log_norm.mean())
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

    def _input_resp(self, X) -> np.ndarray | None:
        """Responsibilities of a chunk from its inputs alone, for partial_fit.

        ``h_k(x)`` (eq. 3.0.5) for a model fitted with outputs; None for a density
        model (then partial_fit starts from the plain E-step).
        """
        return self._input_posterior(X) if self.n_outputs_ else None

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
    def _fitted_rows(self, X, y) -> np.ndarray:
        """Rows of a fitted model's joint data, validated with ``reset=False``.

        ``X`` alone for a density model, ``[X, y]`` (:meth:`_joint_rows`) for a
        model fitted with outputs.
        """
        X = fast_rows(self, X, self.n_features_in_)
        _refuse_sparse(y, "y")
        return self._joint_rows(X, y) if self.n_outputs_ else X

    def _joint_rows(self, X, y) -> np.ndarray:
        """Validated ``[X, y]`` rows for scoring: ``y`` shaped as ``fit`` takes it."""
        y = check_array_finite(y, "y")
        n, d = X.shape[0], self.n_outputs_
        allowed = [(n, d)] + ([(n,)] if d == 1 else [])
        if y.shape not in allowed:
            raise ValueError(
                f"y must have {n} rows (one per row of X) and {d} output columns, "
                f"shape {' or '.join(map(str, allowed))} as fit takes it; got shape "
                f"{y.shape}."
            )
        return np.hstack([X, y.reshape(n, d)])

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
        X = fast_rows(self, X, self.n_features_in_)
        _refuse_sparse(y, "y")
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

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        y : array-like of shape (N,) or (N, n_outputs), default=None
            As in :meth:`score`: with ``y`` the criterion of the joint model of
            ``[X, y]``, without it that of the density of ``X``.

        Returns
        -------
        float
        """
        log_l = self.score_samples(X, y)
        n = len(log_l)
        return -2.0 * log_l.mean() * n + self._n_parameters() * np.log(n)

    def aic(self, X, y=None) -> float:
        """Akaike information criterion ``-2 log L + 2 p`` (lower is better).

        Parameters
        ----------
        X : array-like of shape (N, n_features)
        y : array-like of shape (N,) or (N, n_outputs), default=None
            As in :meth:`bic`.

        Returns
        -------
        float
        """
        log_l = self.score_samples(X, y)
        return -2.0 * log_l.mean() * len(log_l) + 2.0 * self._n_parameters()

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
        d = self.means_.shape[1]
        # The samples, the labels, and one component's rows being transformed.
        check_memory(
            8 * n_samples * (2 * d + 1),
            f"sample(n_samples={n_samples}) of {d} columns",
            "Draw fewer samples per call.",
        )
        rng = check_random_state(self.random_state)
        counts = rng.multinomial(n_samples, self.weights_)
        labels = np.repeat(np.arange(self.n_components), counts)
        chol = _gauss.cholesky(self.covariances_)
        Z = rng.standard_normal((n_samples, d))
        stops = np.cumsum(counts)
        for k in range(self.n_components):
            rows = slice(stops[k] - counts[k], stops[k])
            Z[rows] = Z[rows] @ chol[k].T + self.means_[k]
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
        X = fast_rows(self, X, self.n_features_in_)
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
        """Names of the :meth:`transform` columns: means, then covariances.

        Parameters
        ----------
        input_features : ignored
            Present for scikit-learn's API; the names come from the outputs seen
            in ``fit`` (their DataFrame column names, else ``y0``, ``y1``, ...).

        Returns
        -------
        ndarray of str objects of shape (n_outputs + n_outputs ** 2,)
        """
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
