"""Installation and import hygiene, checked in fresh interpreters outside the repository."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("gymnasium", "casadi", "matplotlib")


def _run(code: str, cwd: Path, env: dict | None = None) -> str:
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, check=True
    ).stdout


def test_core_import_is_light(tmp_path):
    code = (
        "import sys, nmpc_gap\n"
        "from nmpc_gap import PercentileMPC, percentile_minimize, bound_gap\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    assert _run(code, tmp_path).strip() == "[]"


def test_plain_install_imports_all_three_packages(tmp_path):
    """`pip install .` (not editable) ships nmpc_gap, nmpc_gap.envs, nmpc_gap.calibration."""
    # build from a fresh copy: an in-tree build/ directory could hide a missing package
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    for name in ("nmpc_gap", "envs", "calibration"):
        shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    target = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(target),
            str(src),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    env = dict(os.environ, PYTHONPATH=str(target))
    code = (
        "import nmpc_gap, nmpc_gap.envs, nmpc_gap.calibration, pathlib\n"
        "p = pathlib.Path(nmpc_gap.__file__).parent\n"
        "envs_parent = pathlib.Path(nmpc_gap.envs.__file__).parent.parent\n"
        "print(p, (p / 'py.typed').exists(), envs_parent == p)\n"
        "import importlib.util as u\n"
        "print(u.find_spec('envs') is None, u.find_spec('calibration') is None)\n"
    )
    out = _run(code, tmp_path, env).split("\n")
    assert out[0].startswith(str(target)) and out[0].endswith("True True")
    assert out[1] == "True True"  # no top-level `envs` / `calibration` import names
    # every subpackage the source tree has is installed: the CLI and each command import
    cli = subprocess.run(
        [sys.executable, "-m", "nmpc_gap", "--help"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for command in ("plan", "simulate", "calibrate", "validate", "reproduce", "bench"):
        assert command in cli
    # package dir -> import path, as [tool.setuptools.package-dir] maps them
    roots = {"nmpc_gap": "nmpc_gap", "envs": "nmpc_gap/envs", "calibration": "nmpc_gap/calibration"}
    mapped = {
        (pre + "/" + p.parent.relative_to(REPO / top).as_posix()).rstrip("/.")
        for top, pre in roots.items()
        for p in (REPO / top).glob("**/__init__.py")
    }
    installed = {
        p.parent.relative_to(target).as_posix() for p in target.glob("nmpc_gap/**/__init__.py")
    }
    assert mapped <= installed, f"not installed: {sorted(mapped - installed)}"
