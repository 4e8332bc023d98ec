import subprocess
import sys

import pytest

from nmpc_gap.commands.main import main


def test_plan_sample_size(capsys):
    assert main(["plan", "--epsilon", "0.01", "--confidence", "0.99"]) == 0
    assert "samples needed: 459" in capsys.readouterr().out


def test_plan_with_samples(capsys):
    assert main(["plan", "--samples", "300", "--epsilon", "0.01", "--confidence", "0.95"]) == 0
    out = capsys.readouterr().out
    assert "0.950959" in out and "epsilon certified by 300 samples" in out


def test_plan_bad_input_exit_code(capsys):
    assert main(["plan", "--epsilon", "1.5", "--confidence", "0.9"]) == 2
    assert "epsilon must be in (0, 1], got 1.5" in capsys.readouterr().err
    assert main(["plan"]) == 2


def test_plan_tiny_epsilon_answers_at_once():
    """``plan --epsilon 1e-50`` never returned (one-sample steps from the closed form)."""
    try:
        out = subprocess.run(
            [sys.executable, "-m", "nmpc_gap", "plan", "--epsilon", "1e-50", "--confidence",
             "0.99"], capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("nmpc-gap plan --epsilon 1e-50 did not answer within 60 s")
    assert out.returncode == 0, out.stderr
    assert "samples needed: 460517018598809" in out.stdout  # 4.6e50, all 51 digits
    assert "achieved confidence=0.990000" in out.stdout


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--samples", "0", "--epsilon", "0.1"], "--samples must be >= 1, got 0"),
        (["--epsilon", "0.1", "--confidence", "0.9", "--rank", "0"], "--rank must be >= 1, got 0"),
        (["--samples", "3", "--rank", "5", "--epsilon", "0.1"],
         "--rank must be <= --samples, got --rank 5 with --samples 3"),
        (["--epsilon", "0.1", "--confidence", "1.0"], "--confidence must be in (0, 1), got 1.0"),
        (["--epsilon", "nan", "--confidence", "0.9"], "--epsilon must be in (0, 1], got nan"),
    ],
)
def test_plan_names_the_bad_flag(argv, message, capsys):
    assert main(["plan", *argv]) == 2
    assert message in capsys.readouterr().err


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_python_dash_m():
    out = subprocess.run(
        [sys.executable, "-m", "nmpc_gap", "plan", "--epsilon", "0.1083", "--confidence", "0.999"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "samples needed: 61" in out.stdout


@pytest.mark.parametrize("flag", ["--version"])
def test_version(flag, capsys):
    with pytest.raises(SystemExit):
        main([flag])
    assert "nmpc-gap" in capsys.readouterr().out


def test_bench_core_quick_runs_and_reports_its_floor():
    from nmpc_gap.bench import core as bench_core

    res = bench_core.run(quick=True, repeats=100, batch_trials=4, batch_repeats=20)
    for mode in ("single", "batched"):
        assert res[f"{mode}_trial_ms"] > 0 and res[f"{mode}_fixed_evals_ms"] > 0
        assert res[f"{mode}_ratio"] == pytest.approx(
            res[f"{mode}_trial_ms"] / res[f"{mode}_evals_ms"])
    md = bench_core.report(res)
    assert "| single call (`certified_minimize`) |" in md and "samples just drawn" in md
    assert "two calls" in md and res["two_calls_ratio"] > 0
    assert "timed inside the trial" in md
    assert 0 < res["in_situ_library_ms"] < res["in_situ_trial_ms"]


def test_bench_takes_a_seed_and_refuses_a_negative_one(capsys):
    assert main(["bench", "core", "--seed", "-1"]) == 2
    assert "--seed must be a non-negative integer, got -1" in capsys.readouterr().err


def test_bench_passes_the_seed_to_the_benchmark(monkeypatch, capsys):
    from nmpc_gap.bench import core as bench_core

    seen = {}

    def fake_run(*, quick, seed):
        seen.update(quick=quick, seed=seed)
        return {"n": 1}

    monkeypatch.setattr(bench_core, "run", fake_run)
    monkeypatch.setattr(bench_core, "report", lambda res: f"report of {res['seed']}")
    assert main(["bench", "core", "--quick", "--seed", "7"]) == 0
    assert seen == {"quick": True, "seed": 7}
    out = capsys.readouterr().out
    assert "report of 7" in out and "`nmpc-gap bench core --seed 7`" in out
