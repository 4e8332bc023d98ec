import itertools
import math
import re

import numpy as np
import pytest
from scipy import stats

from nmpc_gap import Annulus, Box, Finite, Permutations


def test_box_uniform_and_contains():
    box = Box([-1, 0, 2], [1, 5, 3])
    x = box.sample(20000, np.random.default_rng(0))
    assert x.shape == (20000, 3)
    assert box.contains(x).all()
    for j in range(3):
        u = (x[:, j] - box.low[j]) / (box.high[j] - box.low[j])
        assert stats.kstest(u, "uniform").pvalue > 1e-3
    assert not box.contains([[2.0, 1.0, 2.5]])[0]


def test_box_cube_fast_path_matches_general():
    cube = Box([-2, -2], [2, 2])
    x = cube.sample(5000, np.random.default_rng(1))
    assert cube.contains(x).all()
    assert stats.kstest((x[:, 1] + 2) / 4, "uniform").pvalue > 1e-3


@pytest.mark.parametrize("center", [(0.0, 0.0, 1.0), (1.55, 0.0, 0.0), (-1.5, 1.1, 2.0),
                                    (1.6, -1.2, 0.5)])
def test_unchecked_annulus_is_the_validated_one(center):
    low, high = np.array([-1.6, -1.2]), np.array([1.6, 1.2])
    fast = Annulus.unchecked(np.array(center), 0.05, 0.2, low, high)
    ref = Annulus(center[:2], 0.05, 0.2, bounds=(low, high))
    assert repr(fast) == repr(ref)
    np.testing.assert_array_equal(fast.sample(500, np.random.default_rng(1)),
                                  ref.sample(500, np.random.default_rng(1)))


@pytest.mark.parametrize(
    ("low", "high", "message"),
    [
        ([0, 0], [1, 0], "low must be < high"),
        ([0], [1, 2], "same shape"),
        ([0, np.nan], [1, 1], "finite"),
    ],
)
def test_box_errors(low, high, message):
    with pytest.raises(ValueError, match=message):
        Box(low, high)


def test_annulus_radial_cdf():
    ann = Annulus([0.3, -0.2], 0.05, 0.2)
    x = ann.sample(20000, np.random.default_rng(2))
    r = np.linalg.norm(x - ann.center, axis=1)
    assert ((r >= 0.05 - 1e-12) & (r <= 0.2 + 1e-12)).all()
    # uniform in area: P[R <= r] = (r^2 - r_min^2) / (r_max^2 - r_min^2)
    cdf = lambda t: (np.clip(t, 0.05, 0.2) ** 2 - 0.05**2) / (0.2**2 - 0.05**2)  # noqa: E731
    assert stats.kstest(r, cdf).pvalue > 1e-3
    ang = np.mod(np.arctan2(x[:, 1] + 0.2, x[:, 0] - 0.3), 2 * np.pi) / (2 * np.pi)
    assert stats.kstest(ang, "uniform").pvalue > 1e-3


def test_annulus_intersected_with_box_is_uniform_on_intersection():
    ann = Annulus([1.55, 0.0], 0.05, 0.2, bounds=([-1.6, -1.2], [1.6, 1.2]))
    x = ann.sample(20000, np.random.default_rng(3))
    assert ann.contains(x).all()
    assert (x[:, 0] <= 1.6).all()
    # within the clipped region the radial law is unchanged on the un-clipped half plane
    left = x[x[:, 0] < 1.55]
    r = np.linalg.norm(left - ann.center, axis=1)
    cdf = lambda t: (np.clip(t, 0.05, 0.2) ** 2 - 0.05**2) / (0.2**2 - 0.05**2)  # noqa: E731
    assert stats.kstest(r, cdf).pvalue > 1e-3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (([0, 0], -0.1, 1.0), "r_min must be finite and >= 0"),
        (([0, 0], 0.5, 0.2), "r_min must be <= r_max"),
        (([0, 0, 0], 0.1, 0.2), "center must be"),
        (([0, 0], 0.0, 0.0), "r_max must be finite and > 0"),
    ],
)
def test_annulus_errors(args, message):
    with pytest.raises(ValueError, match=message):
        Annulus(*args)


