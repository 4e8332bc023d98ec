"""Every random stream of a run is its own: no two roles, environments, N_p values, seeds or run
kinds share a SeedSequence pool or a PCG64 seed (issue 24's N_p = 300 investigation, candidate
mechanism (a); reproduction/np300/README.md).

A shared pool would make two "independent" streams the same stream, e.g. the controller's draws
equal to the scene's or to a calibration environment's; the validation's coverage would then test
a coupled sample. The check is exact (equality of 128-bit pools and 256-bit PCG64 seeds), so it
holds on any CPU.
"""

from __future__ import annotations

import numpy as np

from nmpc_gap.calibration.spec import (
    DENSE_STREAM,
    EPISODE_STREAM,
    PERCENTILE_STREAM,
    REFERENCE_STREAM,
    SCENE_STREAM,
    STEP_STREAM,
    make_spec,
)

N_SAMPLES = (200, 300, 500)


def _roles() -> list[tuple[int, ...]]:
    """Every stream suffix compute_environment uses, at start poses and in closed loop."""
    per_np = [(s, n) for s in (EPISODE_STREAM, PERCENTILE_STREAM, REFERENCE_STREAM,
                               DENSE_STREAM) for n in N_SAMPLES]
    return [(SCENE_STREAM,), (REFERENCE_STREAM,), (EPISODE_STREAM,), (DENSE_STREAM,),
            (STEP_STREAM,), *per_np]


def test_no_two_streams_share_a_pool_or_a_generator_seed():
    seen: dict[tuple[int, ...], tuple] = {}
    roles = _roles()
    for seed in (60606, 70707):  # the calibration and validation seeds, both kinds each
        for kind in ("calibration", "validation"):
            spec = make_spec(150, list(N_SAMPLES), seed=seed, kind=kind, dense_check=0.0)
            for index in range(150):
                for role in roles:
                    ss = spec.seed_sequence(index, *role)
                    where = (seed, kind, index, role)
                    for key in (("pool", *ss.pool.tolist()),
                                ("seed", *ss.generate_state(4, np.uint64).tolist())):
                        assert key not in seen, f"{where} repeats {seen[key]}"
                        seen[key] = where
    assert len(seen) == 2 * 2 * 2 * 150 * len(roles)


def test_percentile_stream_is_the_documented_seed_sequence():
    """Validation environment j's controller stream for N_p is
    SeedSequence(seed, spawn_key=(2**31, j, 3, N_p)) and draws what that sequence draws."""
    spec = make_spec(10, 300, seed=70707, kind="validation", dense_check=0.0)
    mine = spec.generator(7, PERCENTILE_STREAM, 300).random(5)
    ref = np.random.default_rng(np.random.SeedSequence(70707, spawn_key=(2**31, 7, 3, 300)))
    assert mine.tolist() == ref.random(5).tolist()
