"""Tests of skpbd.alignment: DTW paths, costs, bands and demonstration alignment."""

import functools
import itertools
import warnings

import numpy as np
import pytest

from skpbd.alignment import dtw_align, dtw_path


def _brute_force_cost(x, y, allowed=None, metric="euclidean"):
    """Minimum path cost by exhaustive recursion over every monotone path."""
    t1, t2 = len(x), len(y)
    dist = np.sqrt(((x[:, None, :] - y[None, :, :]) ** 2).sum(-1))
    if metric == "sqeuclidean":
        dist = dist**2
    if allowed is None:
        allowed = np.ones((t1, t2), dtype=bool)

    @functools.cache
    def best(i, j):
        if not allowed[i, j]:
            return np.inf
        if i == 0 and j == 0:
            return dist[0, 0]
        prev = []
        if i > 0 and j > 0:
            prev.append(best(i - 1, j - 1))
        if i > 0:
            prev.append(best(i - 1, j))
        if j > 0:
            prev.append(best(i, j - 1))
        return dist[i, j] + min(prev)

    return best(t1 - 1, t2 - 1), dist


def _enumerate_paths(t1, t2):
    """Every monotone path from (0, 0) to (t1-1, t2-1), for tiny sizes."""

    def walk(i, j):
        if (i, j) == (t1 - 1, t2 - 1):
            yield [(i, j)]
            return
        for di, dj in ((1, 1), (1, 0), (0, 1)):
            if i + di < t1 and j + dj < t2:
                for rest in walk(i + di, j + dj):
                    yield [(i, j)] + rest

    yield from walk(0, 0)


def _assert_valid_path(path, t1, t2):
    assert path.dtype == np.intp
    assert tuple(path[0]) == (0, 0)
    assert tuple(path[-1]) == (t1 - 1, t2 - 1)
    steps = np.diff(path, axis=0)
    assert (
        (steps == [1, 1]).all(1) | (steps == [1, 0]).all(1) | (steps == [0, 1]).all(1)
    ).all()


def test_cost_equals_exhaustive_enumeration():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(4, 2)), rng.normal(size=(5, 2))
    dist = np.sqrt(((x[:, None] - y[None]) ** 2).sum(-1))
    best = min(sum(dist[i, j] for i, j in p) for p in _enumerate_paths(4, 5))
    path, cost = dtw_path(x, y)
    assert cost == pytest.approx(best, rel=1e-13)
    _assert_valid_path(path, 4, 5)
    assert dist[path[:, 0], path[:, 1]].sum() == pytest.approx(best, rel=1e-13)


@pytest.mark.parametrize("metric", ["euclidean", "sqeuclidean"])
@pytest.mark.parametrize(
    ("t1", "t2", "d"),
    [(1, 1, 1), (1, 6, 2), (7, 1, 3), (9, 13, 2), (20, 15, 3), (30, 30, 1)],
)
def test_cost_equals_recursive_dynamic_program(metric, t1, t2, d):
    rng = np.random.default_rng(t1 * 100 + t2)
    x = rng.normal(size=(t1, d)).cumsum(0)
    y = rng.normal(size=(t2, d)).cumsum(0)
    expected, dist = _brute_force_cost(x, y, metric=metric)
    path, cost = dtw_path(x, y, metric=metric)
    assert cost == pytest.approx(expected, rel=1e-12)
    _assert_valid_path(path, t1, t2)
    # The returned path achieves the returned cost.
    assert dist[path[:, 0], path[:, 1]].sum() == pytest.approx(cost, rel=1e-12)


def test_one_dimensional_input_is_one_coordinate():
    x, y = np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.0, 1.0, 2.0])
    path, cost = dtw_path(x, y)
    assert cost == 0.0
    np.testing.assert_array_equal(path, [[0, 0], [0, 1], [1, 2], [2, 3]])


def test_self_alignment_is_the_diagonal():
    x = np.random.default_rng(1).normal(size=(40, 3))
    path, cost = dtw_path(x, x)
    assert cost == 0.0
    np.testing.assert_array_equal(path, np.stack([np.arange(40)] * 2, axis=1))


def _spiral(s):
    return np.stack([(1 + s) * np.cos(3 * s), (1 + s) * np.sin(3 * s), s], axis=-1)


