"""Tests of skpbd.frames: building, inverting and projecting homogeneous frames."""

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from skpbd.frames import (
    affine_parts,
    check_frames,
    from_affine,
    from_rotation,
    invert,
    project,
    relative_inverse,
    rotation_2d,
    unproject,
)


def _random_affine(rng, shape, d):
    """Well-conditioned non-orthogonal matrices: rotation-free random + shift."""
    a = rng.normal(size=shape + (d, d)) + 2.0 * np.eye(d)
    b = rng.normal(size=shape + (d,))
    return a, b


@pytest.mark.parametrize("d", [1, 2, 3])
def test_from_affine_layout(d):
    rng = np.random.default_rng(0)
    a, b = _random_affine(rng, (4, 2), d)
    frames = from_affine(a, b)
    assert frames.shape == (4, 2, d + 1, d + 1)
    np.testing.assert_array_equal(frames[..., :d, :d], a)
    np.testing.assert_array_equal(frames[..., :d, d], b)
    np.testing.assert_array_equal(frames[..., d, :d], 0.0)
    np.testing.assert_array_equal(frames[..., d, d], 1.0)
    a2, b2 = affine_parts(frames)
    np.testing.assert_array_equal(a2, a)
    np.testing.assert_array_equal(b2, b)


def test_from_affine_broadcasts_leading_axes():
    rng = np.random.default_rng(1)
    a, _ = _random_affine(rng, (3,), 2)
    b = rng.normal(size=(5, 3, 2))
    frames = from_affine(a, b)
    assert frames.shape == (5, 3, 3, 3)
    np.testing.assert_array_equal(frames[4, 2, :2, :2], a[2])


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("d", [2, 3])
def test_project_matches_pointwise_solve(shared, d):
    """Y[n, p] = A^{-1}(y_n - b), checked one point at a time with a dense solve."""
    rng = np.random.default_rng(2)
    n, p = 7, 3
    a, b = _random_affine(rng, (p,) if shared else (n, p), d)
    frames = from_affine(a, b)
    y = rng.normal(size=(n, d)) * 3
    local = project(y, frames)
    assert local.shape == (n, p, d)
    for i in range(n):
        for j in range(p):
            aj = a[j] if shared else a[i, j]
            bj = b[j] if shared else b[i, j]
            expected = np.linalg.solve(aj, y[i] - bj)
            # Backward-stable solves agree to ~eps * cond(A) * |x|, whatever the
            # BLAS kernel: the tolerance scales with both.
            tol = 50 * np.finfo(float).eps * np.linalg.cond(aj)
            np.testing.assert_allclose(
                local[i, j], expected, rtol=0, atol=tol * np.abs(expected).max()
            )


@pytest.mark.parametrize("shared", [False, True])
def test_round_trip_non_orthogonal(shared):
    rng = np.random.default_rng(3)
    n, p, d = 50, 2, 2
    # Shear and anisotropic scale, explicitly non-orthogonal.
    base = np.array([[[2.0, 0.9], [0.0, 0.5]], [[0.3, -1.2], [0.8, 0.7]]])
    gram = base[0].T @ base[0]
    assert abs(gram[0, 1]) > 0.1  # columns not orthogonal
    a = base if shared else base * rng.uniform(0.5, 2.0, size=(n, p, 1, 1))
    b = rng.normal(size=(p, d) if shared else (n, p, d))
    frames = from_affine(a, b)
    y = rng.normal(size=(n, d)) * 5
    back = unproject(project(y, frames), frames)
    expected = np.broadcast_to(y[:, None], back.shape)
    np.testing.assert_allclose(back, expected, rtol=0, atol=1e-12)
    local = rng.normal(size=(n, p, d))
    glob = unproject(local, frames)
    for j in range(p):
        np.testing.assert_allclose(
            project(glob[:, j], frames)[:, j], local[:, j], atol=1e-12
        )


