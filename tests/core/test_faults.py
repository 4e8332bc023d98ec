"""Check before working (issue 25, findings 4-9): seeds in range, sizes up front, family errors
and SystemExit as one line, one run per output folder and checkpoint, certificates of one run,
the all-zero-gaps plot, atomic writes that leave nothing half-written."""

from __future__ import annotations

import errno
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from _security_certs import make_certificate, write

from nmpc_gap.calibration.files import FileLock, RunLockedError, write_text_atomic
from nmpc_gap.commands.main import main

QUICK = ["--samples", "50", "--reference-samples", "100", "--top-k", "1", "--dense-check", "0",
         "--workers", "1", "--no-progress"]


def _one_line(capsys, command: str, name: str) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"nmpc-gap {command}: error: {name}"), err
    return lines[0]


@pytest.mark.parametrize("extra", [[], ["--resume"]])
def test_a_seed_out_of_range_is_refused_in_under_a_second(tmp_path, capsys, extra):
    for seed in (str(2**63), "-1", str(10**30)):
        t0 = time.perf_counter()
        assert main(["calibrate", "--environments", "1", *QUICK, "--seed", seed, "--out",
                     str(tmp_path / "c"), *extra]) == 2
        assert time.perf_counter() - t0 < 1.0
        assert "[0, 2**63)" in _one_line(capsys, "calibrate", "--seed")
    assert not (tmp_path / "c").exists()


def test_the_api_refuses_a_seed_out_of_range():
    from nmpc_gap.calibration.spec import make_spec

    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63\)"):
        make_spec(1, 50, seed=2**63)
    assert make_spec(1, 50, seed=2**63 - 1).seed == 2**63 - 1


def test_validate_refuses_a_seed_out_of_range(tmp_path, capsys):
    path = write(tmp_path / "c", make_certificate().to_dict())
    assert main(["validate", str(path), "--environments", "1", "--seed", str(2**63),
                 "--workers", "1", "--no-progress"]) == 2
    _one_line(capsys, "validate", "--seed")


def test_huge_counts_are_refused_before_anything_is_allocated(tmp_path, capsys):
    t0 = time.perf_counter()
    assert main(["calibrate", "--environments", str(10**9), *QUICK, "--out",
                 str(tmp_path / "c")]) == 2
    assert "use at most" in _one_line(capsys, "calibrate", "--environments")
    assert main(["simulate", "--episodes", str(10**12), "--no-progress"]) == 2
    _one_line(capsys, "simulate", "--episodes")
    path = write(tmp_path / "v", make_certificate().to_dict())
    assert main(["validate", str(path), "--environments", str(10**9), "--workers", "1"]) == 2
    _one_line(capsys, "validate", "--environments")
    assert time.perf_counter() - t0 < 3.0
    assert not (tmp_path / "c").exists()


FAMILIES = {
    "fam_syntax": "def broken(:\n",
    "fam_raises": "raise RuntimeError('fails on import')\n",
    "fam_identity": """
        from nmpc_gap.families import DoubleIntegratorObstacles
        class F(DoubleIntegratorObstacles):
            def identity(self):
                raise RuntimeError('identity fails')
        """,
    "fam_factory": """
        def F():
            raise KeyError('factory fails')
        """,
}


@pytest.mark.parametrize("module", sorted(FAMILIES))
def test_family_import_factory_and_identity_errors_are_one_line(module, tmp_path, capsys,
                                                               monkeypatch):
    (tmp_path / f"{module}.py").write_text(textwrap.dedent(FAMILIES[module]))
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    assert main(["calibrate", "--environments", "1", *QUICK, "--family", f"{module}:F",
                 "--out", str(out)]) == 2
    _one_line(capsys, "calibrate", f"--family {module}:F")
    assert not out.exists()


def test_a_family_calling_sys_exit_is_reported_in_one_line(tmp_path, capsys, monkeypatch):
    (tmp_path / "fam_exit.py").write_text(textwrap.dedent("""
        from nmpc_gap.families import DoubleIntegratorObstacles
        class F(DoubleIntegratorObstacles):
            def sample(self, rng):
                raise SystemExit(3)
        """))
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["calibrate", "--environments", "1", *QUICK, "--family", "fam_exit:F",
                 "--out", str(tmp_path / "out")]) == 2
    assert "SystemExit(3)" in _one_line(capsys, "calibrate", "the run was ended by SystemExit")


def test_gif_options_without_gif_are_refused(capsys):
    for flag in (["--gif-episode", "0"], ["--gif-every", "5"], ["--gif-max-frames", "10"]):
        assert main(["simulate", "--episodes", "1", "--no-progress", *flag]) == 2
        assert "needs --gif" in _one_line(capsys, "simulate", flag[0])


