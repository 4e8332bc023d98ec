"""Tests of ``nmpc-gap reproduce`` and the experiment modules (quick versions, via the CLI)."""

from __future__ import annotations

import itertools
import json
import math
import pathlib
import sys
import types

import numpy as np
import pytest

from nmpc_gap import samples_needed
from nmpc_gap.certify.binomial import clopper_pearson
from nmpc_gap.certify.records import to_jsonable
from nmpc_gap.commands import reproduce
from nmpc_gap.commands.main import main
from nmpc_gap.experiments import report
from nmpc_gap.experiments.tours import TourLength, all_tours, enumerate_tours, tour_lengths
from nmpc_gap.reporting import markdown_table

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run_quick(target: str, out: pathlib.Path) -> dict:
    assert main(["reproduce", target, "--quick", "--out", str(out)]) == 0
    for name in (f"{target}.md", f"{target}.json", f"{target}.png", "REPRODUCTION.md"):
        assert (out / name).is_file(), name
    assert (out / f"{target}.png").read_bytes()[:8] == PNG_MAGIC
    md = (out / f"{target}.md").read_text()
    assert md.startswith("## ") and "--quick" in md and "paper" in md
    assert md.strip() in (out / "REPRODUCTION.md").read_text()
    return json.loads((out / f"{target}.json").read_text())


@pytest.fixture(scope="module")
def tsp_run(tmp_path_factory):
    return _run_quick("tsp", tmp_path_factory.mktemp("tsp"))


@pytest.fixture(scope="module")
def benchmarks_run(tmp_path_factory):
    return _run_quick("benchmarks", tmp_path_factory.mktemp("benchmarks"))


@pytest.fixture(scope="module")
def subset_run(tmp_path_factory):
    return _run_quick("subset", tmp_path_factory.mktemp("subset"))


# ----------------------------------------------------------------------------- TSP


def test_tsp_json_keys_and_values(tsp_run):
    d = tsp_run
    for key in ("meta", "config", "instance", "optimum", "percentile", "subset", "p",
                "n_v", "bound_trials", "coverage", "evaluated", "p_by_subset", "seeds", "paper"):
        assert key in d, key
    assert d["meta"]["target"] == "tsp" and d["meta"]["quick"] is True
    assert d["instance"]["n_tours_enumerated"] == math.factorial(9)
    perc = d["percentile"]
    assert perc["n_samples"] == 5000
    assert perc["ratio_to_optimum"] >= 1.0
    assert perc["length"] == pytest.approx(perc["ratio_to_optimum"] * d["optimum"]["length"])
    assert perc["gap"] == pytest.approx(perc["length"] - d["optimum"]["length"])
    assert 0.0 <= perc["fraction_strictly_shorter"] < 0.01
    assert 0.0 < d["p"] <= d["p_at_least"] <= 1.0
    for conf in (0.7, 0.999):
        assert d["n_v"][str(conf)] == samples_needed(d["p"], conf)
    for panel in d["bound_trials"]:
        assert panel["n_v"] == samples_needed(d["p"], panel["confidence"])
        assert len(panel["bounds"]) == panel["n_trials"] == 100
        assert panel["n_at_or_above_gap"] == sum(b >= perc["gap"] for b in panel["bounds"])
    assert d["subset"]["rule"] == "best" and d["subset"]["size"] == 500
    ev = d["evaluated"]
    assert ev["n_evaluated"] == 5000 + d["n_v"]["0.999"]
    assert ev["fraction_of_orderings"] == pytest.approx(ev["n_evaluated"] / math.factorial(10))
    # sorted tour in the JSON is a valid tour starting at node 0
    assert sorted(d["optimum"]["tour"]) == list(range(10)) and d["optimum"]["tour"][0] == 0
    assert sorted(perc["tour"]) == list(range(10))
    # best-rule p rows are nested, so p is monotone in the subset fraction
    best = sorted((r for r in d["p_by_subset"] if r["rule"] == "best"),
                  key=lambda r: -r["fraction"])
    assert all(a["p"] <= b["p"] for a, b in itertools.pairwise(best))


