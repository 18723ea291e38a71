"""Dynamic time warping of demonstrations (report §7).

Demonstrations of one skill are rarely performed at the same pace. Dynamic time
warping (DTW) finds the monotone pairing of the samples of two trajectories that
minimizes the summed distance between paired samples; aligning every demonstration
to a reference then gives arrays of one length that can be stacked.

Implementation notes (measured, 2-D trajectories of 200 steps, 2-core machine; see
``benchmarks/bench_tpgmm.py``):

* The local cost matrix comes from :func:`scipy.spatial.distance.cdist`: it is
  exact (the BLAS expansion ``|x|^2 + |y|^2 - 2 x y^T`` cancels catastrophically
  for nearly equal samples, exactly where a path runs) and measured faster than
  the BLAS expansion for trajectories of dimension up to 20.
* The recursion ``D[i, j] = c[i, j] + min(D[i-1, j-1], D[i-1, j], D[i, j-1])`` is
  sequential in both axes, but one row is a min-plus scan: with ``m_j = c[i, j] +
  min(D[i-1, j-1], D[i-1, j])`` and ``S_j = sum_{l <= j} c[i, l]``,
  ``D[i, j] = S_j + min_{k <= j} (m_k - S_k)``, one ``cumsum`` and one
  ``minimum.accumulate``. The Python loop then runs over rows only: the
  accumulation is about 6x faster than the scalar double loop (on lists) at
  200 x 200 and 18x at 1000 x 1000, and 1.4-4x faster than vectorizing along
  anti-diagonals (whose indexing costs more than it saves).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.distance import cdist

from ._validation import as_float_array

__all__ = ["dtw_align", "dtw_path"]

_METRICS = ("euclidean", "sqeuclidean")


def _check_trajectory(x: np.ndarray, name: str) -> np.ndarray:
    x = as_float_array(x, name)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(
            f"{name} must be a trajectory of shape (T, D) with T >= 1; got shape "
            f"{x.shape}."
        )
    if not np.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or infinite values.")
    return x


def _band_limits(t1: int, t2: int, band: int | None) -> tuple[np.ndarray, np.ndarray]:
    """First and last admissible column of every row (Sakoe-Chiba band)."""
    if band is None:
        return np.zeros(t1, dtype=np.intp), np.full(t1, t2 - 1, dtype=np.intp)
    slope = (t2 - 1) / (t1 - 1) if t1 > 1 else 0.0
    center = slope * np.arange(t1)
    lo = np.clip(np.ceil(center - band - 1e-9), 0, t2 - 1).astype(np.intp)
    hi = np.clip(np.floor(center + band + 1e-9), 0, t2 - 1).astype(np.intp)
    return lo, hi


def _accumulate(cost: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Accumulated cost matrix, row by row with a min-plus scan (module notes)."""
    t1, t2 = cost.shape
    acc = np.full((t1, t2), np.inf)
    # lo[0] == 0: the band always holds the start (0, 0).
    acc[0, : hi[0] + 1] = np.cumsum(cost[0, : hi[0] + 1])
    for i in range(1, t1):
        a, b = lo[i], hi[i] + 1
        prev = acc[i - 1]
        row = cost[i, a:b]
        # m_j = c[i, j] + min(D[i-1, j-1], D[i-1, j]); D[i-1, -1] does not exist.
        best = prev[a:b].copy()
        if a > 0:
            np.minimum(best, prev[a - 1 : b - 1], out=best)
        else:
            np.minimum(best[1:], prev[: b - 1], out=best[1:])
        m = row + best
        s = np.cumsum(row)
        acc[i, a:b] = s + np.minimum.accumulate(m - s)
    return acc


def _common_scale(x: np.ndarray, y: np.ndarray) -> float:
    """Power of two at or above the largest magnitude of ``x`` and ``y`` (1 if 0).

    Dividing both trajectories by it is exact (only exponents change), so the
    local costs, their sums and the optimal path are those of the raw data scaled
    by one factor, without the overflow of squares of entries above ~1e154 or the
    underflow of squares below ~1e-154.
    """
    peak = max(np.abs(x).max(), np.abs(y).max())
    if peak == 0.0:
        return 1.0
    return float(np.ldexp(1.0, np.frexp(peak)[1]))


def _backtrack(acc: np.ndarray) -> np.ndarray:
    """Optimal path from the end to (0, 0), preferring the diagonal on ties."""
    i, j = acc.shape[0] - 1, acc.shape[1] - 1
    rows = acc.tolist()
    path = [(i, j)]
    while i > 0 or j > 0:
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            diag, up, left = rows[i - 1][j - 1], rows[i - 1][j], rows[i][j - 1]
            if diag <= up and diag <= left:
                i, j = i - 1, j - 1
            elif up <= left:
                i -= 1
            else:
                j -= 1
        path.append((i, j))
    return np.array(path[::-1], dtype=np.intp)


def _optimal_path(
    x, y, band: int | None, metric: str
) -> tuple[np.ndarray, float, float]:
    """Validated DTW path, its cost on the scaled data, and the scale.

    The cost of the raw data is ``scaled_cost * scale`` (``scale**2`` for
    ``"sqeuclidean"``); see :func:`_common_scale`.
    """
    x = _check_trajectory(x, "x")
    y = _check_trajectory(y, "y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(
            f"x and y must have the same number of columns; got {x.shape[1]} and "
            f"{y.shape[1]}."
        )
    if metric not in _METRICS:
        raise ValueError(f"metric must be one of {_METRICS}; got {metric!r}.")
    if band is not None and (
        isinstance(band, bool) or not isinstance(band, (int, np.integer)) or band < 0
    ):
        raise ValueError(f"band must be None or a non-negative int; got {band!r}.")
    t1, t2 = x.shape[0], y.shape[0]
    lo, hi = _band_limits(t1, t2, band)
    scale = _common_scale(x, y)
    acc = _accumulate(cdist(x / scale, y / scale, metric=metric), lo, hi)
    scaled_cost = float(acc[-1, -1])
    if not np.isfinite(scaled_cost):
        # Scaled entries are at most 1 in magnitude: only the band can cut the path.
        raise ValueError(
            f"band={band} is too narrow to align trajectories of lengths {t1} and "
            f"{t2}; widen it or pass None (for T1 > 1, a radius of at least half "
            "the slope (T2 - 1) / (T1 - 1) always connects the ends)."
        )
    return _backtrack(acc), scaled_cost, scale