def test_annulus_disjoint_bounds_refused():
    with pytest.raises(ValueError, match="do not overlap"):
        Annulus([0, 0], 0.1, 0.2, bounds=([1, 1], [2, 2]))


def test_permutations_uniform_chi_square():
    space = Permutations(4)
    x = space.sample(24000, np.random.default_rng(4))
    assert space.contains(x).all()
    index = {p: i for i, p in enumerate(itertools.permutations(range(4)))}
    counts = np.bincount([index[tuple(row)] for row in x], minlength=24)
    assert stats.chisquare(counts).pvalue > 1e-3


def test_permutations_fixed_first():
    space = Permutations(5, fixed_first=2)
    x = space.sample(1000, np.random.default_rng(5))
    assert (x[:, 0] == 2).all()
    assert space.contains(x).all()
    assert space.size == math.factorial(4)
    assert not space.contains([[0, 1, 2, 3, 4]])[0]
    assert not Permutations(3).contains([[0, 0, 1]])[0]
    with pytest.raises(ValueError, match="fixed_first must be in"):
        Permutations(3, fixed_first=3)


def test_finite_uniform():
    space = Finite([[0, 0], [1, 1], [2, 5]])
    x = space.sample(9000, np.random.default_rng(6))
    assert space.contains(x).all()
    counts = np.array([(x == v).all(1).sum() for v in space.values])
    assert stats.chisquare(counts).pvalue > 1e-3
    assert not space.contains([[0, 1]])[0]
    assert Finite([1.0, 2.0, 3.0]).dim == 1
    with pytest.raises(ValueError, match="non-empty"):
        Finite([])


def test_sampling_reproducible():
    a = Annulus([0, 0], 0.1, 0.3).sample(10, 42)
    b = Annulus([0, 0], 0.1, 0.3).sample(10, 42)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(TypeError, match="rng must be"):
        Box([0], [1]).sample(3, rng="seed")


@pytest.mark.parametrize(
    ("low", "high", "error", "message"),
    [
        ([], [], ValueError, r"low and high must have at least one coordinate, got the empty "
         r"shape \(0,\)"),
        (np.zeros((0, 2)), np.zeros((0, 2)), ValueError, "1-D of the same shape"),
        ([0, 0], [1], ValueError, r"same shape, got \(2,\) and \(1,\)"),
        ([0, -np.inf], [1, 1], ValueError, "finite"),
        ([0], [np.inf], ValueError, "finite"),
        ("ab", [1, 1], TypeError, "low must be an array of real numbers, got 'ab'"),
        ([0], ["x"], TypeError, r"high must be an array of real numbers, got \['x'\]"),
        ([0j], [1], TypeError, "low must be an array of real numbers"),
        (None, [1], TypeError, "low must be an array of real numbers, got None"),
    ],
)
def test_box_refuses_empty_mismatched_and_non_finite_bounds(low, high, error, message):
    with pytest.raises(error, match=message):
        Box(low, high)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"center": "ab", "r_min": 0.1, "r_max": 0.2}, TypeError, "center must be an array"),
        ({"center": [0, np.nan], "r_min": 0.1, "r_max": 0.2}, ValueError, "center must be"),
        ({"center": [0, 0], "r_min": 0.1, "r_max": np.inf}, ValueError, "r_max must be finite"),
        ({"center": [0, 0], "r_min": "a", "r_max": 0.2}, TypeError, "r_min must be a real"),
        ({"center": [0, 0], "r_min": 0.1, "r_max": 0.2, "bounds": 3}, TypeError,
         r"bounds must be a pair \(low, high\), got 3"),
        ({"center": [0, 0], "r_min": 0.1, "r_max": 0.2, "bounds": ([], [])}, ValueError,
         "low and high must have at least one coordinate"),
        ({"center": [0, 0], "r_min": 0.1, "r_max": 0.2, "bounds": ([0], [1])}, ValueError,
         "bounds must be 2-D"),
    ],
)
def test_annulus_refuses_bad_arguments_by_name(kwargs, error, message):
    with pytest.raises(error, match=message):
        Annulus(**kwargs)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        (np.zeros((3, 0)), "non-empty"),
        ([[0.0], [np.nan]], r"values must be finite, got 1 non-finite"),
        ([1.0, np.inf], "values must be finite"),
    ],
)
def test_finite_refuses_empty_and_non_finite_values(values, message):
    with pytest.raises(ValueError, match=message):
        Finite(values)


