"""User errors at the command line: one line naming the argument, exit 2, nothing touched.

Each case is a mistake a user makes (a path that is a file, under a file, read-only, a
directory, unreadable, binary; a sample count that cannot fit in memory; a scheduler address
where no scheduler answers; an epsilon that certifies nothing; a bad worker count next to an
existing checkpoint). The read-only and unreadable cases run the CLI as an unprivileged user
when the tests run as root (root may write and read anything).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from nmpc_gap import CertificateError, RepeatedGapCertificate
from nmpc_gap.commands import checks
from nmpc_gap.commands.main import main

CALIBRATE = ["calibrate", "--environments", "2", "--samples", "50", "--reference-samples", "100",
             "--top-k", "1", "--dense-check", "0", "--workers", "1", "--no-progress"]
SIMULATE = ["simulate", "--episodes", "1", "--max-steps", "2", "--no-progress"]


def _one_line_error(capsys: pytest.CaptureFixture[str], command: str, name: str) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"nmpc-gap {command}: error: {name}"), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    p = tmp_path / "a_file"
    p.write_text("keep me")
    return p


# ----------------------------------------------------------------------------- output paths
OUT_COMMANDS = {
    "calibrate": CALIBRATE,
    "validate": ["validate", "CERT", "--environments", "2", "--workers", "1", "--no-progress"],
    "reproduce": ["reproduce", "tsp", "--quick", "--no-progress"],
}


@pytest.mark.parametrize("command", sorted(OUT_COMMANDS))
@pytest.mark.parametrize("where", ["file", "under_file"])
def test_out_that_is_a_file_or_under_one_is_named(command, where, a_file, tmp_path, capsys):
    argv = list(OUT_COMMANDS[command])
    if "CERT" in argv:
        cert = tmp_path / "cert.json"
        cert.write_text("{}")
        argv[argv.index("CERT")] = str(cert)
    out = a_file if where == "file" else a_file / "sub"
    assert main([*argv, "--out", str(out)]) == 2
    line = _one_line_error(capsys, command, "--out: not a directory")
    assert str(out) in line
    assert a_file.read_text() == "keep me"


def test_json_and_gif_under_a_file_or_a_directory_are_named(a_file, tmp_path, capsys):
    for flag, path in (("--json", a_file / "x.json"), ("--gif", a_file / "x.gif"),
                       ("--json", tmp_path)):
        assert main([*SIMULATE, flag, str(path)]) == 2
        line = _one_line_error(capsys, "simulate", flag)
        assert str(path) in line
    # bench refuses before it spends minutes timing
    t0 = time.perf_counter()
    assert main(["bench", "core", "--quick", "--json", str(a_file / "x.json")]) == 2
    assert time.perf_counter() - t0 < 5
    _one_line_error(capsys, "bench", "--json")


def test_certificate_that_is_missing_a_directory_or_binary_is_named(tmp_path, capsys):
    binary = tmp_path / "binary.json"
    binary.write_bytes(bytes(range(256)) * 4)
    for path, what in ((tmp_path / "none.json", "no such file"),
                       (tmp_path, "is a directory")):
        assert main([*SIMULATE, "--certificate", str(path)]) == 2
        assert what in _one_line_error(capsys, "simulate", "--certificate")
        assert main(["validate", str(path), "--out", str(tmp_path / "v")]) == 2
        assert what in _one_line_error(capsys, "validate", "CERT")
    assert main([*SIMULATE, "--certificate", str(binary)]) == 2
    assert str(binary) in _one_line_error(capsys, "simulate", "")
    assert not (tmp_path / "v").exists()


@contextlib.contextmanager
def _shared_dir() -> Iterator[Path]:
    """A directory an unprivileged user can enter (pytest's tmp_path is private to root)."""
    d = Path(tempfile.mkdtemp(prefix="nmpc-gap-cli-errors-"))
    try:
        d.chmod(0o755)
        yield d
    finally:
        for p in d.rglob("*"):  # not the hard links: their modes are the originals'
            if p.is_symlink():
                continue
            if p.is_dir():
                p.chmod(0o755)
            elif p.stat().st_nlink == 1:
                p.chmod(0o644)
        shutil.rmtree(d)


def _world_readable(path: Path) -> bool:
    """Every folder above ``path`` lets others through and ``path`` lets them read."""
    path = path.resolve()
    return all(p.stat().st_mode & 0o001 for p in path.parents) and bool(
        path.stat().st_mode & (0o005 if path.is_dir() else 0o004))


def _hardlink_tree(src: Path, dst: Path) -> None:
    """``src`` as hard links under ``dst`` (no copy of the data; the files keep their modes);
    setuptools' editable-install hooks, which point back into the clone, are left out."""
    def link(s: str, d: str) -> None:
        os.link(s, d)

    shutil.copytree(src, dst, copy_function=link, symlinks=True,
                    ignore=shutil.ignore_patterns("__editable__*", "__pycache__"))
    for p in [dst, *dst.rglob("*")]:
        if p.is_dir() and not p.is_symlink():
            p.chmod(0o755)


def _readable_install(d: Path) -> list[str]:
    """How user nobody runs this package's CLI from ``d``, wherever the clone sits.

    The package (its sources, as imported here: an editable install maps subpackages to other
    folders) is copied into ``d/pkg``; every site folder on ``sys.path`` that others cannot
    read (a ``.venv`` inside a 0700 clone) is hard-linked into ``d``. Skips, naming the folder,
    when that cannot be done (hard links across file systems).
    """
    import nmpc_gap.calibration
    import nmpc_gap.commands.main
    import nmpc_gap.envs  # noqa: F401

    pkg = d / "pkg"
    for name, module in sorted(sys.modules.items()):
        if (name == "nmpc_gap" or name.startswith("nmpc_gap.")) and hasattr(module, "__path__"):
            dest = pkg.joinpath(*name.split("."))
            if not dest.exists():
                shutil.copytree(Path(list(module.__path__)[0]), dest,
                                ignore=shutil.ignore_patterns("__pycache__"))
    stdlib = Path(os.__file__).resolve().parent
    sites: list[str] = []
    for i, entry in enumerate(sys.path):
        path = Path(entry or ".").resolve()
        if not path.is_dir() or path == stdlib or stdlib in path.parents and (
                "site-packages" not in path.parts):
            continue
        if (path / "nmpc_gap").is_dir() and path == Path(__file__).resolve().parents[2]:
            continue  # the clone itself: the package is in d/pkg
        if _world_readable(path):
            sites.append(str(path))
            continue
        try:
            _hardlink_tree(path, d / f"site{i}")
        except OSError as exc:
            pytest.skip(f"{path} cannot be read by user nobody, nor hard-linked into {d}: {exc}")
        sites.append(str(d / f"site{i}"))
    for p in [pkg, *pkg.rglob("*")]:
        p.chmod(0o755 if p.is_dir() else 0o644)
    boot = ("import runpy, site, sys\n"
            f"for p in {sites!r}:\n    site.addsitedir(p)\n"
            f"sys.path.insert(0, {str(pkg)!r})\n"
            "sys.argv[0] = 'nmpc-gap'\n"
            "runpy.run_module('nmpc_gap', run_name='__main__', alter_sys=True)\n")
    (d / "boot.py").write_text(boot)
    (d / "boot.py").chmod(0o644)
    return [os.path.realpath(sys.executable), "-s", str(d / "boot.py")]


def _cli_without_privileges(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """``nmpc-gap ARGV`` as user nobody when we are root (with ``setpriv``), from a copy of the
    package in ``cwd`` (see :func:`_readable_install`)."""
    cmd = [*_readable_install(cwd), *argv] if not (cwd / "boot.py").exists() else [
        os.path.realpath(sys.executable), "-s", str(cwd / "boot.py"), *argv]
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root without setpriv: permissions cannot be tested")
        cmd = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups", *cmd]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cwd / "numba")}
    env.pop("PYTHONPATH", None)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=cwd, env=env)


def test_read_only_out_and_unreadable_certificate_are_named():
    with _shared_dir() as d:
        ro = d / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        secret = d / "secret.json"
        secret.write_text("{}")
        secret.chmod(0o000)
        cases = [
            ([*CALIBRATE, "--out", str(ro / "x")], "calibrate", "--out: not writable"),
            (["reproduce", "tsp", "--quick", "--out", str(ro)], "reproduce",
             "--out: not writable"),
            ([*SIMULATE, "--json", str(ro / "s.json")], "simulate", "--json: cannot write"),
            ([*SIMULATE, "--certificate", str(secret)], "simulate", "--certificate: not readable"),
            (["validate", str(secret), "--out", str(d / "v")], "validate", "CERT: not readable"),
        ]
        for argv, command, message in cases:
            res = _cli_without_privileges(argv, d)
            lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
            assert res.returncode == 2, res.stderr
            assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
            assert lines[0].startswith(f"nmpc-gap {command}: error: {message}"), res.stderr
        assert list(ro.iterdir()) == [] and not (d / "v").exists()


# ----------------------------------------------------------------------------- sizes, epsilon
def test_samples_that_cannot_fit_in_memory_are_refused(capsys, monkeypatch):
    assert main([*SIMULATE, "--samples", str(10**12)]) == 2
    assert "1000000000000 samples need" in _one_line_error(capsys, "simulate", "--samples")
    assert main([*CALIBRATE[:3], "--samples", str(10**12), "--out", "never"]) == 2
    _one_line_error(capsys, "calibrate", "--samples")
    assert not Path("never").exists()
    # the limit is a quarter of the machine's memory
    monkeypatch.setattr(checks, "physical_memory", lambda: 4 * checks.sampling_bytes(1000, 5))
    assert checks.check_samples_fit("--samples", 1000, 5) == 1000
    with pytest.raises(ValueError, match="--samples: 1001 samples .* use at most 1000"):
        checks.check_samples_fit("--samples", 1001, 5)


@pytest.mark.parametrize("epsilon", ["1.0", "1", "0", "-0.5", "nan", "inf"])
def test_epsilon_outside_the_open_unit_interval_is_refused(epsilon, tmp_path, capsys):
    assert main([*CALIBRATE, "--epsilon", epsilon, "--out", str(tmp_path / "c")]) == 2
    assert "must be in (0, 1)" in _one_line_error(capsys, "calibrate", "--epsilon")
    assert not (tmp_path / "c").exists()


# ----------------------------------------------------------------------------- checkpoints
@pytest.mark.parametrize("bad", [["--workers", "0"], ["--workers", "-2"],
                                 ["--batch-size", "0"]])
def test_bad_arguments_leave_an_existing_checkpoint_byte_identical(bad, tmp_path, capsys):
    out = tmp_path / "cal"
    out.mkdir()
    for name, command, argv in (
        ("checkpoint.jsonl", "calibrate", [*CALIBRATE[:-3], "--no-progress"]),
        ("validation_checkpoint.jsonl", "validate",
         ["validate", str(out / "certificate_np50.json"), "--environments", "2",
          "--no-progress"]),
    ):
        (out / "certificate_np50.json").write_text("{}")
        ckpt = out / name
        ckpt.write_bytes(b'{"kind": "a checkpoint"}\n{"indices": [0]}\n')
        before = ckpt.read_bytes()
        assert main([*argv, *bad, "--out", str(out)]) == 2
        _one_line_error(capsys, command, bad[0])
        assert ckpt.read_bytes() == before


def test_dying_workers_stop_the_run_with_one_line_that_says_resume(tmp_path, capsys,
                                                                   monkeypatch):
    from nmpc_gap.calibration import driver
    from nmpc_gap.calibration.executors import WorkerCrashError

    def crashes(*args, **kwargs):
        raise WorkerCrashError("a worker process died 3 times (...); 1/2 environments "
                               "finished, kept in the checkpoint X: run the same command with "
                               "--resume (API: resume=True) to continue")

    monkeypatch.setattr(driver, "run_calibration", crashes)
    assert main([*CALIBRATE, "--out", str(tmp_path / "c")]) == 1
    assert "--resume" in _one_line_error(capsys, "calibrate", "a worker process died")


# ----------------------------------------------------------------------------- schedulers
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _tcp_server(reply: bytes | None, *, lifetime: float = 30.0) -> Iterator[str]:
    """A local server answering every connection with ``reply`` (None: silence), until the
    block ends or ``lifetime`` seconds have passed."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    srv.settimeout(0.2)
    stop = threading.Event()
    conns: list[socket.socket] = []

    def serve() -> None:
        end = time.monotonic() + lifetime
        while not stop.is_set() and time.monotonic() < end:
            try:
                conn, _ = srv.accept()
            except OSError:
                continue
            conns.append(conn)
            with contextlib.suppress(OSError):
                if reply is not None:
                    conn.sendall(reply)
        for c in conns:
            c.close()
        srv.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(5)


HTTP_REPLY = b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n"


def _calibrate_on(address: str, out: Path) -> list[str]:
    return [*CALIBRATE[:-3], "--no-progress", "--scheduler", address, "--out", str(out)]


def test_scheduler_nobody_listens_on_is_named_within_the_timeout(tmp_path, capsys,
                                                                 monkeypatch):
    pytest.importorskip("dask.distributed")
    from nmpc_gap.commands import calibrate

    assert calibrate.SCHEDULER_TIMEOUT <= 10
    monkeypatch.setattr(calibrate, "SCHEDULER_TIMEOUT", 1.0)
    address = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.perf_counter()
    assert main(_calibrate_on(address, tmp_path / "c")) == 2
    assert time.perf_counter() - t0 < 5
    assert address in _one_line_error(capsys, "calibrate", "--scheduler")
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("reply", [HTTP_REPLY, b"\xff" * 64, None],
                         ids=["http-proxy", "binary", "silent"])
def test_scheduler_address_answered_by_another_server_is_named(reply, tmp_path, capsys,
                                                              monkeypatch):
    pytest.importorskip("dask.distributed")
    from nmpc_gap.commands import calibrate

    monkeypatch.setattr(calibrate, "SCHEDULER_TIMEOUT", 1.0)
    with _tcp_server(reply) as address:
        t0 = time.perf_counter()
        assert main(_calibrate_on(address, tmp_path / "c")) == 2
        assert time.perf_counter() - t0 < 5
    line = _one_line_error(capsys, "calibrate", "--scheduler")
    assert f"no Dask scheduler answered at {address}" in line or \
        f"no Dask scheduler at {address}" in line
    assert not (tmp_path / "c").exists()


def test_dask_executor_reports_the_address(tmp_path):
    pytest.importorskip("dask.distributed")
    from nmpc_gap.calibration.executors import DaskExecutor

    with _tcp_server(HTTP_REPLY) as address, \
            pytest.raises(ConnectionError, match=f"no Dask scheduler at {address}"):
        DaskExecutor(address, timeout=1.0)
    with pytest.raises(ValueError, match="timeout"):
        DaskExecutor("tcp://127.0.0.1:1", timeout=0)


# ----------------------------------------------------------------------------- JSON sources
def _record() -> RepeatedGapCertificate:
    return RepeatedGapCertificate.from_gaps(np.linspace(0.0, 1.0, 50), 0.1)


def test_from_json_reads_a_file_whose_name_starts_with_a_brace(tmp_path, monkeypatch):
    cert = _record()
    monkeypatch.chdir(tmp_path)
    Path("{run}.json").write_text(cert.to_json())
    assert RepeatedGapCertificate.from_json("{run}.json") == cert
    assert RepeatedGapCertificate.from_json(Path("{run}.json")) == cert
    # text still loads, through from_json_text or (a str that names no file) from_json
    assert RepeatedGapCertificate.from_json_text(cert.to_json()) == cert
    assert RepeatedGapCertificate.from_json(cert.to_json()) == cert
    with pytest.raises(TypeError, match="text must be a str"):
        RepeatedGapCertificate.from_json_text(Path("{run}.json"))  # type: ignore[arg-type]


def test_from_json_names_the_file_it_cannot_read(tmp_path):
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\x80\x81" * 10)
    with pytest.raises(CertificateError, match=f"{binary} is not a JSON text file"):
        RepeatedGapCertificate.from_json(binary)
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(CertificateError, match=f"{broken} is not valid JSON"):
        RepeatedGapCertificate.from_json(broken)
    with pytest.raises(IsADirectoryError, match=str(tmp_path)):
        RepeatedGapCertificate.from_json(tmp_path)
    with pytest.raises(FileNotFoundError, match="none.json"):
        RepeatedGapCertificate.from_json(tmp_path / "none.json")


# ----------------------------------------------------------------------------- environment
def test_reset_options_that_are_not_a_dict_are_named():
    gym = pytest.importorskip("gymnasium")
    import nmpc_gap.envs  # noqa: F401 - registers the environment

    env = gym.make("nmpc_gap/UnicycleGrid-v0")
    with pytest.raises(TypeError, match=r"options must be a dict \(e.g. \{'scene': Scene\}\), "
                                        "got list"):
        env.reset(options=[1, 2])
    env.close()