def test_tsp_running_fraction_coverage(tsp_run, coverage_check):
    """Monte Carlo check of Theorem 2: V* >= gap in at least 99.9 % of trials (binomial test)."""
    cov = tsp_run["coverage"]
    n, k = cov["n_trials"], cov["successes"]
    assert n == 2000 and len(cov["running_fraction"]) == n
    assert cov["running_fraction"][-1] == pytest.approx(k / n)
    assert cov["theorem_lower_bound"] >= cov["confidence"]
    assert cov["exact_success_probability"] >= cov["theorem_lower_bound"] - 1e-12
    assert coverage_check(k, n, cov["confidence"])
    assert coverage_check(k, n, cov["exact_success_probability"])
    lo, hi = cov["clopper_pearson_95"]
    assert lo <= k / n <= hi


def test_tsp_exact_optimum_matches_brute_force():
    rng = np.random.default_rng(42)
    nodes = rng.random((6, 2))
    enum = enumerate_tours(TourLength(nodes))
    assert enum.tours.shape == (math.factorial(5), 6)

    def length(order):
        return sum(math.dist(nodes[order[i]], nodes[order[(i + 1) % 6]]) for i in range(6))

    brute = min(length(p) for p in itertools.permutations(range(6)))
    assert enum.optimum_length == pytest.approx(brute, rel=1e-12)
    assert length(enum.optimum_tour) == pytest.approx(brute, rel=1e-12)


def test_all_tours_is_every_ordering_with_first_fixed():
    tours = all_tours(6, first=2)
    assert tours.shape == (120, 6)
    assert np.all(tours[:, 0] == 2)
    assert np.all(np.sort(tours, axis=1) == np.arange(6))
    assert len({tuple(t) for t in tours}) == 120
    with pytest.raises(ValueError, match="n_nodes"):
        all_tours(13)


def test_tour_lengths_do_not_depend_on_chunking():
    nodes = np.random.default_rng(1).random((7, 2))
    cost = TourLength(nodes)
    tours = all_tours(7)
    assert np.array_equal(tour_lengths(tours, cost.dist, chunk_size=7), cost(tours))
    with pytest.raises(ValueError, match="tours must have shape"):
        tour_lengths(tours[:, :5], cost.dist)


# ----------------------------------------------------------------------------- benchmarks


def test_benchmarks_json(benchmarks_run, coverage_check):
    rows = benchmarks_run["rows"]
    cfg = benchmarks_run["config"]
    assert {(r["function"], r["rule"]) for r in rows} == {
        (f, rule) for f in cfg["functions"] for rule in ("best", "random")
    }
    paper_functions = {"rastrigin2", "rastrigin10", "ackley", "beale", "levi13", "himmelblau"}
    assert paper_functions <= set(cfg["functions"])
    for r in rows:
        assert r["n_percentile"] == r["n_verify"] == 300
        assert r["expected_success_probability"] == pytest.approx(1 - 0.99**300)
        assert r["n_trials"] == 200
        assert 0.0 <= r["true_success_probability"] <= 1.0
        lo, hi = r["clopper_pearson_95"]
        assert lo <= r["true_success_probability"] <= hi
        assert r["runtime_ms_median"] > 0 and r["tightness_median"] > 0
        assert 0.0 <= r["p_median"] <= 1.0
        if r["rule"] == "best" and r["function"] in paper_functions:
            # Theorem 2 with the best-10 % subset: the paper's "true success probability ~ 1"
            assert coverage_check(r["successes"], r["n_trials"],
                                  r["expected_success_probability"]), r["function"]
    # documented failure of the random rule: p < epsilon on 10-D Rastrigin
    r10 = next(r for r in rows if r["function"] == "rastrigin10" and r["rule"] == "random")
    assert r10["true_success_probability"] < 0.5 and r10["p_median"] < 0.01


# ----------------------------------------------------------------------------- subset study