def test_recovers_known_time_warp():
    """A warped copy x(w(tau)) of x is paired with the samples of x at w(tau)."""
    t = 200
    tau = np.linspace(0.0, 1.0, t)
    warp = tau**2 * (3 - 2 * tau) * 0.6 + 0.4 * tau  # monotone, w(0)=0, w(1)=1
    reference = _spiral(tau)
    warped = _spiral(warp)
    path, _ = dtw_path(warped, reference)
    # Pair (i, j): warped sample i sits at phase warp[i], reference j at tau[j].
    # Between grid points the best match is one of the two neighbours.
    err = np.abs(warp[path[:, 0]] - tau[path[:, 1]]) * (t - 1)
    assert err.max() <= 1.0 + 1e-9


def test_band_matches_brute_force_restricted_to_band():
    rng = np.random.default_rng(2)
    t1, t2, band = 18, 25, 3
    x = rng.normal(size=(t1, 2)).cumsum(0)
    y = rng.normal(size=(t2, 2)).cumsum(0)
    i, j = np.meshgrid(np.arange(t1), np.arange(t2), indexing="ij")
    allowed = np.abs(j - i * (t2 - 1) / (t1 - 1)) <= band
    expected, _ = _brute_force_cost(x, y, allowed)
    path, cost = dtw_path(x, y, band=band)
    assert cost == pytest.approx(expected, rel=1e-12)
    assert allowed[path[:, 0], path[:, 1]].all()
    _, free_cost = dtw_path(x, y)
    assert cost >= free_cost - 1e-12
    # A band wider than the matrix changes nothing.
    _, wide = dtw_path(x, y, band=t1 + t2)
    assert wide == pytest.approx(free_cost, rel=1e-14)


def test_zero_band_on_equal_lengths_is_the_diagonal():
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(12, 2)), rng.normal(size=(12, 2))
    path, cost = dtw_path(x, y, band=0)
    np.testing.assert_array_equal(path, np.stack([np.arange(12)] * 2, axis=1))
    assert cost == pytest.approx(np.linalg.norm(x - y, axis=1).sum(), rel=1e-14)


def test_band_of_half_the_slope_always_connects():
    rng = np.random.default_rng(4)
    for t1, t2 in itertools.product([2, 5, 11], [2, 7, 30]):
        slope = (t2 - 1) / (t1 - 1)
        band = int(np.ceil(slope / 2))
        x, y = rng.normal(size=(t1, 2)), rng.normal(size=(t2, 2))
        path, cost = dtw_path(x, y, band=band)
        assert np.isfinite(cost)
        _assert_valid_path(path, t1, t2)


def test_too_narrow_band_is_refused():
    x, y = np.zeros((5, 2)), np.zeros((40, 2))
    with pytest.raises(ValueError, match="band=0 is too narrow"):
        dtw_path(x, y, band=0)


