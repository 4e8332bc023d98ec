"""``nmpc-gap bench mpc`` times the preset's paths and the generic SamplingMPC of the same
problem side by side, and checks that they agree."""

from __future__ import annotations

import pytest


def test_bench_mpc_reports_the_generic_path_beside_the_preset():
    pytest.importorskip("casadi")
    from nmpc_gap.bench import mpc as bench_mpc

    res = bench_mpc.run(quick=True)
    assert {"numpy", bench_mpc.GENERIC} <= set(res["kernels"])
    assert res["generic_identical"] and res["kernels_identical"]
    k = res["kernels"]
    assert res["generic_over_numpy"] == k[bench_mpc.GENERIC]["median_ms"] / k["numpy"]["median_ms"]
    assert k[bench_mpc.GENERIC]["mean_cost"] == k["numpy"]["mean_cost"]
    md = bench_mpc.report(res)
    assert "generic SamplingMPC (waypoint_sampling_mpc)" in md and "target <= 1.5x" in md
