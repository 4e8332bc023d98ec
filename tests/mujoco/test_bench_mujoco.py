"""``bench mujoco`` / ``bench mpc``'s MuJoCo peers: every row on the same episodes, a missing
peer skipped with a note."""

from __future__ import annotations

import importlib.util

import pytest

pytest.importorskip("mujoco")

from nmpc_gap.bench import mpc as bench_mpc  # noqa: E402
from nmpc_gap.bench import mujoco as bench_mujoco  # noqa: E402
from nmpc_gap.bench import mujoco_peers  # noqa: E402


def test_peers_side_by_side_and_a_missing_peer_is_a_note(monkeypatch):
    monkeypatch.setattr(mujoco_peers, "mppi_available", lambda: False)
    res = bench_mujoco.closed_loop_peers(quick=True)
    rows = res["controllers"]
    assert rows[mujoco_peers.MPPIStep.name] == {"available": False}
    for name in (mujoco_peers.OursStep.name, mujoco_peers.PredictiveSamplingStep.name):
        r = rows[name]
        assert r["available"] and r["median_ms"] > 0 and r["n_certified"] == 2
        assert 0.0 <= r["certified_percentile_min"] <= r["certified_percentile_median"] <= 1.0
        assert r["episodes_with_contact"] == 0
    md = bench_mujoco.peers_report(res)
    assert "pytorch_mppi: skipped" in md and f"| {mujoco_peers.MPPIStep.name} | - |" in md
    assert f"| {mujoco_peers.OursStep.name} | {rows[mujoco_peers.OursStep.name]['median_ms']:.1f}" \
        in md
    assert md in bench_mpc._mujoco_report({"available": True, **res})  # bench mpc's rows


def test_bench_mpc_says_why_without_mujoco(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "mujoco" else real(name, *a))
    res = bench_mpc.mujoco_peers(quick=True, seed=0)
    assert res["available"] is False and "nmpc-gap[mujoco]" in res["note"]
    assert res["note"] in bench_mpc._mujoco_report(res)


@pytest.mark.parametrize("model", list(bench_mujoco.MODELS))
def test_rollout_speed_times_every_method_on_a_model_nobody_here_wrote(model):
    s = bench_mujoco.rollout_speed(quick=True, n=20, horizon=5, model=model)
    assert set(s["median_ms"]) == {"python_loop", "rollout_1_thread", "rollout_2_threads",
                                   "bare_steps_1_thread"}
    assert s["floor_2_threads_ms"] == s["median_ms"]["bare_steps_1_thread"] / 2
    assert s["speedup_over_python"] == (s["median_ms"]["python_loop"]
                                        / s["median_ms"]["rollout_2_threads"])
    md = bench_mujoco.speed_report(s)
    assert model in md and "target >= 2.5x" in md and "target <= 1.5x" in md