def test_long_inputs_stay_accurate():
    """The row scan (cumsum trick) keeps the cost accurate on long inputs."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=(300, 2)).cumsum(0)
    y = rng.normal(size=(250, 2)).cumsum(0) + 50.0
    path, cost = dtw_path(x, y)
    dist = np.sqrt(((x[path[:, 0]] - y[path[:, 1]]) ** 2).sum(-1))
    assert dist.sum() == pytest.approx(cost, rel=1e-12)
    # Scalar recursion as the reference (slow, fine once).
    full = np.sqrt(((x[:, None] - y[None]) ** 2).sum(-1))
    acc = np.full((301, 251), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, 301):
        for j in range(1, 251):
            acc[i, j] = full[i - 1, j - 1] + min(
                acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1]
            )
    assert cost == pytest.approx(acc[-1, -1], rel=1e-12)


def test_bad_inputs():
    x = np.zeros((5, 2))
    with pytest.raises(ValueError, match="same number of columns"):
        dtw_path(x, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="x contains NaN"):
        dtw_path(np.full((5, 2), np.nan), x)
    with pytest.raises(ValueError, match="y must be a trajectory"):
        dtw_path(x, np.zeros((0, 2)))
    with pytest.raises(ValueError, match="metric must be one of"):
        dtw_path(x, x, metric="cosine")
    for band in (-1, 1.5, True):
        with pytest.raises(ValueError, match="band must be None or a non-negative"):
            dtw_path(x, x, band=band)


def test_align_warped_copies_onto_reference():
    t = 150
    reference = _spiral(np.linspace(0.0, 1.0, t))
    demos = [reference]
    for alpha, length in ((-0.5, 120), (0.3, 150), (0.7, 190)):
        tau = np.linspace(0.0, 1.0, length)
        demos.append(_spiral(tau + alpha * np.sin(np.pi * tau) / np.pi))
    aligned, paths = dtw_align(demos, return_paths=True)
    assert aligned.shape == (4, t, 3)
    np.testing.assert_array_equal(aligned[0], reference)
    for demo, path in zip(demos, paths, strict=True):
        _assert_valid_path(path, len(demo), t)
    # Every aligned copy lies on the reference up to the sampling step of the warp.
    step = max(np.linalg.norm(np.diff(d, axis=0), axis=1).max() for d in demos)
    assert np.linalg.norm(aligned - reference, axis=2).max() <= step
    # Before alignment (resampled on the clock) they are far apart.
    clock = np.linspace(0.0, 1.0, t)
    tau = np.linspace(0.0, 1.0, 190)
    on_clock = np.stack([np.interp(clock, tau, demos[3][:, k]) for k in range(3)], 1)
    assert np.linalg.norm(on_clock - reference, axis=1).max() > 10 * step


def test_align_is_mean_of_paired_samples():
    ref = np.array([[0.0], [1.0], [2.0]])
    demo = np.array([[0.0], [0.9], [1.1], [2.0]])
    aligned, (path,) = dtw_align([demo], reference=ref, return_paths=True)
    np.testing.assert_array_equal(path, [[0, 0], [1, 1], [2, 1], [3, 2]])
    np.testing.assert_allclose(aligned[0], [[0.0], [1.0], [2.0]])


def test_align_reference_choice_and_errors():
    rng = np.random.default_rng(6)
    demos = [rng.normal(size=(n, 2)) for n in (10, 12, 8)]
    assert dtw_align(demos, reference=-1).shape == (3, 8, 2)
    assert dtw_align(demos, reference=np.zeros((5, 2))).shape == (3, 5, 2)
    assert dtw_align(np.zeros((2, 6, 2))).shape == (2, 6, 2)
    with pytest.raises(ValueError, match="not an index into 3 demos"):
        dtw_align(demos, reference=3)
    with pytest.raises(ValueError, match="sequence of"):
        dtw_align(np.zeros((6, 2)))
    with pytest.raises(ValueError, match="at least one"):
        dtw_align([])
    with pytest.raises(ValueError, match=r"demos\[1\] contains NaN"):
        dtw_align([demos[0], np.full((3, 2), np.nan)])


@pytest.mark.parametrize("scale", [2.0**-900, 1e-200, 1e-30, 1e30, 1e200, 2.0**900])
@pytest.mark.parametrize("metric", ["euclidean", "sqeuclidean"])
def test_path_and_cost_are_scale_equivariant(scale, metric):
    """Scaling both trajectories by s keeps the path and scales the cost by s (s^2).

    Before the fix, entries of 1e200 overflowed the squared distances and the
    error blamed the band.
    """
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=(40, 2)), axis=0)
    y = np.cumsum(rng.normal(size=(55, 2)), axis=0)
    path, cost = dtw_path(x, y, metric=metric)
    power = 1 if metric == "euclidean" else 2
    with np.errstate(over="ignore", under="ignore"):
        expected = cost * np.float64(scale) ** power
    if not np.isfinite(expected):
        with pytest.raises(ValueError, match="overflows float64"):
            dtw_path(x * scale, y * scale, metric=metric)
        return
    scaled_path, scaled_cost = dtw_path(x * scale, y * scale, metric=metric)
    np.testing.assert_array_equal(scaled_path, path)
    # Below the smallest normal number the cost rounds (to 0 for s^2 = 1e-400).
    np.testing.assert_allclose(scaled_cost, expected, rtol=1e-13, atol=1e-300)


def test_overflowing_cost_is_named_and_align_still_works():
    x = np.linspace(0, 1, 30)[:, None] * 1e200
    y = np.linspace(0, 1, 45)[:, None] ** 2 * 1e200
    with pytest.raises(ValueError, match="overflows float64"):
        dtw_path(x, y, metric="sqeuclidean")
    aligned = dtw_align([x, y], metric="sqeuclidean")
    assert np.isfinite(aligned).all()
    np.testing.assert_allclose(
        aligned / 1e200, dtw_align([x / 1e200, y / 1e200]), rtol=1e-14
    )


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: dtw_path([1 + 5j, 2], [1, 2]), "x"),
        (lambda: dtw_path([1, 2], np.array([1, 2j])), "y"),
        (lambda: dtw_align([np.ones((3, 1)), np.ones((3, 1)) * 1j]), r"demos\[1\]"),
        (
            lambda: dtw_align([np.ones((3, 1))], reference=np.ones((3, 1)) * 1j),
            "reference",
        ),
    ],
)
def test_complex_input_is_refused(call, name):
    """Complex input was silently truncated (dtw_path([1+5j, 2], [1, 2]) cost 0)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=f"{name} must be real"):
            call()