def test_subset_p_increases_as_chi_decreases(subset_run):
    rows = subset_run["rows"]
    chis = [r["fraction"] for r in rows]
    assert chis == sorted(chis, reverse=True) == [1.0, 0.5, 0.25, 0.1, 0.05]
    p = [r["p_best"] for r in rows]
    assert all(0.0 <= x <= 1.0 for x in p)
    assert all(a <= b for a, b in itertools.pairwise(p))
    assert p[-1] > p[0]
    assert subset_run["p_best_nondecreasing_as_chi_decreases"] is True
    for r in rows:
        assert r["p_random_min"] <= r["p_random_mean"] <= r["p_random_max"]
        assert len(r["p_random_draws"]) == subset_run["config"]["n_random_draws"]
    # chi = 1: D = I_1 for both rules
    assert rows[0]["p_random_mean"] == pytest.approx(rows[0]["p_best"])
    assert subset_run["percentile"]["gap"] == pytest.approx(subset_run["percentile"]["cost"])


# ----------------------------------------------------------------------------- the command


def test_unknown_target_exit_code_2(tmp_path, capsys):
    assert main(["reproduce", "nonsense_target", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "nonsense_target" in err and "tsp" in err
    assert not (tmp_path / "REPRODUCTION.md").exists()


def test_missing_target_module_is_a_clear_error(tmp_path, monkeypatch, capsys):
    # a known target whose module is not installed (e.g. an optional plug-in)
    monkeypatch.setattr(reproduce, "TARGETS", (*reproduce.TARGETS, "fake_missing"))
    assert main(["reproduce", "fake_missing", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "'fake_missing'" in err and "not available" in err


def test_all_runs_available_targets_and_skips_missing(tmp_path, monkeypatch, capsys):
    calls = []

    def fake_run(out_dir, *, quick=False, seed=0, progress=True):
        calls.append((quick, seed, progress))
        return report.write_outputs(out_dir, "fake_ok", markdown="## Fake section\n\nbody",
                                     data={"x": np.float64(1.5)}, quick=quick, seed=seed,
                                     elapsed=0.0)

    fake = types.ModuleType("nmpc_gap.experiments.fake_ok")
    fake.run = fake_run
    monkeypatch.setitem(sys.modules, "nmpc_gap.experiments.fake_ok", fake)
    monkeypatch.setattr(reproduce, "TARGETS", ("fake_ok", "fake_missing"))
    assert main(["reproduce", "all", "--quick", "--seed", "3", "--no-progress",
                 "--out", str(tmp_path)]) == 0
    assert calls == [(True, 3, False)]
    text = (tmp_path / "REPRODUCTION.md").read_text()
    assert "## Fake section" in text and "fake_missing" in text and "skipped" in text
    assert json.loads((tmp_path / "fake_ok.json").read_text())["x"] == 1.5
    assert "fake_missing" in capsys.readouterr().err


def test_heavy_imports_are_lazy(fresh_imports):
    loaded = fresh_imports(
        "import nmpc_gap.commands.main, nmpc_gap.commands.reproduce, nmpc_gap.experiments.tsp, "
        "nmpc_gap.experiments.benchmarks, nmpc_gap.experiments.subset; "
        "nmpc_gap.commands.main.build_parser()",
        ("matplotlib", "tqdm"))
    assert loaded == []


# ----------------------------------------------------------------------------- helpers


def test_report_helpers():
    assert clopper_pearson(10, 10)[1] == 1.0
    assert clopper_pearson(0, 10)[0] == 0.0
    lo, hi = clopper_pearson(1998, 2000)
    assert lo < 0.999 < hi
    with pytest.raises(ValueError, match="successes"):
        clopper_pearson(3, 2)
    table = markdown_table(["a", "b"], [("x|y", 0.123456), (1, None)])
    assert "x\\|y" in table and "0.1235" in table and "—" in table
    assert to_jsonable({"a": np.arange(2), "b": np.nan, "c": -np.inf, 1: (np.int64(2),)}) == {
        "a": [0, 1], "b": None, "c": "-inf", "1": [2]}
