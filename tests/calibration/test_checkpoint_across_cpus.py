"""``--resume`` accepts a checkpoint written on another CPU: its spot check compares recomputed
floats within ``SPOT_RTOL`` / ``SPOT_ATOL`` (everything else exactly), so last-bit differences of
numpy's SIMD kernels do not refuse it, while an edit that matters still does."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from conftest import FAST_DENSE, FAST_REFERENCE

from nmpc_gap.calibration import CheckpointError, run_calibration
from nmpc_gap.calibration.checkpoint import (
    SPOT_ATOL,
    SPOT_RTOL,
    canonical_json,
    differing_fields,
    line_digest,
)

R, N_P, SEED = 3, 50, 7
KW = {"reference": FAST_REFERENCE, "dense_check": FAST_DENSE, "progress": False, "seed": SEED}


def _dispatch_cut() -> str:
    """Every SIMD feature above numpy's baseline that this machine has (empty if none)."""
    try:
        from numpy._core import _multiarray_umath as m
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as m
    return " ".join(f for f in m.__cpu_dispatch__ if m.__cpu_features__.get(f))


def _move_floats(value, step):
    """``value`` with every float (not the integers, strings, booleans) passed to ``step``."""
    if isinstance(value, dict):
        return {k: _move_floats(v, step) for k, v in value.items()}
    if isinstance(value, list):
        return [_move_floats(v, step) for v in value]
    return step(value) if isinstance(value, float) else value


def _rewrite(path: Path, step) -> None:
    """Apply ``step`` to every recorded float except ``seconds`` and re-hash the chain."""
    lines = path.read_text().splitlines()
    previous = json.loads(lines[0])["key_hash"]
    out = [lines[0]]
    for line in lines[1:]:
        entry = json.loads(line)
        entry["records"] = [{k: v if k == "seconds" else _move_floats(v, step)
                             for k, v in rec.items()} for rec in entry["records"]]
        entry["sha256"] = line_digest(previous, entry["indices"], entry["records"])
        previous = entry["sha256"]
        out.append(canonical_json(entry))
    path.write_text("\n".join(out) + "\n")


def test_differing_fields_tolerates_floats_only():
    old = {"gap": [0.25, 0.0], "n": 12, "source": ["rim"], "ok": True, "x": [[1.0, -2.0]]}
    assert differing_fields(old, old) == []
    near = {**old, "gap": [0.25 * (1 + SPOT_RTOL / 2), SPOT_ATOL / 2], "x": [[1.0, -2.0 + 1e-15]]}
    assert differing_fields(old, near) == []
    assert differing_fields(old, {**old, "gap": [0.25 * (1 + 3 * SPOT_RTOL), 0.0]}) == ["gap"]
    assert differing_fields(old, {**old, "gap": [0.25, 2 * SPOT_ATOL]}) == ["gap"]
    assert differing_fields(old, {**old, "n": 13}) == ["n"]
    assert differing_fields(old, {**old, "source": ["local"]}) == ["source"]
    assert differing_fields(old, {**old, "ok": 1}) == ["ok"]
    assert differing_fields(old, {**old, "gap": [0.25]}) == ["gap"]
    assert differing_fields(old, {k: v for k, v in old.items() if k != "n"}) == ["n"]


def test_a_checkpoint_off_by_a_few_ulp_resumes_and_an_edit_does_not(tmp_path):
    """Every float moved by 4 ulp (what another CPU's rounding does) is accepted; every float
    moved by 1e-6 relative (rehashed, as a forger would) is refused."""
    ckpt = tmp_path / "checkpoint.jsonl"
    run_calibration(R, N_P, 0.01, checkpoint=ckpt, **KW)
    _rewrite(ckpt, lambda v: v + 4 * math.ulp(v))
    resumed = run_calibration(R, N_P, 0.01, checkpoint=ckpt, **KW)
    assert resumed.timing["environments_resumed"] == R
    _rewrite(ckpt, lambda v: v * (1 + 1e-6) + 1e-9)
    with pytest.raises(CheckpointError, match=r"spot check failed: .* beyond rtol=1e-09"):
        run_calibration(R, N_P, 0.01, checkpoint=ckpt, **KW)


def test_a_checkpoint_written_with_the_dispatch_cut_resumes_at_full_dispatch(tmp_path):
    """Written in a subprocess with numpy's SIMD dispatch cut to the baseline
    (``NPY_DISABLE_CPU_FEATURES``), resumed here at full dispatch: the spot check recomputes
    three environments and accepts the records."""
    ckpt = tmp_path / "checkpoint.jsonl"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from conftest import FAST_DENSE, FAST_REFERENCE
        from nmpc_gap.calibration import run_calibration
        run_calibration({R}, {N_P}, 0.01, reference=FAST_REFERENCE, dense_check=FAST_DENSE,
                        progress=False, seed={SEED}, checkpoint=sys.argv[1])
        """)
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": _dispatch_cut()}
    out = subprocess.run([sys.executable, "-c", script, str(ckpt)], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    resumed = run_calibration(R, N_P, 0.01, checkpoint=ckpt, **KW)
    assert resumed.timing["environments_resumed"] == R
    assert resumed.gaps().shape == (1, R)