def test_local_coordinates_of_origin_and_basis():
    """A frame's origin is 0 in the frame, b + A e_k is e_k (definition, Fig. 7)."""
    a = np.array([[1.5, 0.4], [-0.2, 0.6]])
    b = np.array([3.0, -1.0])
    frames = from_affine(a[None], b[None])
    pts = np.stack([b, b + a[:, 0], b + a[:, 1]])
    np.testing.assert_allclose(
        project(pts, frames)[:, 0], [[0, 0], [1, 0], [0, 1]], atol=1e-14
    )


def test_invert_composes_to_identity():
    rng = np.random.default_rng(4)
    frames = from_affine(*_random_affine(rng, (6, 2), 3))
    inv = invert(frames)
    np.testing.assert_allclose(
        frames @ inv, np.broadcast_to(np.eye(4), inv.shape), atol=1e-12
    )
    np.testing.assert_allclose(
        inv @ frames, np.broadcast_to(np.eye(4), inv.shape), atol=1e-12
    )
    # The global origin seen from a frame is the translation of the inverse.
    np.testing.assert_allclose(
        project(np.zeros((6, 3)), frames), inv[..., :3, 3], atol=1e-12
    )


def test_rotation_2d_and_from_rotation():
    angle = np.array([0.0, np.pi / 2, 1.0])
    r = rotation_2d(angle)
    np.testing.assert_allclose(r[1], [[0, -1], [1, 0]], atol=1e-15)
    np.testing.assert_allclose(r[2], [[np.cos(1), -np.sin(1)], [np.sin(1), np.cos(1)]])
    t = np.array([[1.0, 2.0], [0.0, 0.0], [-1.0, 3.0]])
    frames = from_rotation(angle, t)
    np.testing.assert_allclose(frames, from_affine(r, t))
    # Scalar angle broadcasts against several origins.
    assert from_rotation(0.3, t).shape == (3, 3, 3)


def test_from_rotation_matrix_3d():
    rot = Rotation.from_euler("xyz", [[0.1, 0.2, 0.3], [1.0, -0.5, 2.0]]).as_matrix()
    t = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 1.0]])
    frames = from_rotation(rot, t)
    y = np.array([[0.5, -0.2, 0.1], [2.0, 1.0, 0.0]])
    # For a rotation A^{-1} = A^T.
    expected = np.einsum("pji,npj->npi", rot, y[:, None, :] - t)
    np.testing.assert_allclose(project(y, frames), expected, atol=1e-13)


def test_from_rotation_refuses_non_rotation():
    with pytest.raises(ValueError, match="rotation matrices"):
        from_rotation(np.diag([1.0, 2.0]), np.zeros(2))
    with pytest.raises(ValueError, match="rotation matrices"):
        from_rotation(np.diag([1.0, -1.0]), np.zeros(2))  # a reflection
    with pytest.raises(ValueError, match="2-D only"):
        from_rotation(np.array(0.3), np.zeros(3))


def _good_frames(n=5, p=3):
    rng = np.random.default_rng(5)
    return from_affine(*_random_affine(rng, (n, p), 2))


def test_singular_frame_names_sample_and_frame():
    frames = _good_frames()
    frames[3, 1, :2, :2] = [[1.0, 2.0], [2.0, 4.0]]
    with pytest.raises(ValueError, match=r"sample 3, frame 1 .*singular"):
        check_frames(frames)
    with pytest.raises(ValueError, match=r"sample 3, frame 1"):
        project(np.zeros((5, 2)), frames)


def test_nearly_singular_frame_is_refused():
    frames = _good_frames()
    frames[2, 0, :2, :2] = [[1.0, 1.0], [1.0, 1.0 + 2.3e-16]]
    with pytest.raises(ValueError, match=r"sample 2, frame 0 .*singular"):
        check_frames(frames)


def test_zero_matrix_shared_frame_names_frame():
    frames = _good_frames()[0]
    frames[2, :2, :2] = 0.0
    with pytest.raises(ValueError, match=r"frame 2 \(shared by all samples\)"):
        check_frames(frames)


def test_non_finite_frame_names_sample_and_frame():
    frames = _good_frames()
    frames[4, 2, 0, 2] = np.nan
    with pytest.raises(ValueError, match=r"sample 4, frame 2 contains NaN"):
        check_frames(frames)
    frames[4, 2, 0, 2] = np.inf
    with pytest.raises(ValueError, match=r"sample 4, frame 2 contains NaN"):
        check_frames(frames)


