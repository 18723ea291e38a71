"""EM on data that lives in blocks of a Dask array: one machine's cores or a cluster.

:func:`fit` fits an unfitted :class:`~skpbd.GMM`, :class:`~skpbd.MFA`,
:class:`~skpbd.WrappedGMM` or :class:`~skpbd.TPGMM` on chunked
``dask.array`` inputs without gathering them: every EM iteration computes each
block's sufficient statistics and log-likelihood where the block lives (the
E-step of report eq. 2.0.5 and the weighted moments of eq. 2.0.6-2.0.8), sends
back only those (O(K D^2) numbers per block), sums them on the client and runs
the model's M-step there. The M-step is the one :meth:`fit` and
:meth:`partial_fit` use (``skpbd.mixture._stats``), so from the same start the
parameters equal those of the in-memory fit to round-off.

The initialization runs the estimator's own (``init_params``: k-means, the
``'time'`` split, ...) on a random sample of at most ``init_size`` rows drawn from
the blocks. Dask is an optional dependency (``pip install "skpbd[dask]"``): the
computation runs on whatever scheduler is active, the threaded one by default or
a ``dask.distributed.Client``'s cluster.
"""

from __future__ import annotations

import copy
import uuid
from functools import reduce

import numpy as np
from sklearn.base import clone
from sklearn.utils import check_random_state

from ._validation import check_int
from .mixture._em import BaseMixture

__all__ = ["fit"]


def _import_dask():
    try:
        import dask
        import dask.array as da
    except ImportError as exc:  # pragma: no cover - the test extra has dask
        raise ImportError(
            'skpbd.distributed needs Dask: pip install "skpbd[dask]".'
        ) from exc
    return dask, da


def _as_dask_arrays(X, y, da):
    """``X`` (N, F) and ``y`` as Dask arrays chunked by rows only, ``y`` aligned."""
    X = da.asarray(X)
    if X.ndim != 2:
        raise ValueError(f"X must be a 2-D array (N, n_features); got {X.ndim} dims.")
    if any(np.isnan(c) for c in X.chunks[0]):
        raise ValueError(
            "X has blocks of unknown length; call X.compute_chunk_sizes() first."
        )
    X = X.rechunk({1: -1})
    if y is None:
        return X, None
    y = da.asarray(y)
    if y.shape[0] != X.shape[0]:
        raise ValueError(
            f"y has {y.shape[0]} rows but X has {X.shape[0]}; pass one row of y per "
            "row of X."
        )
    y = y.rechunk((X.chunks[0],) + tuple((n,) for n in y.shape[1:]))
    return X, y


def _block_statistics(model: BaseMixture, X_block, y_block):
    """E-step on one block: its statistics, summed log-likelihood and size."""
    Z = model._fitted_rows(np.asarray(X_block), y_block)
    data = model._em_data(Z)
    log_norm, resp = model._e_step(data)
    return model._stats_from_resp(data, resp), float(log_norm.sum()), Z.shape[0]


def _sample_rows(X, y, size: int, random_state):
    """A sorted random sample of at most ``size`` rows of ``X`` and ``y``, computed."""
    n = X.shape[0]
    if n <= size:
        rows = slice(None)
    else:
        rng = check_random_state(random_state)
        rows = np.sort(rng.choice(n, size=size, replace=False))
    X_s = np.asarray(X[rows].compute())
    y_s = None if y is None else np.asarray(y[rows].compute())
    return X_s, y_s


def fit(estimator: BaseMixture, X, y=None, *, init_size: int = 10_000):
    """Fit a mixture by EM over the blocks of Dask arrays.

    Parameters
    ----------
    estimator : GMM, MFA, WrappedGMM or TPGMM
        Its parameters are used (``n_components``, ``max_iter``, ``tol``,
        ``n_init``, ``init_params``, ``random_state``, ...); it is cloned, not
        changed.
    X : dask array or array-like of shape (N, n_features)
        Chunked along the rows (column chunks are merged).
    y : dask array or array-like of shape (N, ...), default=None
        Outputs (for TPGMM the local views (N, P, D)), chunked like ``X`` along
        the rows (rechunked if not).
    init_size : int, default=10_000
        Rows sampled uniformly from the blocks (with ``estimator.random_state``)
        on which the initialization runs.

    Returns
    -------
    fitted : BaseMixture
        A fitted clone of ``estimator``, with the attributes an in-memory
        :meth:`fit` sets (``converged_``, ``n_iter_``, ``lower_bound_``,
        ``lower_bounds_``, ...).

    Examples
    --------
    >>> import dask.array as da
    >>> import numpy as np
    >>> from skpbd import GMM
    >>> from skpbd.distributed import fit
    >>> rng = np.random.default_rng(0)
    >>> X = np.concatenate([rng.normal(-3, 1, (500, 2)), rng.normal(3, 1, (500, 2))])
    >>> blocks = da.from_array(X, chunks=(250, 2))
    >>> gmm = fit(GMM(n_components=2, random_state=0), blocks)
    >>> np.sort(gmm.means_[:, 0]).round(0)
    array([-3.,  3.])
    """
    dask, da = _import_dask()
    if not isinstance(estimator, BaseMixture):
        raise TypeError(
            "estimator must be an skpbd mixture (GMM, MFA, WrappedGMM or TPGMM); got "
            f"{type(estimator).__name__}."
        )
    init_size = check_int(init_size, "init_size", low=1)
    model = clone(estimator)
    X, y = _as_dask_arrays(X, y, da)
    X_blocks = X.to_delayed().ravel()
    y_blocks = [None] * len(X_blocks) if y is None else list(y.to_delayed().ravel())
    X_init, y_init = _sample_rows(X, y, init_size, estimator.random_state)

    def em_step() -> float:
        # The current parameters travel once per iteration as one graph key. Dask
        # runs the blocks in parallel: each block's E-step runs on one thread.
        current = copy.copy(model)
        if hasattr(current, "n_jobs"):
            current.n_jobs = 1
        frozen = dask.delayed(current, name=f"skpbd-{uuid.uuid4().hex}")
        parts = [
            dask.delayed(_block_statistics, pure=False)(frozen, xb, yb)
            for xb, yb in zip(X_blocks, y_blocks, strict=True)
        ]
        results = dask.compute(*parts)
        stats = reduce(model._add_stats, [r[0] for r in results])
        total = sum(r[1] for r in results)
        count = sum(r[2] for r in results)
        model._m_step_from_stats(stats)
        return total / count

    return model._fit(X_init, y_init, em_step=em_step)
