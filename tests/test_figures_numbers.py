"""The committed ``docs/figures`` agree with the code (issue 27 finding 4): their numbers
(``docs/figures/numbers.json``, written by ``nmpc-gap figures``) are recomputed for the same
seeds from the few environments they come from, and ``docs/FIGURES.md`` is the rendering of
those numbers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nmpc_gap.commands.figures import FILES, FULL, N_SAMPLES, recompute
from nmpc_gap.commands.figures_doc import render

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
NUMBERS = json.loads((FIGURES / "numbers.json").read_text())


def test_every_figure_is_committed_with_its_numbers():
    for name in FILES:
        assert (FIGURES / name).is_file(), name
    assert NUMBERS["command"] == "nmpc-gap figures" and NUMBERS["sizes"] == FULL.__dict__
    assert NUMBERS["episode"]["cell_size"] == [0.4, 0.48]


def test_figures_md_is_rendered_from_the_numbers():
    doc = ROOT / "docs" / "FIGURES.md"
    assert doc.read_text() == render(NUMBERS, FIGURES, doc), \
        "docs/FIGURES.md is stale: run `nmpc-gap figures` (or render it from numbers.json)"


@pytest.mark.slow
def test_the_committed_numbers_are_what_the_code_computes():
    """Five environments instead of the whole run: the episode, and the environment that sets
    each bound and each cutoff. The closed loop and the references are deterministic for the
    seed; another CPU's last-bit differences may move a gap by far less than 1e-6 m (the
    references are converged to ~1e-9 m) and the episode by a step or two (1 %: a stale
    figure, like the 739 against 718 steps of issue 27, is off by more)."""
    again = recompute(NUMBERS)
    ep = NUMBERS["episode"]
    assert again["episode"]["termination"] == ep["termination"]
    assert abs(again["episode"]["steps"] - ep["steps"]) <= max(2, 0.01 * ep["steps"]), \
        (again["episode"], ep)
    for kind, what in (("calibration", "bound"), ("validation", "cutoff")):
        for n in N_SAMPLES:
            committed = NUMBERS[kind][str(n)][what]
            assert again[kind][str(n)][what] == pytest.approx(committed, abs=1e-6), \
                (kind, n, again[kind][str(n)], committed)
