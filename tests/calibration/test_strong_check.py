"""The independent strong check and its gate (a weak reference must be refused)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from nmpc_gap import Box
from nmpc_gap.calibration.family_reference import FamilyReferenceSettings
from nmpc_gap.calibration.strong_check import (
    STRONG_METHOD,
    StrongCheckSettings,
    check_gate,
    corrected_reference,
    is_beaten,
    minimum_checks,
    strong_check,
)
from nmpc_gap.calibration.structured_reference import default_reference
from nmpc_gap.families.doorway import Doorway

SMALL = StrongCheckSettings(n_samples=3000, n_starts=4, n_clusters=4, n_random=2)


def test_gate_upper_limit_is_clopper_pearson():
    g = check_gate(45, 8, 0.01, 0.95)
    exact = stats.beta.ppf(0.95, 9, 37)
    assert g.upper_limit == pytest.approx(exact, rel=1e-12)
    # scipy's exact binomial test agrees: the one-sided interval's upper end
    ci = stats.binomtest(8, 45).proportion_ci(confidence_level=0.90, method="exact")
    assert g.upper_limit == pytest.approx(ci.high, rel=1e-9)
    assert g.refused and g.share == pytest.approx(8 / 45)
    assert "8 of 45" in g.message and "--reference" in g.message and "stronger budget" in \
        g.message


def test_gate_accepts_enough_clean_checks_and_asks_for_more_otherwise():
    need = minimum_checks(0.03, 0.95)
    assert need == 99  # ceil(log 0.05 / log 0.97)
    ok = check_gate(need, 0, 0.03, 0.95)
    assert not ok.refused and ok.upper_limit <= 0.03 and ok.message.startswith("accepted")
    few = check_gate(need - 1, 0, 0.03, 0.95)
    assert few.refused and "check more environments" in few.message and str(need) in \
        few.message
    assert check_gate(0, 0, 0.03, 0.95).refused
    assert not check_gate(400, 3, 0.03, 0.95).refused
    assert check_gate(400, 12, 0.03, 0.95).refused
    with pytest.raises(ValueError, match="n_beaten"):
        check_gate(3, 4, 0.03, 0.95)
    with pytest.raises(ValueError, match="target_share"):
        check_gate(3, 0, 0.0, 0.95)


def test_tolerance_and_correction():
    assert is_beaten(1.0, 0.9985)
    assert not is_beaten(1.0, 0.9995)
    assert not is_beaten(1.0, 0.98, abs_tol=0.0, rel_tol=0.05)
    assert is_beaten(1.0, 0.94, abs_tol=0.0, rel_tol=0.05)
    assert corrected_reference(1.0, 1.2, 0.97) == 0.97
    s = StrongCheckSettings(abs_tol=0.01, penalties=(10.0,))
    assert StrongCheckSettings.from_dict(s.to_dict()) == s


@pytest.mark.slow
def test_weak_reference_is_refused_and_the_default_is_not_beaten():
    n, weak_beaten, default_beaten = 6, 0, 0
    for i in range(n):
        problem = Doorway().sample(np.random.default_rng(np.random.SeedSequence(5,
                                                                                spawn_key=(i,))))
        weak = float(problem.cost(problem.space.sample(50, np.random.default_rng(i))).min())
        good = default_reference(problem, np.random.default_rng(i)).value
        value, x, fig = strong_check(problem, weak, np.random.default_rng(100 + i), SMALL)
        # the value is the problem's own cost at x (evaluated in a batch: equal up to rounding)
        assert fig["method"] == STRONG_METHOD
        assert value == pytest.approx(float(problem.cost(x[None])[0]), rel=1e-12)
        weak_beaten += fig["beaten"]
        default_beaten += is_beaten(good, value, SMALL)
    gate = check_gate(n, weak_beaten, 0.03, 0.95)
    assert weak_beaten >= n - 1 and gate.refused and "--reference" in gate.message
    assert default_beaten == 0


def test_bare_problem_uses_a_larger_sampling_search():
    class Bare:
        space = Box([-1.0, -1.0], [1.0, 1.0])

        def cost(self, Z):
            return ((Z - 0.5) ** 2).sum(axis=1)

    s = StrongCheckSettings(fallback=FamilyReferenceSettings(n_samples=3000, top_k=3))
    value, x, fig = strong_check(Bare(), 0.5, np.random.default_rng(0), s)
    assert fig["method"].startswith("sampling+polish") and value < 1e-6 and fig["beaten"]
