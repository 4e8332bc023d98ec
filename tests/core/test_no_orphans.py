"""No orphans (issue 25, finding 3): SIGTERM or SIGKILL of a pool calibration leaves no worker
alive 10 s later (a signal handler shuts the pool down; PR_SET_PDEATHSIG and a parent-pid
watchdog end the workers of a killed parent)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="reads /proc to find the workers")


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_killing_a_pool_calibration_leaves_no_worker(tmp_path, sig):
    argv = [sys.executable, "-m", "nmpc_gap", "calibrate", "--environments", "200",
            "--samples", "50", "--reference-samples", "100", "--top-k", "1", "--dense-check",
            "0", "--workers", "2", "--batch-size", "1", "--no-progress", "--out",
            str(tmp_path / "out")]
    parent = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              start_new_session=True)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 30
        while len(workers) < 2 and time.monotonic() < deadline and parent.poll() is None:
            time.sleep(0.2)
            workers = _children(parent.pid)
        assert len(workers) == 2, f"the pool did not start: {workers}"
        os.kill(parent.pid, sig)
        parent.wait(10)
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        alive = [w for w in workers if _alive(w)]
        assert not alive, f"workers {alive} outlived their parent by 10 s"
        if sig == signal.SIGTERM:  # handled like Ctrl-C: one line, exit 143
            assert parent.returncode == 143
            assert "interrupted" in parent.stderr.read().decode()
    finally:
        for pid in [parent.pid, *workers]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        parent.wait()