def _hold_lock(path: Path) -> subprocess.Popen:
    """Another process holding the lock ``path`` until killed."""
    code = ("import sys, time\nfrom nmpc_gap.calibration.files import FileLock\n"
            f"lock = FileLock({str(path)!r}, 'x')\nprint('held', flush=True)\ntime.sleep(60)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_run_into_one_out_is_refused_in_one_line(tmp_path, capsys):
    from nmpc_gap.commands.guard import LOCK_NAME

    out = tmp_path / "out"
    out.mkdir()
    holder = _hold_lock(out / LOCK_NAME)
    try:
        assert main(["calibrate", "--environments", "1", *QUICK, "--out", str(out)]) == 2
        line = _one_line(capsys, "calibrate", "--out")
        assert f"in use by another nmpc-gap run (pid {holder.pid}" in line
        assert not (out / "checkpoint.jsonl").exists()  # nothing of the first run touched
    finally:
        holder.kill()
        holder.wait()


def test_a_second_run_on_one_checkpoint_is_refused(tmp_path):
    from nmpc_gap.calibration import run_calibration
    from nmpc_gap.calibration.checkpoint import lock_path

    ckpt = tmp_path / "ckpt.jsonl"
    ckpt.write_text("first run's\n")
    holder = _hold_lock(lock_path(ckpt))
    try:
        with pytest.raises(RunLockedError, match="checkpoint .* is in use"):
            run_calibration(1, 50, 0.1, checkpoint=ckpt, resume=False, progress=False)
        assert ckpt.read_text() == "first run's\n"  # not deleted by the refused run
    finally:
        holder.kill()
        holder.wait()


def test_a_lock_is_released_and_taken_over_within_one_process(tmp_path):
    first = FileLock(tmp_path / "l", "x")
    second = FileLock(tmp_path / "l", "x")  # a resume after a run that raised
    first.release()
    second.release()
    code = ("from nmpc_gap.calibration.files import FileLock\n"
            f"FileLock({str(tmp_path / 'l')!r}, 'x')\nprint('ok')")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True,
                          text=True).stdout.strip() == "ok"


def test_certificates_of_different_runs_are_not_validated_together(tmp_path):
    from nmpc_gap.calibration import validate_many

    a, b = make_certificate(seed=0), make_certificate(seed=1)
    with pytest.raises(ValueError, match="both for N_p = 300"):
        validate_many([a, b], 1, progress=False, workers=1)
    c = make_certificate(seed=1, n_samples=200)
    with pytest.raises(ValueError, match="certificate 2 .*seed 1.* is not from the run of "
                                         "certificate 1 .seed 0"):
        validate_many([a, c], 1, progress=False, workers=1)


def test_a_failed_atomic_write_leaves_no_tmp_and_names_the_file(tmp_path, monkeypatch):
    target = tmp_path / "certificate.json"

    def full(self, *args, **kwargs):
        Path.open(self, "w").close()  # a 0-byte file, as ENOSPC leaves it
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(OSError, match="No space left on device .writing certificate.json") \
            as info:
        write_text_atomic(target, "{}")
    assert info.value.filename == str(target)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OSError, match="No space left on device .writing c.json") as info:
        make_certificate().to_json(tmp_path / "c.json")
    assert info.value.filename == str(tmp_path / "c.json") and list(tmp_path.iterdir()) == []


def test_sigterm_exits_143_after_the_interrupt_path():
    from nmpc_gap.calibration.executors import Terminated
    from nmpc_gap.commands import main as main_module

    def raises(args):
        raise Terminated(15)

    parser = main_module.build_parser()
    args = parser.parse_args(["bench", "core"])
    args.func = raises
    monkey = pytest.MonkeyPatch()
    monkey.setattr(main_module, "build_parser", lambda: _Fixed(parser, args))
    try:
        assert main_module.main(["bench", "core"]) == 143
    finally:
        monkey.undo()


class _Fixed:
    def __init__(self, parser, args):
        self.parser, self.args = parser, args

    def parse_args(self, argv):
        return self.args

    def print_help(self):  # pragma: no cover - not reached
        self.parser.print_help()


@pytest.mark.slow
def test_all_zero_gaps_are_plotted(tmp_path, capsys):
    """``calibrate --environments 1 --seed 4`` gives gap 0: the plots must not crash (they ended
    the run with "Geometric sequence cannot include zero" after the certificate was written)."""
    out = tmp_path / "out"
    assert main(["calibrate", "--environments", "1", "--seed", "4", "--workers", "1",
                 "--no-progress", "--out", str(out)]) == 0
    assert (out / "calibration_summary.png").stat().st_size > 0



def test_a_failed_checkpoint_append_names_the_checkpoint(tmp_path, monkeypatch):
    from nmpc_gap.calibration import checkpoint as checkpoint_module
    from nmpc_gap.calibration.checkpoint import Checkpoint

    ckpt = Checkpoint(tmp_path / "c.jsonl", {"run": 1}, 2)

    def full(fd, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint_module.os, "write", full)
    with pytest.raises(OSError, match="No space left on device .appending") as info:
        ckpt.append([{"index": 0, "ok": True}])
    assert info.value.filename == str(tmp_path / "c.jsonl")