def test_bad_last_row_is_refused():
    frames = _good_frames()
    frames[1, 0, 2, 0] = 0.5
    with pytest.raises(ValueError, match=r"last row of sample 1, frame 0"):
        check_frames(frames)


@pytest.mark.parametrize("shape", [(3, 3), (2, 3, 4), (1, 2, 3, 3, 3), (2, 1, 1)])
def test_bad_shapes(shape):
    with pytest.raises(ValueError, match="frames"):
        check_frames(np.ones(shape))


def test_counts_must_match():
    frames = _good_frames(n=5, p=3)
    with pytest.raises(ValueError, match="frames for 5 samples but 4"):
        project(np.zeros((4, 2)), frames)
    with pytest.raises(ValueError, match="D=2, but the data have D=3"):
        project(np.zeros((5, 3)), frames)
    with pytest.raises(ValueError, match="3 frames .* but 2 were expected"):
        unproject(np.zeros((5, 2, 2)), frames)
    with pytest.raises(ValueError, match="y must have shape"):
        project(np.zeros(5), frames)
    with pytest.raises(ValueError, match="y contains NaN"):
        project(np.full((5, 2), np.nan), frames)


def test_from_affine_errors():
    with pytest.raises(ValueError, match="a must have shape"):
        from_affine(np.ones((2, 3)), np.ones(2))
    with pytest.raises(ValueError, match="b must have shape"):
        from_affine(np.eye(2), np.ones(3))
    with pytest.raises(ValueError, match="do not broadcast"):
        from_affine(np.broadcast_to(np.eye(2), (3, 2, 2)), np.ones((4, 2)))
    with pytest.raises(ValueError, match="finite"):
        from_affine(np.eye(2), [np.nan, 0.0])
    with pytest.raises(ValueError, match=r"a: the matrix A of frame 1 .*singular"):
        from_affine(np.stack([np.eye(2), np.zeros((2, 2))]), np.zeros((2, 2)))


# The checks run a cheap whole-stack test first and decide frame by frame only
# when it fails; every outcome must be the same as the frame-by-frame decision.
def test_large_translations_pass_the_frame_by_frame_test():
    """||b|| ~ 1e9 makes the whole-stack bound fail; the frames are still fine."""
    frames = _good_frames()
    frames[2, 1, :2, 2] = [3e9, -1e9]
    inv = invert(frames)
    # H H^{-1} - I is dominated by the rounding of b + A (-A^{-1} b): ~eps |b| cond(A).
    scale = np.abs(frames).max() * np.linalg.cond(frames[..., :2, :2]).max()
    np.testing.assert_allclose(
        frames @ inv,
        np.broadcast_to(np.eye(3), frames.shape),
        atol=50 * np.finfo(float).eps * scale,
    )
    np.testing.assert_allclose(inv[2, 1, :2, :2], np.linalg.inv(frames[2, 1, :2, :2]))


def test_negative_zero_in_the_last_row_is_accepted():
    frames = _good_frames()
    frames[0, 0, 2, 1] = -0.0
    np.testing.assert_array_equal(check_frames(frames), frames)
    np.testing.assert_allclose(
        project(np.ones((5, 2)), frames), project(np.ones((5, 2)), _good_frames())
    )


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_translation_only(value):
    """A bad b alone (A fine) is found and named, not reported as singular."""
    frames = _good_frames()
    frames[1, 2, 1, 2] = value
    with pytest.raises(ValueError, match=r"sample 1, frame 2 contains NaN"):
        check_frames(frames)


