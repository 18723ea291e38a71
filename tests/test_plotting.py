"""Tests of skpbd.plotting against analytic ellipse geometry and exact bands."""

import subprocess
import sys

import matplotlib
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.testing import assert_allclose, assert_array_equal
from sklearn.base import BaseEstimator
from sklearn.exceptions import NotFittedError
from sklearn.mixture import GaussianMixture

from skpbd import plotting

matplotlib.use("Agg")


def _axes():
    fig = Figure(figsize=(4, 3), dpi=60)
    FigureCanvasAgg(fig)
    return fig.subplots()


def _rotation(phi):
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def _known_covariance(a, b, phi):
    """Covariance with standard deviations a (along angle phi) and b (across)."""
    r = _rotation(phi)
    return r @ np.diag([a**2, b**2]) @ r.T


def _mahalanobis_sq(points, center, cov):
    diff = points - center
    return np.einsum(
        "...i,...i->...", diff, np.linalg.solve(cov, diff[..., None])[..., 0]
    )


def _patch_outline(patch, n=257):
    """Points of an Ellipse patch: its transform applied to the unit circle."""
    theta = np.linspace(0.0, 2.0 * np.pi, n)
    circle = np.c_[np.cos(theta), np.sin(theta)]
    return patch.get_patch_transform().transform(circle)


# ---------------------------------------------------------------- geometry


@pytest.mark.parametrize("n_std", [1.0, 2.0, 3.5])
@pytest.mark.parametrize(
    "a, b, phi", [(3.0, 0.5, 0.3), (1.0, 1.0, 0.0), (2.0, 1e-3, -1.2), (4e3, 2e3, 2.0)]
)
def test_ellipse_patch_is_the_mahalanobis_level_set(a, b, phi, n_std):
    center = np.array([1.5, -2.0])
    cov = _known_covariance(a, b, phi)
    (patch,) = plotting.plot_ellipses(center, cov, n_std, ax=_axes())
    # Full axis lengths = 2 n_std sqrt(eigvals) = 2 n_std (b, a), minor first.
    assert_allclose(
        sorted([patch.width, patch.height]),
        [2 * n_std * min(a, b), 2 * n_std * max(a, b)],
        rtol=1e-12,
        atol=1e-12 * 2 * n_std * max(a, b),  # eigh is accurate to eps * ||S||
    )
    pts = _patch_outline(patch)
    # The outline is computed from an eigendecomposition: each point is accurate
    # to ~eps * ||S||, so its squared Mahalanobis distance to ~eps * cond(S).
    rtol = 100 * np.finfo(float).eps * np.linalg.cond(cov)
    assert_allclose(_mahalanobis_sq(pts, center, cov), n_std**2, rtol=rtol)
    # The major half-axis points along phi (up to sign) when a > b.
    if a > b:
        tip = patch.get_patch_transform().transform([[0.0, 1.0]])[0] - center
        direction = np.array([np.cos(phi), np.sin(phi)])
        assert_allclose(abs(tip @ direction), n_std * a, rtol=1e-12)
        assert_allclose(
            tip @ np.array([-direction[1], direction[0]]), 0.0, atol=1e-9 * a
        )


def test_ellipse_points_batched_against_analytic_oracles():
    rng = np.random.default_rng(0)
    k, n, n_std = 6, 40, 2.0
    a = rng.uniform(0.5, 3.0, k)
    b = rng.uniform(0.1, 0.5, k)
    phi = rng.uniform(-np.pi, np.pi, k)
    cov = np.stack([_known_covariance(*p) for p in zip(a, b, phi, strict=True)])
    centers = rng.normal(size=(k, 2))
    pts = plotting.ellipse_points(centers, cov, n_std=n_std, n_points=n + 1)
    assert pts.shape == (k, n + 1, 2)
    assert_allclose(
        _mahalanobis_sq(pts, centers[:, None], cov[:, None]), n_std**2, rtol=1e-10
    )
    assert_allclose(pts[:, 0], pts[:, -1], atol=1e-12)
    # Shoelace area of the inscribed n-gon (equal parameter steps, counter-clockwise):
    # (n / 2) sin(2 pi / n) * r_major * r_minor, with r = n_std * (a, b).
    x, y = pts[..., 0], pts[..., 1]
    area = 0.5 * np.sum(x[:, :-1] * y[:, 1:] - x[:, 1:] * y[:, :-1], axis=1)
    assert_allclose(
        area, 0.5 * n * np.sin(2 * np.pi / n) * n_std**2 * a * b, rtol=1e-12
    )
    # One ellipse in, one ellipse out.
    single = plotting.ellipse_points(centers[0], cov[0], n_std=n_std, n_points=n + 1)
    assert_allclose(single, pts[0], rtol=0, atol=0)


