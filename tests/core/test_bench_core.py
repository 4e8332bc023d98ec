"""``nmpc-gap bench core`` reports issue 16's ratio: a trial over its own draw and evaluations."""

from __future__ import annotations

import pytest

from nmpc_gap.bench import core as bench_core


@pytest.fixture(scope="module")
def res():
    return bench_core.run(quick=True, repeats=60, batch_trials=3, batch_repeats=20)


def test_floor_is_the_draw_plus_the_evaluations(res):
    for mode in ("single", "batched"):
        floor, draw, evals = (res[f"{mode}_{k}_ms"] for k in ("floor", "draw", "evals"))
        assert floor > 0 and draw > 0 and evals > 0
        assert evals == pytest.approx(floor - draw)
        assert res[f"{mode}_floor_ratio"] == pytest.approx(res[f"{mode}_trial_ms"] / floor)
        # the stricter reading (the trial's own draw counted against it) is the larger ratio
        assert res[f"{mode}_ratio"] > res[f"{mode}_floor_ratio"]
    assert res["two_calls_floor_ratio"] == pytest.approx(
        res["two_calls_trial_ms"] / res["two_calls_floor_ms"])
    assert res["targets"] == {"single_floor_ratio": 1.25, "batched_floor_ratio": 1.1}


def test_report_shows_both_readings_and_the_targets(res):
    md = bench_core.report(res)
    assert "its draw + 2 cost evaluations" in md and "its 2 evaluations alone" in md
    assert "<= 1.25x" in md and "<= 1.1x" in md
    assert f"{res['single_floor_ratio']:.2f}x" in md and f"{res['batched_ratio']:.2f}x" in md


def test_report_reads_a_record_without_the_floor_fields(res):
    """JSON written before the floor fields existed still renders (blank cells)."""
    old = {k: v for k, v in res.items() if "floor" not in k and "draw" not in k
           and k != "targets"}
    md = bench_core.report(old)
    assert "| single call (`certified_minimize`) |" in md and "<= 1.25x" not in md