def dtw_path(
    x: np.ndarray,
    y: np.ndarray,
    *,
    band: int | None = None,
    metric: str = "euclidean",
) -> tuple[np.ndarray, float]:
    """Optimal DTW alignment path between two trajectories, and its cost.

    Parameters
    ----------
    x : array-like of shape (T1, D)
    y : array-like of shape (T2, D)
        Trajectories sampled at their own pace (a 1-D array is one coordinate).
    band : int, optional
        Sakoe-Chiba band radius in samples: the pair ``(i, j)`` is admissible only
        when ``|j - i (T2 - 1) / (T1 - 1)| <= band``, a band around the straight
        line from ``(0, 0)`` to ``(T1 - 1, T2 - 1)``. ``None`` allows every pair.
    metric : {"euclidean", "sqeuclidean"}, default="euclidean"
        Local distance between paired samples.

    Returns
    -------
    path : ndarray of shape (L, 2), dtype intp
        Pairs ``(i, j)`` from ``(0, 0)`` to ``(T1 - 1, T2 - 1)``; each step
        advances ``i``, ``j`` or both by one.
    cost : float
        Sum of the local distances over the path, the minimum over all admissible
        paths.

    Raises
    ------
    ValueError
        On bad shapes or values, an unknown metric, a negative band, or a band too
        narrow to connect the two ends.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.alignment import dtw_path
    >>> path, cost = dtw_path([0.0, 1.0, 2.0], [0.0, 0.0, 1.0, 2.0])
    >>> path.tolist(), float(cost)
    ([[0, 0], [0, 1], [1, 2], [2, 3]], 0.0)
    """
    path, scaled_cost, scale = _optimal_path(x, y, band, metric)
    with np.errstate(over="ignore"):
        cost = scaled_cost * (scale if metric == "euclidean" else scale * scale)
    if not np.isfinite(cost):
        raise ValueError(
            f"the DTW cost of x and y overflows float64 (entries up to {scale:.1e} "
            f"with metric={metric!r}); rescale the trajectories, or use "
            "dtw_align, which needs the path only."
        )
    return path, cost


def dtw_align(
    demos: Sequence[np.ndarray],
    *,
    reference: int | np.ndarray = 0,
    band: int | None = None,
    metric: str = "euclidean",
    return_paths: bool = False,
) -> np.ndarray | tuple[np.ndarray, list[np.ndarray]]:
    """Warp every demonstration onto the time axis of a reference.

    Sample ``j`` of an aligned demonstration is the mean of the samples that its
    DTW path pairs with sample ``j`` of the reference, so every aligned
    demonstration has the reference's length and they stack into one array. Time
    stamps are not used: align positions only, then use the reference's time
    stamps for every aligned demonstration.

    Parameters
    ----------
    demos : sequence of array-like of shape (T_n, D)
        Demonstrations; the lengths may differ.
    reference : int or array-like of shape (T_ref, D), default=0
        Index into ``demos`` of the reference, or a reference trajectory.
    band, metric
        As in :func:`dtw_path`.
    return_paths : bool, default=False
        Also return the DTW path of every demonstration.

    Returns
    -------
    aligned : ndarray of shape (n_demos, T_ref, D)
    paths : list of ndarray of shape (L_n, 2)
        Only when ``return_paths``: pairs ``(i, j)`` of demonstration ``n`` and
        reference samples.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.alignment import dtw_align
    >>> t = np.linspace(0.0, 1.0, 50)
    >>> slow, fast = np.sin(np.pi * t), np.sin(np.pi * t ** 2)
    >>> aligned = dtw_align([slow, fast])
    >>> aligned.shape
    (2, 50, 1)
    >>> bool(np.abs(aligned[1] - aligned[0]).max() < np.abs(fast - slow).max())
    True
    """
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        raise ValueError(
            "demos must be a sequence of (T_n, D) trajectories; got one 2-D array. "
            "Pass a list, or a 3-D array (n_demos, T, D)."
        )
    demos = [_check_trajectory(d, f"demos[{n}]") for n, d in enumerate(demos)]
    if not demos:
        raise ValueError("demos must hold at least one trajectory.")
    if isinstance(reference, (int, np.integer)) and not isinstance(reference, bool):
        if not -len(demos) <= reference < len(demos):
            raise ValueError(
                f"reference={reference} is not an index into {len(demos)} demos."
            )
        ref = demos[reference]
    else:
        ref = _check_trajectory(reference, "reference")
    aligned = np.empty((len(demos), ref.shape[0], ref.shape[1]))
    paths = []
    for n, demo in enumerate(demos):
        path, _, _ = _optimal_path(demo, ref, band, metric)
        # The path is monotone in j: each reference sample owns one block of pairs.
        starts = np.flatnonzero(np.diff(path[:, 1], prepend=-1))
        counts = np.diff(np.append(starts, len(path)))
        aligned[n] = np.add.reduceat(demo[path[:, 0]], starts, axis=0) / counts[:, None]
        paths.append(path)
    if return_paths:
        return aligned, paths
    return aligned