def test_singular_covariance_gives_a_finite_segment():
    cov = np.array([[4.0, 0.0], [0.0, 0.0]])
    pts = plotting.ellipse_points([0.0, 0.0], cov, n_std=1.0, n_points=9)
    assert np.all(np.isfinite(pts))
    assert_allclose(pts[:, 1], 0.0, atol=1e-15)
    assert_allclose(np.abs(pts[:, 0]).max(), 2.0, rtol=1e-12)
    (patch,) = plotting.plot_ellipses([0.0, 0.0], cov, ax=_axes())
    assert sorted([patch.width, patch.height]) == [0.0, 4.0]


# ----------------------------------------------------------------- mixtures


def test_plot_gaussians_draws_the_marginal_block_on_any_dims():
    rng = np.random.default_rng(1)
    k, d, n_std = 4, 3, 1.5
    root = rng.normal(size=(k, d, d))
    cov = root @ np.swapaxes(root, 1, 2) + 0.1 * np.eye(d)
    means = rng.normal(size=(k, d))
    ax = _axes()
    patches = plotting.plot_gaussians(means, cov, dims=(2, 0), n_std=n_std, ax=ax)
    assert len(patches) == k
    for i, patch in enumerate(patches):
        block = cov[i][np.ix_([2, 0], [2, 0])]
        center = means[i, [2, 0]]
        assert_allclose(patch.center, center, rtol=0, atol=0)
        assert_allclose(
            _mahalanobis_sq(_patch_outline(patch), center, block), n_std**2, rtol=1e-10
        )
    # Negative indices name the same features.
    again = plotting.plot_gaussians(means, cov, dims=(-1, 0), n_std=n_std, ax=_axes())
    for p, q in zip(patches, again, strict=True):
        assert_allclose(_patch_outline(p), _patch_outline(q), rtol=1e-14)
    # The centre markers sit on the means.
    assert_array_equal(ax.collections[0].get_offsets(), means[:, [2, 0]])


def test_plot_gaussians_colors_and_single_legend_label():
    means, cov = np.zeros((3, 2)), np.tile(np.eye(2), (3, 1, 1))
    ax = _axes()
    patches = plotting.plot_gaussians(
        means,
        cov,
        ax=ax,
        color=["red", "green", "blue"],
        label="GMM",
        center_marker=None,
    )
    assert [matplotlib.colors.to_hex(p.get_edgecolor()) for p in patches] == [
        "#ff0000",
        "#008000",
        "#0000ff",
    ]
    assert [p.get_facecolor()[3] for p in patches] == [0.25] * 3
    handles, labels = ax.get_legend_handles_labels()
    assert labels == ["GMM"]
    assert not ax.collections  # no centre markers when asked for none
    with pytest.raises(ValueError, match="color must be one matplotlib color"):
        plotting.plot_gaussians(means, cov, ax=ax, color=["red", "green"])


class _Fitted(BaseEstimator):
    """A stand-in for any fitted mixture: only means_ and covariances_."""

    def __init__(self, means=None, covariances=None):
        self.means = means
        self.covariances = covariances

    def fit(self, X=None, y=None):
        self.means_, self.covariances_ = self.means, self.covariances
        return self


@pytest.mark.parametrize("covariance_type", ["full", "tied", "diag", "spherical"])
def test_plot_mixture_reads_every_sklearn_covariance_type(covariance_type):
    rng = np.random.default_rng(2)
    x = np.r_[rng.normal(size=(60, 3)), rng.normal(size=(60, 3)) + 4.0]
    gm = GaussianMixture(2, covariance_type=covariance_type, random_state=0).fit(x)
    full = {  # the oracle: scikit-learn's documented storage of each type
        "full": lambda c: c,
        "tied": lambda c: np.stack([c] * 2),
        "diag": lambda c: np.stack([np.diag(row) for row in c]),
        "spherical": lambda c: np.stack([v * np.eye(3) for v in c]),
    }[covariance_type](gm.covariances_)
    got = plotting.plot_mixture(gm, dims=(1, 2), n_std=2.0, ax=_axes())
    want = plotting.plot_gaussians(gm.means_, full, dims=(1, 2), n_std=2.0, ax=_axes())
    for p, q in zip(got, want, strict=True):
        assert_allclose(_patch_outline(p), _patch_outline(q), rtol=1e-13)


