"""Matplotlib helpers: covariance ellipses, GMR flow tubes, stiffness, frames.

matplotlib is an optional dependency (``pip install "skpbd[plot]"``); it is
imported inside the drawing functions only, so ``import skpbd.plotting`` works
without it. The geometry (:func:`ellipse_points`) is plain numpy.

Every drawing function takes an optional ``ax`` (default: the current axes of
``matplotlib.pyplot``) and returns the artists it added, so a caller can restyle
them or build a legend. All ellipses come from one primitive: for a symmetric
positive semi-definite 2x2 block ``S = V diag(lambda) V^T`` (``numpy.linalg.eigh``)
the drawn curve is ``{c + V diag(r) u : ||u|| = 1}`` with half-axis lengths ``r``.
For a covariance, ``r = n_std * sqrt(lambda)``, i.e. the level set
``(x - c)^T S^{-1} (x - c) = n_std^2``; for a stiffness, ``r = scale * lambda``
(see :func:`plot_stiffness`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.collections import PolyCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Ellipse, PathPatch

__all__ = [
    "ellipse_points",
    "plot_ellipses",
    "plot_flow_tube",
    "plot_flow_tube_2d",
    "plot_frames",
    "plot_gaussians",
    "plot_mixture",
    "plot_stiffness",
    "plot_stiffness_key",
]

_INSTALL_HINT = 'skpbd.plotting needs matplotlib: pip install "skpbd[plot]"'
# Relative tolerance on asymmetry and on negative eigenvalues of the drawn blocks.
_PSD_RTOL = 1e-8


def _import_matplotlib() -> Any:
    """Return ``matplotlib`` or raise an ImportError saying how to install it."""
    try:
        import matplotlib
        import matplotlib.colors  # noqa: F401  (sub-modules used through `mpl.`)
        import matplotlib.patches  # noqa: F401
        import matplotlib.path  # noqa: F401
        import matplotlib.text  # noqa: F401
    except ImportError as exc:
        raise ImportError(_INSTALL_HINT) from exc
    return matplotlib


def _get_ax(ax: Axes | None) -> Axes:
    _import_matplotlib()
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    return plt.gca()


# --------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------


def _as_finite(value: ArrayLike, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite values (no NaN or inf).")
    return arr


def _check_n_std(n_std: float, name: str = "n_std") -> float:
    if not np.isscalar(n_std) or not np.isfinite(n_std) or n_std <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {n_std!r}.")
    return float(n_std)


def _check_dims(dims: Sequence[int], n_features: int) -> np.ndarray:
    idx = np.asarray(dims)
    if idx.shape != (2,) or not np.issubdtype(idx.dtype, np.integer):
        raise ValueError(f"dims must be two integer feature indices, got {dims!r}.")
    if np.any(idx < -n_features) or np.any(idx >= n_features):
        raise ValueError(
            f"dims={tuple(dims)!r} is out of range for {n_features} features."
        )
    idx = idx % n_features
    if idx[0] == idx[1]:
        raise ValueError(f"dims must name two different features, got {dims!r}.")
    return idx


def _check_dim(dim: int, n_features: int) -> int:
    if not isinstance(dim, (int, np.integer)) or not -n_features <= dim < n_features:
        raise ValueError(
            f"dim must be an integer index below {n_features} (the number of output "
            f"dimensions), got {dim!r}."
        )
    return int(dim) % n_features


def _check_points_matrices(
    centers: ArrayLike, matrices: ArrayLike, c_name: str, m_name: str
) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``(K, D)`` centers and ``(K, D, D)`` matrices (one of each allowed)."""
    c = _as_finite(centers, c_name)
    m = _as_finite(matrices, m_name)
    if c.ndim == 1 and m.ndim == 2:
        c, m = c[None], m[None]
    if c.ndim != 2 or m.ndim != 3:
        raise ValueError(
            f"{c_name} must have shape (K, D) and {m_name} shape (K, D, D); got "
            f"{c.shape} and {m.shape}."
        )
    k, d = c.shape
    if m.shape != (k, d, d):
        raise ValueError(
            f"{m_name} must have shape {(k, d, d)} to match {c_name} {c.shape}, got "
            f"{m.shape}."
        )
    return c, m


