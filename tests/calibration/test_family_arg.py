"""``--family module:attribute``: found in the current folder as ``python -m`` would, and every
way loading it can fail is one line naming ``--family`` (issue 27 finding 1, issue 25 finding 8).
"""

from __future__ import annotations

import argparse
import sys
import textwrap
import uuid

import pytest

from nmpc_gap.commands.family_arg import family_from_args
from nmpc_gap.commands.main import build_parser, main

GOOD = """
    import numpy as np
    from nmpc_gap.certify.spaces import Box


    class Problem:
        space = Box([-1.0], [1.0])

        def cost(self, Z):
            return (np.asarray(Z)[:, 0] - 0.3) ** 2


    class Fam:
        name = "toy-{tag}"
        units = "J"

        def sample(self, rng):
            return Problem()
"""


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """An empty working folder, with ``sys.path`` restored afterwards."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    return tmp_path


def _module(folder, body: str) -> str:
    """A module of a fresh name (no clash in ``sys.modules``) in ``folder``; its name."""
    name = f"fam_{uuid.uuid4().hex[:10]}"
    (folder / f"{name}.py").write_text(textwrap.dedent(body))
    return name


def _load(text: str):
    return family_from_args(argparse.Namespace(family=text))


def test_a_module_in_the_current_folder_is_found(folder):
    name = _module(folder, GOOD.format(tag="a"))
    family = _load(f"{name}:Fam")
    assert family.name == "toy-a" and family.units == "J"
    assert sys.path[0] == str(folder)


def test_help_says_the_current_folder_is_searched():
    parser = build_parser()
    for command in ("calibrate", "validate"):
        sub = parser._subparsers._group_actions[0].choices[command]
        text = " ".join(sub.format_help().split())
        assert "current folder first" in text and "python -m" in text, command


@pytest.mark.parametrize("body, needle", [
    (None, "no module named"),
    ("def broken(:\n    pass\n", "SyntaxError"),
    ("raise RuntimeError('no licence\\nfor this')\n", "raised RuntimeError: no licence for this"),
    ("import not_installed_xyz_27\n", "needs the module 'not_installed_xyz_27'"),
    ("class Fam:\n    def __init__(self):\n        1 / 0\n",
     "making the family raised ZeroDivisionError"),
    (GOOD.format(tag="b") + "\n        def identity(self):\n            raise KeyError('k')\n",
     "identity() raised KeyError"),
    (GOOD.format(tag="c") + "\n        def configuration(self):\n            return 3\n",
     "configuration() raised TypeError"),
], ids=["missing", "syntax", "raises", "dependency", "factory", "identity", "configuration"])
def test_a_family_that_cannot_load_is_one_line(folder, capsys, body, needle):
    name = f"absent_{uuid.uuid4().hex[:8]}" if body is None else _module(folder, body)
    rc = main(["calibrate", "--family", f"{name}:Fam", "--environments", "2", "--out",
               str(folder / "out"), "--workers", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("nmpc-gap calibrate: error: --family") and needle in lines[0], err
    if body is None:
        assert f"sys.path[0] = {folder}" in lines[0]
    assert not (folder / "out").exists()  # refused before anything is written