def test_plot_mixture_on_any_fitted_object_and_unfitted_error():
    means = np.array([[0.0, 1.0], [2.0, 3.0]])
    cov = np.stack([np.eye(2), np.diag([4.0, 0.25])])
    (p0, p1) = plotting.plot_mixture(_Fitted(means, cov).fit(), ax=_axes())
    assert sorted([p1.width, p1.height]) == [1.0, 4.0]
    with pytest.raises(NotFittedError):
        plotting.plot_mixture(GaussianMixture(2), ax=_axes())


# --------------------------------------------------------------- flow tubes


def test_flow_tube_band_is_mean_plus_minus_n_std_std_exactly():
    n, n_std = 7, 1.5
    t = np.linspace(0.0, 1.0, n)
    mean = np.c_[np.sin(t), np.cos(t)]
    std = np.arange(1, n + 1) / 8.0  # dyadic: squares and square roots are exact
    cov = np.zeros((n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = 9.0, std**2
    cov[:, 0, 1] = cov[:, 1, 0] = 0.5 * std
    ax = _axes()
    line, band = plotting.plot_flow_tube(t, mean, cov, dim=1, n_std=n_std, ax=ax)
    assert_array_equal(line.get_xdata(), t)
    assert_array_equal(line.get_ydata(), mean[:, 1])
    lower, upper = mean[:, 1] - n_std * std, mean[:, 1] + n_std * std
    verts = np.concatenate([p.vertices for p in band.get_paths()])
    for ti, lo, hi in zip(t, lower, upper, strict=True):
        ys = set(verts[verts[:, 0] == ti, 1])
        assert ys == {lo, hi}
    assert matplotlib.colors.same_color(band.get_facecolor()[0][:3], line.get_color())


def test_flow_tube_sorts_the_input_and_accepts_variances():
    t = np.array([0.5, 0.0, 1.0])
    mean = np.array([1.0, 0.0, 2.0])
    var = np.array([0.25, 1.0, 4.0])
    line, band = plotting.plot_flow_tube(t, mean, var, n_std=2.0, ax=_axes())
    assert_array_equal(line.get_xdata(), [0.0, 0.5, 1.0])
    assert_array_equal(line.get_ydata(), [0.0, 1.0, 2.0])
    verts = np.concatenate([p.vertices for p in band.get_paths()])
    assert set(verts[verts[:, 0] == 1.0, 1]) == {-2.0, 6.0}


def test_flow_tube_2d_is_a_union_of_exact_ellipses():
    n, m, n_std = 30, 24, 2.0
    s = np.linspace(0.0, np.pi, n)
    mean = np.c_[np.cos(s), np.sin(s), s]
    a, b = 0.05 + 0.1 * s, 0.03 + 0.0 * s
    cov = np.zeros((n, 3, 3))
    cov[:, :2, :2] = np.stack(
        [_known_covariance(*p) for p in zip(a, b, s, strict=True)]
    )
    cov[:, 2, 2] = 1.0
    line, tube = plotting.plot_flow_tube_2d(
        mean, cov, n_std=n_std, n_points=m, ax=_axes()
    )
    assert_array_equal(np.c_[line.get_xdata(), line.get_ydata()], mean[:, :2])
    path = tube.get_path()
    rings = path.vertices.reshape(n, m + 1, 2)
    codes = path.codes.reshape(n, m + 1)
    assert np.all(codes[:, 0] == path.MOVETO) and np.all(codes[:, -1] == path.CLOSEPOLY)
    assert_allclose(
        _mahalanobis_sq(rings[:, :-1], mean[:, None, :2], cov[:, None, :2, :2]),
        n_std**2,
        rtol=1e-10,
    )


def test_flow_tube_2d_paints_overlaps_once():
    # Two overlapping unit circles: with a uniform union the overlap has the same
    # colour as either lens, which needs both rings traced the same way round.
    ax = _axes()
    ax.figure.set_size_inches(4, 2)
    ax.set_position([0, 0, 1, 1])
    ax.set_axis_off()
    mean = np.array([[0.0, 0.0], [1.0, 0.0]])
    cov = np.stack([np.eye(2), np.eye(2)])
    line, tube = plotting.plot_flow_tube_2d(mean, cov, ax=ax, color="k", fill_alpha=0.5)
    line.set_visible(False)
    ax.set_xlim(-1.2, 2.2)
    ax.set_ylim(-1.0, 1.0)
    ax.figure.canvas.draw()
    img = np.asarray(ax.figure.canvas.buffer_rgba())
    row = img.shape[0] // 4  # away from the (hidden) mean line
    col = lambda x: int((x + 1.2) / 3.4 * img.shape[1])  # noqa: E731
    left, overlap, right = img[row, col(-0.5)], img[row, col(0.5)], img[row, col(1.5)]
    assert_array_equal(left, overlap)
    assert_array_equal(right, overlap)
    assert left[0] < 200  # painted, not the white background


# ---------------------------------------------------------------- stiffness


def test_stiffness_ellipse_is_the_image_of_the_unit_circle():
    centers = np.array([[0.0, 0.0, 5.0], [1.0, 2.0, 5.0]])
    k = np.stack([np.diag([100.0, 25.0, 1.0]), np.eye(3) * 10.0])
    k[0, :2, :2] = _known_covariance(10.0, 5.0, 0.4)  # eigenvalues 100 and 25
    scale = 0.01
    patches = plotting.plot_stiffness(centers, k, scale=scale, ax=_axes())
    assert sorted([patches[0].width, patches[0].height]) == pytest.approx([0.5, 2.0])
    for patch, c, kk in zip(patches, centers, k, strict=True):
        u = np.linalg.solve(scale * kk[:2, :2], (_patch_outline(patch) - c[:2]).T)
        assert_allclose(np.linalg.norm(u, axis=0), 1.0, rtol=1e-10)


def test_stiffness_key_circle_is_what_plot_stiffness_draws_for_k_times_identity():
    ax = _axes()
    k, scale = 350.0, 2e-3
    (patch,) = plotting.plot_stiffness([1.0, 2.0], k * np.eye(2), scale=scale, ax=ax)
    key = plotting.plot_stiffness_key(k, scale, ax=ax, loc="upper left")
    circle, text = key.drawing_area.get_children()
    # Same data-unit size as the isotropic stiffness ellipse (2 * scale * k).
    assert circle.width == pytest.approx(patch.width, rel=1e-12)
    assert circle.height == pytest.approx(2 * scale * k, rel=1e-12)
    assert text.get_text().startswith("350 ")
    assert key in ax.artists
    # sqrt=True: the convention of plot_ellipses(centers, scale**2 * K).
    (root,) = plotting.plot_ellipses([0.0, 0.0], scale**2 * k * np.eye(2), ax=ax)
    key = plotting.plot_stiffness_key(k, scale, ax=ax, sqrt=True)
    assert key.drawing_area.get_children()[0].width == pytest.approx(
        root.width, rel=1e-12
    )


def test_frames_are_drawn_as_origin_and_scaled_basis_vectors():
    ax = _axes()
    a = np.array([[[1.0, 0.5], [0.0, 2.0]], [[0.0, -1.0], [1.0, 0.0]]])
    b = np.array([[2.0, 1.0], [-1.0, 3.0]])
    frames = np.zeros((2, 3, 3))
    frames[:, :2, :2], frames[:, :2, 2], frames[:, 2, 2] = a, b, 1.0
    lines = plotting.plot_frames(frames, ax=ax, scale=0.5, label="frames")
    assert len(lines) == 6
    for n in range(2):
        origin, first, second = lines[3 * n : 3 * n + 3]
        assert_allclose(origin.get_xydata(), b[n][None], rtol=1e-15)
        assert_allclose(first.get_xydata(), [b[n], b[n] + 0.5 * a[n][:, 0]])
        assert_allclose(second.get_xydata(), [b[n], b[n] + 0.5 * a[n][:, 1]])
        assert first.get_linestyle() == "-" and second.get_linestyle() == ":"
    labels = [line.get_label() for line in lines]
    assert labels.count("frames") == 1


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "call, match",
    [
        (
            lambda ax: plotting.plot_gaussians([[np.nan, 0]], [np.eye(2)], ax=ax),
            "means",
        ),
        (
            lambda ax: plotting.plot_gaussians(np.zeros((2, 2)), [np.eye(2)], ax=ax),
            "shape",
        ),
        (
            lambda ax: plotting.plot_gaussians(
                np.zeros((1, 2)), [np.eye(2)], dims=(0, 2), ax=ax
            ),
            "dims",
        ),
        (
            lambda ax: plotting.plot_gaussians(
                np.zeros((1, 2)), [np.eye(2)], dims=(1, -1), ax=ax
            ),
            "dims",
        ),
        (
            lambda ax: plotting.plot_gaussians(
                np.zeros((1, 2)), [np.eye(2)], dims=(0,), ax=ax
            ),
            "dims",
        ),
        (
            lambda ax: plotting.plot_gaussians(
                np.zeros((1, 2)), [np.eye(2)], n_std=0, ax=ax
            ),
            "n_std",
        ),
        (
            lambda ax: plotting.plot_ellipses([0, 0], [[1, 0.5], [0, 1]], ax=ax),
            "symmetric",
        ),
        (
            lambda ax: plotting.plot_ellipses([0, 0], [[1, 2], [2, 1]], ax=ax),
            "positive semi",
        ),
        (
            lambda ax: plotting.plot_ellipses(np.zeros(3), np.eye(3), ax=ax),
            "2-D points",
        ),
        (
            lambda ax: plotting.plot_flow_tube(
                [0, 1], np.zeros((3, 1)), np.ones((3, 1, 1)), ax=ax
            ),
            "rows",
        ),
        (
            lambda ax: plotting.plot_flow_tube(
                [0, 1], np.zeros((2, 1)), np.ones((2, 1, 1)), dim=1, ax=ax
            ),
            "dim",
        ),
        (
            lambda ax: plotting.plot_flow_tube([0, 1], np.zeros(2), -np.ones(2), ax=ax),
            "non-negative",
        ),
        (
            lambda ax: plotting.plot_flow_tube(
                [[0, 1]], np.zeros(2), np.ones(2), ax=ax
            ),
            "t must be 1-D",
        ),
        (
            lambda ax: plotting.plot_flow_tube_2d(
                np.zeros((2, 2)), np.tile([[1.0, 2.0], [2.0, 1.0]], (2, 1, 1)), ax=ax
            ),
            "positive semi",
        ),
        (
            lambda ax: plotting.plot_flow_tube_2d(
                np.zeros((2, 2)), np.tile(np.eye(2), (2, 1, 1)), n_points=2, ax=ax
            ),
            "n_points",
        ),
        (
            lambda ax: plotting.plot_stiffness(
                np.zeros((1, 2)), [np.eye(2)], scale=-1.0, ax=ax
            ),
            "scale",
        ),
        (
            lambda ax: plotting.ellipse_points([0, 0], [[np.inf, 0.0], [0.0, 1.0]]),
            "finite",
        ),
        (lambda ax: plotting.plot_stiffness_key(0.0, 1.0, ax=ax), "stiffness"),
        (lambda ax: plotting.plot_stiffness_key(10.0, np.nan, ax=ax), "scale"),
        (lambda ax: plotting.plot_frames(np.eye(4), ax=ax), r"\(\.\.\., 3, 3\)"),
        (lambda ax: plotting.plot_frames(np.full((3, 3), np.nan), ax=ax), "frames"),
    ],
)
def test_bad_input_raises_value_error_naming_the_problem(call, match):
    with pytest.raises(ValueError, match=match):
        call(_axes())


# ------------------------------------------------------- matplotlib is optional


def test_importing_plotting_does_not_import_matplotlib():
    code = (
        "import sys, skpbd.plotting as p; "
        "p.ellipse_points([0, 0], [[1, 0], [0, 1]]); "
        "print('matplotlib' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"


def test_missing_matplotlib_raises_import_error_with_install_hint(monkeypatch):
    for name in [
        m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")
    ]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    means, cov = np.zeros((1, 2)), np.eye(2)[None]
    calls = [
        lambda: plotting.plot_ellipses(means, cov),
        lambda: plotting.plot_gaussians(means, cov),
        lambda: plotting.plot_mixture(_Fitted(means, cov).fit()),
        lambda: plotting.plot_flow_tube([0.0], means[:, :1], cov[:, :1, :1]),
        lambda: plotting.plot_flow_tube_2d(means, cov),
        lambda: plotting.plot_stiffness(means, cov),
        lambda: plotting.plot_stiffness_key(1.0, 1.0),
        lambda: plotting.plot_frames(np.eye(3)),
    ]
    for call in calls:
        with pytest.raises(ImportError, match=r'pip install "skpbd\[plot\]"'):
            call()
    # The geometry is numpy only and still works.
    assert plotting.ellipse_points(means, cov).shape == (1, 64, 2)


def test_default_axes_is_pyplot_current_axes():
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    try:
        (patch,) = plotting.plot_ellipses([0.0, 0.0], np.eye(2))
        assert patch.axes is ax
    finally:
        plt.close(fig)