def _principal_axes(blocks: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decompose symmetric PSD ``(..., 2, 2)`` blocks.

    Returns eigenvalues ``(..., 2)`` (ascending, tiny negative round-off clipped to
    0) and eigenvectors ``(..., 2, 2)`` as columns, made a proper rotation
    (det = +1) so every ellipse is traced counter-clockwise.
    """
    scale = np.max(np.abs(blocks), axis=(-2, -1), keepdims=True)
    tol = _PSD_RTOL * np.maximum(scale, np.finfo(float).tiny)
    if np.any(np.abs(blocks - np.swapaxes(blocks, -1, -2)) > tol):
        raise ValueError(f"{name} must be symmetric.")
    eigval, eigvec = np.linalg.eigh(blocks)
    if np.any(eigval < -tol[..., 0]):
        raise ValueError(f"{name} must be positive semi-definite.")
    eigvec[..., :, 1] *= np.sign(np.linalg.det(eigvec))[..., None]
    return np.clip(eigval, 0.0, None), eigvec


def _block(mat: np.ndarray, idx: np.ndarray) -> np.ndarray:
    return mat[..., idx[:, None], idx[None, :]]


# --------------------------------------------------------------------------
# geometry (numpy only)
# --------------------------------------------------------------------------


def ellipse_points(
    centers: ArrayLike, matrices: ArrayLike, n_std: float = 1.0, n_points: int = 64
) -> np.ndarray:
    """Points on the ``n_std`` level ellipses of 2-D Gaussians.

    The points ``x`` satisfy ``(x - c)^T S^{-1} (x - c) = n_std^2``; the ellipse's
    half-axes are ``n_std * sqrt(eigvals(S))`` along the eigenvectors of ``S``.
    The curve starts on the minor axis and runs counter-clockwise; the last point
    repeats the first.

    Parameters
    ----------
    centers : array-like of shape (K, 2) or (2,)
    matrices : array-like of shape (K, 2, 2) or (2, 2)
        Symmetric positive semi-definite matrices (a singular one gives a
        segment).
    n_std : float, default=1.0
        Number of standard deviations (Mahalanobis radius).
    n_points : int, default=64
        Points per ellipse, the closing point included.

    Returns
    -------
    ndarray of shape (K, n_points, 2), or (n_points, 2) for a single ellipse.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.plotting import ellipse_points
    >>> pts = ellipse_points([0.0, 0.0], np.diag([4.0, 1.0]), n_std=1.0)
    >>> pts.shape
    (64, 2)
    >>> bool(np.allclose((pts[:, 0] / 2) ** 2 + pts[:, 1] ** 2, 1.0))  # half-axes 2, 1
    True
    """
    c, m = _check_points_matrices(centers, matrices, "centers", "matrices")
    single = np.ndim(centers) == 1
    if c.shape[1] != 2:
        raise ValueError(f"centers must be 2-D points, got shape {c.shape}.")
    n_std = _check_n_std(n_std)
    if not isinstance(n_points, (int, np.integer)) or n_points < 3:
        raise ValueError(f"n_points must be an integer >= 3, got {n_points!r}.")
    eigval, eigvec = _principal_axes(m, "matrices")
    pts = _ellipse_points(c, n_std * np.sqrt(eigval), eigvec, int(n_points))
    return pts[0] if single else pts


def _ellipse_points(
    centers: np.ndarray, radii: np.ndarray, axes: np.ndarray, n_points: int
) -> np.ndarray:
    """``c + V diag(r) [cos t, sin t]`` for ``t`` in ``[0, 2 pi]``: (K, n_points, 2)."""
    theta = np.linspace(0.0, 2.0 * np.pi, n_points)
    circle = np.stack([np.cos(theta), np.sin(theta)], axis=-1)  # (n_points, 2)
    # (K, n, 2) = (n, 2) * (K, 1, 2) @ (K, 2, 2)^T
    return centers[:, None, :] + (circle * radii[:, None, :]) @ np.swapaxes(
        axes, -1, -2
    )


# --------------------------------------------------------------------------
# drawing
# --------------------------------------------------------------------------


def _colors(color: Any, n: int, name: str = "color") -> list[Any]:
    """One color for each of ``n`` artists from a single color or a sequence."""
    mpl = _import_matplotlib()
    if color is None:
        color = "C0"
    if mpl.colors.is_color_like(color):
        return [color] * n
    colors = list(color)
    if len(colors) != n or not all(mpl.colors.is_color_like(c) for c in colors):
        raise ValueError(
            f"{name} must be one matplotlib color or a sequence of {n} colors."
        )
    return colors


def _draw_ellipses(
    ax: Axes,
    centers: np.ndarray,
    radii: np.ndarray,
    axes: np.ndarray,
    color: Any,
    fill_alpha: float,
    kwargs: dict[str, Any],
) -> list[Ellipse]:
    """Add one ``Ellipse`` patch per center; the shared primitive."""
    mpl = _import_matplotlib()
    colors = _colors(color, len(centers))
    angles = np.degrees(np.arctan2(axes[:, 1, 0], axes[:, 0, 0]))
    label = kwargs.pop("label", None)
    patches = []
    for i, (c, r, angle, col) in enumerate(
        zip(centers, radii, angles, colors, strict=True)
    ):
        style = {
            "facecolor": mpl.colors.to_rgba(col, fill_alpha),
            "edgecolor": col,
            "linewidth": 1.0,
            "label": label if i == 0 else "_nolegend_",
            **kwargs,
        }
        patch = mpl.patches.Ellipse(
            xy=(c[0], c[1]), width=2.0 * r[0], height=2.0 * r[1], angle=angle, **style
        )
        ax.add_patch(patch)
        patches.append(patch)
    ax.autoscale_view()
    return patches


def plot_ellipses(
    centers: ArrayLike,
    matrices: ArrayLike,
    n_std: float = 1.0,
    *,
    ax: Axes | None = None,
    color: Any = None,
    fill_alpha: float = 0.25,
    **kwargs: Any,
) -> list[Ellipse]:
    """Draw the ``n_std`` level ellipses of 2x2 SPD matrices at given centers.

    The primitive behind every ellipse in this module: use it for covariances,
    precision or stiffness matrices alike. Each ellipse is ``{x : (x - c)^T S^{-1}
    (x - c) = n_std^2}``, with half-axes ``n_std * sqrt(eigvals(S))``.

    Parameters
    ----------
    centers : array-like of shape (K, 2) or (2,)
    matrices : array-like of shape (K, 2, 2) or (2, 2)
        Symmetric positive semi-definite matrices.
    n_std : float, default=1.0
    ax : matplotlib Axes, optional
        Defaults to ``matplotlib.pyplot.gca()``.
    color : matplotlib color or sequence of K colors, default="C0"
        Edge color; the face is the same color with alpha ``fill_alpha``.
    fill_alpha : float, default=0.25
    **kwargs
        Passed to every ``matplotlib.patches.Ellipse`` (override the defaults);
        ``label`` goes to the first ellipse only, so a legend shows it once.

    Returns
    -------
    list of matplotlib.patches.Ellipse
        ``width`` and ``height`` are the full axis lengths, ``angle`` (degrees)
        that of the first (minor) axis.

    Examples
    --------
    >>> import numpy as np
    >>> import matplotlib.pyplot as plt
    >>> from skpbd.plotting import plot_ellipses
    >>> fig, ax = plt.subplots()
    >>> centers = [[0.0, 0.0], [3.0, 1.0]]
    >>> patches = plot_ellipses(centers, [np.eye(2), np.diag([4.0, 1.0])], 2.0, ax=ax)
    >>> # full axes 2 n_std sqrt(eigenvalues)
    >>> len(patches), float(patches[1].width), float(patches[1].height)
    (2, 4.0, 8.0)
    >>> plt.close(fig)
    """
    c, m = _check_points_matrices(centers, matrices, "centers", "matrices")
    if c.shape[1] != 2:
        raise ValueError(
            f"centers must be 2-D points, got shape {c.shape}; select two "
            "dimensions first (plot_gaussians does it with dims=)."
        )
    n_std = _check_n_std(n_std)
    eigval, eigvec = _principal_axes(m, "matrices")
    ax = _get_ax(ax)
    return _draw_ellipses(
        ax, c, n_std * np.sqrt(eigval), eigvec, color, fill_alpha, kwargs
    )


def plot_gaussians(
    means: ArrayLike,
    covariances: ArrayLike,
    dims: Sequence[int] = (0, 1),
    n_std: float = 1.0,
    *,
    ax: Axes | None = None,
    color: Any = None,
    fill_alpha: float = 0.25,
    center_marker: str | None = ".",
    **kwargs: Any,
) -> list[Ellipse]:
    """Draw the covariance ellipses of a mixture on two of its dimensions.

    Parameters
    ----------
    means : array-like of shape (K, D) or (D,)
    covariances : array-like of shape (K, D, D) or (D, D)
        Full covariance matrices; the ``dims`` block of each is drawn (the
        marginal of the Gaussian on those two dimensions).
    dims : pair of int, default=(0, 1)
        Feature indices drawn on the x and y axes.
    n_std : float, default=1.0
        Mahalanobis radius of the ellipses.
    ax : matplotlib Axes, optional
        Defaults to ``matplotlib.pyplot.gca()``.
    color : matplotlib color or sequence of K colors, default="C0"
    fill_alpha : float, default=0.25
    center_marker : str or None, default="."
        Marker drawn at the means (a ``Line2D`` added to ``ax``); None for none.
    **kwargs
        Passed to every ``matplotlib.patches.Ellipse``.

    Returns
    -------
    list of matplotlib.patches.Ellipse

    Examples
    --------
    >>> import numpy as np
    >>> import matplotlib.pyplot as plt
    >>> from skpbd.plotting import plot_gaussians
    >>> means = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    >>> covs = np.stack([np.eye(3), np.diag([1.0, 4.0, 9.0])])
    >>> fig, ax = plt.subplots()
    >>> patches = plot_gaussians(means, covs, dims=(1, 2), ax=ax)  # columns 1 and 2
    >>> len(patches)
    2
    >>> plt.close(fig)
    """
    mu, cov = _check_points_matrices(means, covariances, "means", "covariances")
    idx = _check_dims(dims, mu.shape[1])
    n_std = _check_n_std(n_std)
    mu2, cov2 = mu[:, idx], _block(cov, idx)
    eigval, eigvec = _principal_axes(cov2, f"covariances[:, dims, dims] (dims={dims})")
    ax = _get_ax(ax)
    patches = _draw_ellipses(
        ax, mu2, n_std * np.sqrt(eigval), eigvec, color, fill_alpha, kwargs
    )
    if center_marker is not None:
        ax.scatter(
            mu2[:, 0],
            mu2[:, 1],
            c=[p.get_edgecolor() for p in patches],
            marker=center_marker,
            zorder=patches[0].get_zorder() + 0.1,
        )
    return patches


def _full_covariances(estimator: Any, n_components: int, n_features: int) -> np.ndarray:
    """``covariances_`` as (K, D, D), also from scikit-learn's compact storages."""
    cov = np.asarray(estimator.covariances_, dtype=float)
    if cov.ndim == 3:
        return cov
    kind = getattr(estimator, "covariance_type", "full")
    if kind == "tied" and cov.shape == (n_features, n_features):
        return np.broadcast_to(cov, (n_components, n_features, n_features))
    if kind == "diag" and cov.shape == (n_components, n_features):
        return cov[:, :, None] * np.eye(n_features)
    if kind == "spherical" and cov.shape == (n_components,):
        return cov[:, None, None] * np.eye(n_features)
    raise ValueError(
        f"estimator.covariances_ of shape {cov.shape} (covariance_type={kind!r}) "
        f"cannot be read as {n_components} covariances of {n_features} features."
    )


def plot_mixture(
    estimator: Any,
    dims: Sequence[int] = (0, 1),
    n_std: float = 1.0,
    *,
    ax: Axes | None = None,
    **kwargs: Any,
) -> list[Ellipse]:
    """Draw the components of a fitted mixture on two of its dimensions.

    Parameters
    ----------
    estimator : fitted estimator
        Anything with ``means_`` (K, D) and ``covariances_``: every skpbd mixture
        (full ``(K, D, D)`` matrices), or a ``sklearn.mixture.GaussianMixture`` of
        any ``covariance_type``. Dimensions index the joint ``[X, y]`` columns.
    dims, n_std, ax, **kwargs
        As in :func:`plot_gaussians`.

    Returns
    -------
    list of matplotlib.patches.Ellipse

    Raises
    ------
    sklearn.exceptions.NotFittedError
        If ``estimator`` has no ``means_`` or ``covariances_``.

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> from skpbd import GMM
    >>> from skpbd.datasets import make_demonstrations
    >>> from skpbd.plotting import plot_mixture
    >>> t, y, _ = make_demonstrations(n_demos=3, n_steps=50, random_state=0)
    >>> gmm = GMM(4, init_params="time", random_state=0).fit(t[:, None], y)
    >>> fig, ax = plt.subplots()
    >>> len(plot_mixture(gmm, dims=(0, 1), ax=ax))  # (t, x1) of the 4 components
    4
    >>> plt.close(fig)
    """
    from sklearn.utils.validation import check_is_fitted

    check_is_fitted(estimator, ["means_", "covariances_"])
    means = np.asarray(estimator.means_, dtype=float)
    if means.ndim != 2:
        raise ValueError(f"estimator.means_ must have shape (K, D), got {means.shape}.")
    cov = _full_covariances(estimator, *means.shape)
    return plot_gaussians(means, cov, dims, n_std, ax=ax, **kwargs)


def _check_tube(
    mean: ArrayLike, cov: ArrayLike, n_rows: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """``mean`` (N, D) / ``cov`` (N, D, D); (N,) / (N,) as one output."""
    mu = _as_finite(mean, "mean")
    sigma = _as_finite(cov, "cov")
    if mu.ndim == 1 and sigma.ndim == 1:
        mu, sigma = mu[:, None], sigma[:, None, None]
    mu, sigma = _check_points_matrices(mu, sigma, "mean", "cov")
    if n_rows is not None and mu.shape[0] != n_rows:
        raise ValueError(
            f"mean has {mu.shape[0]} rows but t has {n_rows}; they must match."
        )
    return mu, sigma


def plot_flow_tube(
    t: ArrayLike,
    mean: ArrayLike,
    cov: ArrayLike,
    dim: int = 0,
    n_std: float = 1.0,
    *,
    ax: Axes | None = None,
    color: Any = None,
    fill_alpha: float = 0.3,
    label: str | None = None,
    **line_kwargs: Any,
) -> tuple[Line2D, PolyCollection]:
    """Draw a GMR flow tube along a 1-D input: mean and ``mean +- n_std * std``.

    Parameters
    ----------
    t : array-like of shape (N,)
        The input (e.g. time) at which GMR was queried; sorted before drawing.
    mean : array-like of shape (N, D) or (N,)
        Predicted means, as returned by ``predict(X, return_cov=True)``.
    cov : array-like of shape (N, D, D) or (N,)
        Predicted covariances (or variances, with a 1-D ``mean``).
    dim : int, default=0
        Output dimension drawn.
    n_std : float, default=1.0
        Half-width of the band in standard deviations ``sqrt(cov[:, dim, dim])``.
    ax : matplotlib Axes, optional
        Defaults to ``matplotlib.pyplot.gca()``.
    color : matplotlib color, optional
        Default: the next color of the axes' cycle (that of the mean line).
    fill_alpha : float, default=0.3
        Opacity of the band.
    label : str, optional
        Legend label of the mean line.
    **line_kwargs
        Passed to ``ax.plot`` for the mean line.

    Returns
    -------
    line : matplotlib.lines.Line2D
        The mean.
    band : matplotlib.collections.PolyCollection
        The filled band between ``mean - n_std * std`` and ``mean + n_std * std``.

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> from skpbd import GMM
    >>> from skpbd.datasets import make_demonstrations
    >>> from skpbd.plotting import plot_flow_tube
    >>> t, y, _ = make_demonstrations(n_demos=3, n_steps=50, random_state=0)
    >>> gmm = GMM(4, init_params="time", random_state=0).fit(t[:, None], y)
    >>> mean, cov = gmm.predict(t[:50, None], return_cov=True)
    >>> fig, ax = plt.subplots()
    >>> artists = plot_flow_tube(t[:50], mean, cov, dim=0, n_std=2.0, ax=ax)
    >>> plt.close(fig)
    """
    tt = _as_finite(t, "t")
    if tt.ndim != 1:
        raise ValueError(f"t must be 1-D (one input dimension), got shape {tt.shape}.")
    mu, sigma = _check_tube(mean, cov, tt.shape[0])
    j = _check_dim(dim, mu.shape[1])
    n_std = _check_n_std(n_std)
    var = sigma[:, j, j]
    if np.any(var < 0):
        raise ValueError(f"cov[:, {j}, {j}] (variances) must be non-negative.")
    order = np.argsort(tt, kind="stable")
    tt, centre, half = tt[order], mu[order, j], n_std * np.sqrt(var[order])
    ax = _get_ax(ax)
    if color is not None:
        line_kwargs["color"] = color
    (line,) = ax.plot(tt, centre, label=label, **line_kwargs)
    band = ax.fill_between(
        tt,
        centre - half,
        centre + half,
        facecolor=line.get_color(),
        alpha=fill_alpha,
        edgecolor="none",
        label="_nolegend_",
    )
    return line, band


def plot_flow_tube_2d(
    mean: ArrayLike,
    cov: ArrayLike,
    dims: Sequence[int] = (0, 1),
    n_std: float = 1.0,
    *,
    ax: Axes | None = None,
    color: Any = None,
    fill_alpha: float = 0.3,
    n_points: int = 48,
    label: str | None = None,
    **line_kwargs: Any,
) -> tuple[Line2D, PathPatch]:
    """Draw a GMR flow tube in output space: the union of ellipses along the path.

    The tube is one ``PathPatch`` made of every ``n_std`` ellipse, all traced
    counter-clockwise: matplotlib fills with the non-zero winding rule, so the
    union is painted once at uniform opacity, whatever the overlap (report Fig. 2).

    Parameters
    ----------
    mean : array-like of shape (N, D)
        Predicted means along the path (e.g. GMR over a time grid), D >= 2.
    cov : array-like of shape (N, D, D)
        Predicted covariances; the ``dims`` block is drawn.
    dims : pair of int, default=(0, 1)
        Output dimensions on the x and y axes.
    n_std : float, default=1.0
    ax : matplotlib Axes, optional
        Defaults to ``matplotlib.pyplot.gca()``.
    color : matplotlib color, optional
        Default: the next color of the axes' cycle (that of the mean line).
    fill_alpha : float, default=0.3
    n_points : int, default=48
        Points per ellipse.
    label : str, optional
        Legend label of the mean line.
    **line_kwargs
        Passed to ``ax.plot`` for the mean path.

    Returns
    -------
    line : matplotlib.lines.Line2D
        The mean path.
    tube : matplotlib.patches.PathPatch
        The union of the ellipses; ``tube.get_path().vertices`` holds N blocks of
        ``n_points`` points on the ellipses (plus each block's closing vertex).

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> from skpbd import GMM
    >>> from skpbd.datasets import make_demonstrations
    >>> from skpbd.plotting import plot_flow_tube_2d
    >>> t, y, _ = make_demonstrations(n_demos=3, n_steps=50, random_state=0)
    >>> gmm = GMM(4, init_params="time", random_state=0).fit(t[:, None], y)
    >>> mean, cov = gmm.predict(t[:50, None], return_cov=True)
    >>> fig, ax = plt.subplots()
    >>> line, tube = plot_flow_tube_2d(mean, cov, n_std=2.0, ax=ax)
    >>> plt.close(fig)
    """
    mu, sigma = _check_tube(mean, cov, None)
    idx = _check_dims(dims, mu.shape[1])
    n_std = _check_n_std(n_std)
    if not isinstance(n_points, (int, np.integer)) or n_points < 3:
        raise ValueError(f"n_points must be an integer >= 3, got {n_points!r}.")
    mu2 = mu[:, idx]
    eigval, eigvec = _principal_axes(_block(sigma, idx), "cov[:, dims, dims]")
    ring = _ellipse_points(mu2, n_std * np.sqrt(eigval), eigvec, int(n_points) + 1)
    mpl = _import_matplotlib()
    path_cls = mpl.path.Path
    codes = np.full(ring.shape[:2], path_cls.LINETO, dtype=path_cls.code_type)
    codes[:, 0], codes[:, -1] = path_cls.MOVETO, path_cls.CLOSEPOLY
    ax = _get_ax(ax)
    if color is not None:
        line_kwargs["color"] = color
    (line,) = ax.plot(mu2[:, 0], mu2[:, 1], label=label, **line_kwargs)
    tube = mpl.patches.PathPatch(
        path_cls(ring.reshape(-1, 2), codes.ravel()),
        facecolor=line.get_color(),
        alpha=fill_alpha,
        edgecolor="none",
        label="_nolegend_",
    )
    ax.add_patch(tube)
    ax.autoscale_view()
    return line, tube


def plot_stiffness(
    centers: ArrayLike,
    stiffness: ArrayLike,
    dims: Sequence[int] = (0, 1),
    scale: float = 1.0,
    *,
    ax: Axes | None = None,
    color: Any = None,
    fill_alpha: float = 0.0,
    **kwargs: Any,
) -> list[Ellipse]:
    """Draw stiffness ellipses: the force answering a unit displacement.

    For the planar stiffness ``K2 = K[dims, dims]`` the ellipse is ``{c + scale *
    K2 u : ||u|| = 1}`` (the image of the unit circle), with half-axes
    ``scale * eigvals(K2)`` along the eigenvectors: long where the controller is
    stiff. ``scale`` converts force per unit displacement into plot length units.
    To draw ``sqrt`` axes instead (the covariance convention), call
    :func:`plot_ellipses` with ``K2``.

    Parameters
    ----------
    centers : array-like of shape (N, D) or (D,)
        Where to draw (e.g. the reference positions).
    stiffness : array-like of shape (N, D, D) or (D, D)
        Symmetric positive semi-definite stiffness matrices.
    dims : pair of int, default=(0, 1)
    scale : float, default=1.0
    ax : matplotlib Axes, optional
        Defaults to ``matplotlib.pyplot.gca()``.
    color : matplotlib color or sequence of N colors, default="C0"
    fill_alpha : float, default=0.0
    **kwargs
        Passed to every ``matplotlib.patches.Ellipse``.

    Returns
    -------
    list of matplotlib.patches.Ellipse

    Examples
    --------
    >>> import numpy as np
    >>> import matplotlib.pyplot as plt
    >>> from skpbd.plotting import plot_stiffness
    >>> fig, ax = plt.subplots()
    >>> (ellipse,) = plot_stiffness([0.0, 0.0], np.diag([10.0, 2.0]), scale=0.1, ax=ax)
    >>> sorted([float(ellipse.width), float(ellipse.height)])  # 2 scale eigvals
    [0.4, 2.0]
    >>> plt.close(fig)
    """
    c, k = _check_points_matrices(centers, stiffness, "centers", "stiffness")
    idx = _check_dims(dims, c.shape[1])
    scale = _check_n_std(scale, "scale")
    eigval, eigvec = _principal_axes(_block(k, idx), "stiffness[:, dims, dims]")
    ax = _get_ax(ax)
    return _draw_ellipses(
        ax, c[:, idx], scale * eigval, eigvec, color, fill_alpha, kwargs
    )


def plot_stiffness_key(
    stiffness: float,
    scale: float,
    *,
    ax: Axes | None = None,
    loc: str = "lower right",
    color: Any = None,
    unit: str = "1/s$^2$",
    sqrt: bool = False,
) -> Any:
    """Draw the scale of :func:`plot_stiffness`: the circle of one stiffness value.

    An isotropic stiffness ``k I`` drawn by :func:`plot_stiffness` with the same
    ``scale`` is a circle of radius ``scale * k``. The key draws that circle in
    data units, anchored in a corner of the axes with its value written next to
    it, so the ellipses of a figure can be read as numbers. With ``sqrt=True``
    the radius is ``scale * sqrt(k)``, the convention of
    ``plot_ellipses(centers, scale**2 * K)`` (half-axes ``scale * sqrt(eig)``),
    which keeps stiffnesses that span orders of magnitude readable.

    Parameters
    ----------
    stiffness : float
        ``k > 0``, the stiffness of the reference circle (e.g. a round number
        near the stiffest ellipse drawn).
    scale : float
        The ``scale`` given to :func:`plot_stiffness`.
    ax : matplotlib Axes, optional
        Defaults to ``matplotlib.pyplot.gca()``.
    loc : str, default="lower right"
        Corner of the axes, as for a legend.
    color : matplotlib color, default="C0"
    unit : str, default="1/s$^2$"
        Unit written after the value (a stiffness per unit mass, acceleration
        per displacement, for the double integrator of report eq. 5.1.1).
    sqrt : bool, default=False
        Radius ``scale * sqrt(stiffness)`` instead of ``scale * stiffness``.

    Returns
    -------
    mpl_toolkits.axes_grid1.anchored_artists.AnchoredAuxTransformBox
        The key; its circle is ``key.drawing_area.get_children()[0]``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt
    >>> import numpy as np
    >>> from skpbd.plotting import plot_stiffness, plot_stiffness_key
    >>> fig, ax = plt.subplots()
    >>> _ = plot_stiffness([[0.0, 0.0]], [np.diag([400.0, 100.0])], scale=1e-3, ax=ax)
    >>> key = plot_stiffness_key(400.0, scale=1e-3, ax=ax)
    >>> key.drawing_area.get_children()[0].width  # 2 * 1e-3 * 400
    0.8
    >>> plt.close(fig)
    """
    stiffness = _check_n_std(stiffness, "stiffness")
    scale = _check_n_std(scale, "scale")
    mpl = _import_matplotlib()
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredAuxTransformBox

    ax = _get_ax(ax)
    color = "C0" if color is None else color
    radius = scale * (np.sqrt(stiffness) if sqrt else stiffness)
    key = AnchoredAuxTransformBox(ax.transData, loc=loc, frameon=True, pad=0.4)
    key.drawing_area.add_artist(
        mpl.patches.Ellipse(
            (0.0, 0.0), 2.0 * radius, 2.0 * radius, fill=False, color=color, lw=1.0
        )
    )
    key.drawing_area.add_artist(
        mpl.text.Text(
            1.3 * radius, 0.0, f"{stiffness:g} {unit}", va="center", fontsize=8
        )
    )
    ax.add_artist(key)
    return key


def plot_frames(
    frames: ArrayLike,
    *,
    ax: Axes | None = None,
    scale: float = 0.3,
    color: Any = "k",
    marker: str = "o",
    label: str | None = None,
    **kwargs: Any,
) -> list[Line2D]:
    """Draw coordinate systems ``(A, b)`` (report Fig. 7) as their basis vectors.

    Each frame ``H = [[A, b], [0, 1]]`` is drawn as its origin ``b`` (``marker``)
    and the two columns of ``A`` scaled by ``scale``: the first axis solid, the
    second dotted, so rotation, scaling and shear of ``A`` are visible.

    Parameters
    ----------
    frames : array-like of shape (..., 3, 3)
        Planar homogeneous frames (any number of leading axes).
    ax : matplotlib Axes, optional
        Defaults to ``matplotlib.pyplot.gca()``.
    scale : float, default=0.3
        Length of a unit basis vector in the plot.
    color : matplotlib color, default="k"
    marker : str, default="o"
        Marker of the origin ``b``.
    label : str, optional
        Legend label, given to the first origin marker only.
    **kwargs
        Passed to every line (e.g. ``lw``, ``alpha``).

    Returns
    -------
    list of matplotlib.lines.Line2D
        Per frame: the origin marker, the first and the second axis.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt
    >>> from skpbd.frames import from_affine
    >>> from skpbd.plotting import plot_frames
    >>> fig, ax = plt.subplots()
    >>> frame = from_affine([[1.0, 0.5], [0.0, 1.0]], [2.0, 1.0])
    >>> origin, first, second = plot_frames(frame, ax=ax, scale=1.0)
    >>> first.get_xydata().tolist()  # b to b + A[:, 0]
    [[2.0, 1.0], [3.0, 1.0]]
    >>> plt.close(fig)
    """
    h = _as_finite(frames, "frames")
    if h.ndim < 2 or h.shape[-2:] != (3, 3):
        raise ValueError(
            f"frames must have shape (..., 3, 3) (planar homogeneous frames); got "
            f"shape {h.shape}."
        )
    scale = _check_n_std(scale, "scale")
    ax = _get_ax(ax)
    style = {"color": color, "lw": 1.5, **kwargs}
    lines = []
    for i, frame in enumerate(h.reshape(-1, 3, 3)):
        origin = frame[:2, 2]
        name = label if i == 0 and label is not None else "_nolegend_"
        lines += ax.plot(*origin, marker, ms=4, label=name, **style)
        for k, dash in ((0, "-"), (1, ":")):
            tip = origin + scale * frame[:2, k]
            lines += ax.plot(*np.c_[origin, tip], dash, label="_nolegend_", **style)
    return lines
