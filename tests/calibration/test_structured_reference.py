"""The default reference: constrained multistart on structured problems, sampling + polish else.

Against the independent strong multistart of ``strong_reference.py`` (issue 24's procedure):
on the README's family and BicycleCorridor a few instances, on the two narrow families
(Doorway, KinkedCorridor) a binomial test of "beaten by > 1 mm in at most 3 %" (slow).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from readme_family import GoalPastObstacle
from scipy import stats
from strong_reference import strong_optimum

from nmpc_gap import Box
from nmpc_gap.calibration.checked_reference import StructuredReference
from nmpc_gap.calibration.family_reference import FamilyReferenceSettings, family_reference
from nmpc_gap.calibration.references import Reference, ReferenceResult
from nmpc_gap.calibration.structured_reference import (
    SAMPLING_METHOD,
    STRUCTURED_METHOD,
    StructuredReferenceSettings,
    default_reference,
)
from nmpc_gap.families import BicycleCorridor
from nmpc_gap.families.doorway import Doorway
from nmpc_gap.families.kinked_corridor import KinkedCorridor

MM = 1e-3  # the issue's tolerance; these families' costs are in m
FAST = StructuredReferenceSettings(n_samples=1500, n_best=3, n_merit=2, n_clusters=3, n_random=1)


def test_result_is_confirmed_by_the_problems_own_cost():
    problem = Doorway().sample(np.random.default_rng(11))
    ref = default_reference(problem, np.random.default_rng(0), settings=FAST)
    assert isinstance(ref, ReferenceResult) and ref.source.startswith(STRUCTURED_METHOD)
    # the problem's own cost at x (maybe evaluated in a batch: equal up to rounding)
    assert ref.value == pytest.approx(float(problem.cost(ref.x[None])[0]), rel=1e-12)
    assert problem.margin(ref.x[None])[0] >= 0.0 and problem.space.contains(ref.x[None])[0]
    fig = ref.figures
    assert fig["method"] == STRUCTURED_METHOD and fig["starts"] >= 5
    assert fig["evaluations"] > 1500 and fig["time"] > 0 and sum(fig["statuses"].values()) == \
        fig["starts"]


def test_bare_problem_gets_sampling_and_polish():
    class Bare:  # only .cost and .space
        space = Box([-1.0, -1.0], [1.0, 1.0])

        def cost(self, Z):
            return np.abs(Z - 0.3).sum(axis=1)

    ref = default_reference(Bare(), np.random.default_rng(0))
    assert ref.source.startswith(SAMPLING_METHOD) and ref.figures["method"] == SAMPLING_METHOD
    assert ref.value == pytest.approx(0.0, abs=1e-3)
    same = family_reference(Bare(), FamilyReferenceSettings(), np.random.default_rng(0))
    assert ref.value == same.value  # it is family_reference, not a copy of it


def test_settings_round_trip_and_protocol():
    s = StructuredReferenceSettings(n_samples=123, fallback=FamilyReferenceSettings(top_k=2))
    assert StructuredReferenceSettings.from_dict(s.to_dict()) == s
    assert s.to_dict()["kind"] == "structured"
    with pytest.raises(ValueError, match="n_samples"):
        StructuredReferenceSettings(n_samples=0)
    assert isinstance(StructuredReference(FAST), Reference)


@pytest.mark.slow
@pytest.mark.parametrize("family", [GoalPastObstacle(), BicycleCorridor()],
                         ids=["readme", "bicycle"])
def test_readme_and_bicycle_not_beaten(family):
    for i in range(2):
        problem = family.sample(np.random.default_rng(500 + i))
        ref = default_reference(problem, np.random.default_rng(i))
        strong, _ = strong_optimum(problem, np.random.default_rng(10_000 + i), n_samples=5000)
        assert ref.value <= strong + MM, (i, ref.value, strong)


def beaten_limit(n, share=0.03, alpha=0.01):
    """The largest count of Bin(n, share) not rejected at level alpha."""
    return int(stats.binom.ppf(1 - alpha, n, share))


@pytest.mark.slow
@pytest.mark.parametrize("family", [Doorway(), KinkedCorridor()], ids=["doorway", "kinked"])
def test_narrow_families_beaten_in_at_most_3_percent(family):
    n = 10  # about 1 s of CPU each; REPRODUCTION_FAMILIES.md has 150 per family
    beaten = 0
    old_beaten = 0
    for i in range(n):
        problem = family.sample(np.random.default_rng(np.random.SeedSequence(77, spawn_key=(i,))))
        ref = default_reference(problem, np.random.default_rng(i))
        strong, _ = strong_optimum(problem, np.random.default_rng(20_000 + i))
        beaten += strong < ref.value - MM
        old = family_reference(problem, FamilyReferenceSettings(n_samples=1000, top_k=2),
                               np.random.default_rng(i)).value
        old_beaten += strong < old - MM
    assert beaten <= beaten_limit(n), (beaten, n)
    # the test has power: the sampling default is beaten far more often on these families
    assert old_beaten > beaten_limit(n), (old_beaten, n)
    assert math.isfinite(ref.value)