def test_permutations_refuse_bad_arguments_by_name():
    with pytest.raises(TypeError, match="n must be an integer, got '3'"):
        Permutations("3")
    with pytest.raises(ValueError, match="n must be >= 1, got 0"):
        Permutations(0)


def test_finite_duplicates_do_not_change_the_law():
    """A duplicated row used to be drawn twice as often: the law is uniform over the set."""
    dup = Finite([[0, 0], [1, 1], [1, 1], [2, 5], [1, 1]])
    ref = Finite([[0, 0], [1, 1], [2, 5]])
    np.testing.assert_array_equal(dup.values, ref.values)  # first-seen order kept
    assert dup.size == 3 and dup.contains([[1, 1]])[0]
    x = dup.sample(9000, np.random.default_rng(8))
    np.testing.assert_array_equal(x, ref.sample(9000, np.random.default_rng(8)))
    counts = np.array([(x == v).all(1).sum() for v in ref.values])
    assert stats.chisquare(counts).pvalue > 1e-3  # uniform over the 3 distinct points
    # the multiset law (weights 1/5, 3/5, 1/5) is rejected by the same counts
    assert stats.chisquare(counts, 9000 * np.array([0.2, 0.6, 0.2])).pvalue < 1e-6
    assert Finite([3, 1, 3, 2, 1]).values.ravel().tolist() == [3, 1, 2]
    assert Finite([0.0, -0.0]).size == 1  # equal values, as contains() sees them


def _every_space_taking_function():
    from nmpc_gap import (
        bound_gap,
        certified_minimize,
        certify_solution,
        estimate_p,
        evt_bound_gap,
        percentile_minimize,
        percentile_minimize_batch,
    )
    from nmpc_gap.certify.extreme_value import evt_bound_gap_batch
    from nmpc_gap.certify.fairness import estimate_p_batch
    from nmpc_gap.certify.gap import bound_gap_batch

    def cost(X):
        return np.asarray(X, dtype=float)[:, 0]

    res = percentile_minimize(cost, Box([0], [1]), 20, rng=0)
    batch = percentile_minimize_batch(cost, Box([0], [1]), 20, 3, rng=0)
    return {
        "percentile_minimize": lambda s: percentile_minimize(cost, s, 10),
        "percentile_minimize_batch": lambda s: percentile_minimize_batch(cost, s, 10, 2),
        "bound_gap": lambda s: bound_gap(cost, s, res, 10),
        "bound_gap_batch": lambda s: bound_gap_batch(cost, s, batch, 10),
        "certified_minimize": lambda s: certified_minimize(cost, s, 10, 10),
        "certify_solution": lambda s: certify_solution(cost, s, [0.5], 10),
        "evt_bound_gap": lambda s: evt_bound_gap(cost, s, res, 10),
        "evt_bound_gap_batch": lambda s: evt_bound_gap_batch(cost, s, batch, 10),
        "estimate_p": lambda s: estimate_p(cost, s, res, 0.0, 10),
        "estimate_p_batch": lambda s: estimate_p_batch(cost, s, batch, 0.0, 10),
    }


@pytest.mark.parametrize("name", list(_every_space_taking_function()))
@pytest.mark.parametrize("bad", ["box", None, Box])
def test_a_non_space_is_refused_by_name(name, bad):
    """``percentile_minimize(f, "box", 10)`` raised AttributeError: 'str' has no 'sample'."""
    call = _every_space_taking_function()[name]
    with pytest.raises(TypeError, match=r"space must be a Space \(Box, Annulus, Permutations, "
                       rf"Finite\), got {re.escape(repr(bad))}"):
        call(bad)


def test_a_duck_typed_space_is_accepted():
    from nmpc_gap import percentile_minimize
    from nmpc_gap.certify.spaces import check_space

    class Segment:
        dim = 1

        def sample(self, n, rng=None):
            return np.random.default_rng(rng).random((n, 1))

        def contains(self, x):
            return np.ones(len(np.atleast_2d(x)), dtype=bool)

    seg = Segment()
    assert check_space(seg) is seg
    res = percentile_minimize(lambda X: X[:, 0], seg, 50, rng=0)
    assert 0 <= res.cost < 0.2