def test_overflowing_inverse_is_refused():
    """Tiny A (1e-200): the inverse overflows; refused as singular, not NaN."""
    frames = _good_frames(n=2, p=1)
    frames[1, 0, :2, :2] = 1e-200 * np.eye(2)
    with pytest.raises(ValueError, match=r"sample 1, frame 0 .*singular"):
        check_frames(frames)


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: from_affine(np.eye(2) * (1 + 1j), [0.0, 0.0]), "a"),
        (lambda: from_affine(np.eye(2), [0.0, 1j]), "b"),
        (lambda: from_rotation(np.array([0.5, 1j]), np.zeros((2, 2))), "rotation"),
        (lambda: from_rotation(0.3, np.array([1.0, 2j])), "translation"),
        (lambda: project(np.ones((2, 2)) * 1j, np.eye(3)[None]), "y"),
        (lambda: project(np.ones((2, 2)), np.eye(3)[None] * (1 + 1j)), "frames"),
        (lambda: unproject(np.ones((2, 1, 2)) * 1j, np.eye(3)[None]), "y_local"),
        (lambda: invert(np.eye(3)[None] * (1 + 0j) + 1j), "frames"),
        (lambda: check_frames(np.eye(3)[None].astype(complex)), "frames"),
    ],
)
def test_complex_input_is_refused(call, name):
    """Complex frames and points were cast to float with a ComplexWarning only."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=f"{name} must be real"):
            call()


# relative_inverse: the frames seen from the origin of the first, inverted.
@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("d", [1, 2, 3])
def test_relative_inverse_is_the_inverse_of_the_moved_frames(shared, d):
    """The maps are the top rows of numpy's inverse of the frames moved by minus
    the first origin (built by hand), and the origin is b_1."""
    rng = np.random.default_rng(7)
    a, b = _random_affine(rng, (3,) if shared else (4, 3), d)
    frames = from_affine(a, b)
    origin, maps = relative_inverse(frames)
    np.testing.assert_array_equal(origin, b[..., 0, :])
    moved = frames.copy()
    moved[..., :d, d] -= b[..., :1, :]
    want = np.linalg.inv(moved)[..., :d, :]
    assert maps.shape == frames.shape[:-2] + (d, d + 1)
    np.testing.assert_allclose(maps, want, rtol=1e-13, atol=1e-14)
    # Local coordinates of a global point, from the maps: A^{-1} (y - o) + c.
    y = rng.normal(size=(4, d))
    rel = y[:, None, :] - origin[..., None, :]  # (4, 1, D): y - o, every frame
    local = np.einsum("...ij,...j->...i", maps[..., :d], rel) + maps[..., d]
    np.testing.assert_allclose(local, project(y, frames), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("shift", [1e6, 1e12, 1e200, -3e300])
def test_relative_inverse_does_not_see_a_common_translation(shift):
    """Frames moved together by s (with offsets exact in floating point) give
    the same maps: the differences o - b_j are taken before anything is
    multiplied, also where the whole-stack bound fails (|b| beyond 1e150)."""
    frames = _good_frames()
    moved = frames.copy()
    moved[..., :2, 2] += np.array([shift, -0.5 * shift])
    base = moved.copy()
    base[..., :2, 2] -= np.array([shift, -0.5 * shift])  # fl(b + s) - s, exact
    origin, maps = relative_inverse(moved)
    origin0, maps0 = relative_inverse(base)
    np.testing.assert_array_equal(origin, moved[:, 0, :2, 2])
    np.testing.assert_array_equal(origin0, base[:, 0, :2, 2])
    np.testing.assert_allclose(maps, maps0, rtol=1e-14, atol=1e-14)


def test_relative_inverse_refuses_what_check_frames_refuses():
    """Every refusal of check_frames, with its message naming the frame."""
    bad = []
    for index, value in (
        ((3, 1, slice(0, 2), slice(0, 2)), [[1.0, 2.0], [2.0, 4.0]]),
        ((4, 2, 0, 0), np.nan),
        ((1, 2, 1, 2), np.inf),
        ((1, 0, 2, 1), 0.5),
        ((0, 0, slice(0, 2), 2), np.inf),
    ):
        frames = _good_frames()
        frames[index] = value
        bad.append(frames)
    for frames in bad:
        with pytest.raises(ValueError) as want:
            check_frames(frames)
        with pytest.raises(ValueError, match=re.escape(str(want.value))):
            relative_inverse(frames)
    with pytest.raises(ValueError, match="frames for 5 samples but 4"):
        relative_inverse(_good_frames(), n_samples=4)
    with pytest.raises(ValueError, match="frames must be real"):
        relative_inverse(_good_frames().astype(complex))
