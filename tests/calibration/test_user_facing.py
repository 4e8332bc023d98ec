"""What a user certifying their own family sees (issue 27): units from the family in every text,
JSON and figure, "(paper)" only on the arena, an honest reference title, a time estimate after
the first batch, and ``validate``'s default size for a family."""

from __future__ import annotations

import argparse
import json
import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from nmpc_gap.commands.main import main  # noqa: E402
from nmpc_gap.commands.validate import (  # noqa: E402
    FAMILY_ENVIRONMENTS,
    PAPER_ENVIRONMENTS,
    environments,
    paper_scale_hint,
)
from nmpc_gap.reporting import RunEstimate, duration  # noqa: E402

FAMILY = "nmpc_gap.families:DoubleIntegratorObstacles"


def _texts(fig) -> str:
    """Every text of a drawn figure: titles, labels, legends, tick labels, table cells."""
    from matplotlib.text import Text

    fig.canvas.draw()
    return " | ".join(t.get_text() for t in fig.findobj(Text) if t.get_text())


@pytest.fixture(scope="module")
def family_run(tmp_path_factory):
    """``nmpc-gap calibrate --family ...`` of 6 environments, with the progress bar on."""
    out = tmp_path_factory.mktemp("cal")
    import contextlib
    import io

    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        rc = main(["calibrate", "--family", FAMILY, "--environments", "6", "--samples", "20",
                   "--out", str(out), "--workers", "1", "--reference-samples", "200",
                   "--top-k", "1", "--dense-check", "0.17", "--batch-size", "2"])
    return rc, out, std.getvalue(), err.getvalue()


def test_family_texts_use_the_familys_units_and_never_say_paper(family_run):
    rc, out, stdout, _ = family_run
    assert rc == 0, stdout
    assert "(paper)" not in stdout and "(the largest gap)" in stdout
    assert "<= " in stdout and " cost with probability" in stdout
    assert " mm" not in stdout and " m)" not in stdout and "> 0.0001 cost" in stdout


def test_family_figures_and_validation_use_the_units(family_run, tmp_path):
    from nmpc_gap.calibration.plots import plot_validation
    from nmpc_gap.calibration.validation import validate
    from nmpc_gap.families import DoubleIntegratorObstacles

    _, out, _, _ = family_run
    cert_path = out / "certificate_np20.json"
    result = validate(cert_path, 4, workers=1, progress=False,
                      family=DoubleIntegratorObstacles())
    assert result.units == "cost" and result.to_dict()["units"] == "cost"
    assert " cost vs empirical" in result.summary()
    text = _texts(plot_validation(result))
    assert "[cost]" in text and "[m]" not in text and " m " not in text


@pytest.fixture(scope="module")
def family_calibration():
    from nmpc_gap.calibration.driver import run_calibration
    from nmpc_gap.calibration.family_reference import FamilyReferenceSettings
    from nmpc_gap.families import DoubleIntegratorObstacles

    return run_calibration(5, (20,), 0.3, seed=0, family=DoubleIntegratorObstacles(),
                           reference=FamilyReferenceSettings(n_samples=200, top_k=1),
                           workers=1, progress=False, dense_check=0.0)


def test_summary_figure_units_reference_title_and_panels(family_calibration):
    from nmpc_gap.calibration.plots import plot_calibration
    from nmpc_gap.calibration.summary_plot import plot_calibration_summary

    run = family_calibration
    fig = plot_calibration_summary(run, max_rank=4)
    text = _texts(fig)
    assert "[cost]" in text and "[m]" not in text and " mm" not in text, [
        t for t in text.split(" | ") if "[m]" in t]
    title = fig.texts[0].get_text()
    assert "scipy polish in 5 of 5 environments" in title and "IPOPT" not in title
    # the rank panel: the bound and its confidence on two stacked axes, one quantity each
    (bound_ax,) = [a for a in fig.axes if a.get_ylabel().startswith("bound")]
    (conf_ax,) = [a for a in fig.axes if a.get_ylabel().startswith("confidence")]
    assert bound_ax.get_shared_x_axes().joined(bound_ax, conf_ax)
    assert conf_ax.get_ylim() == pytest.approx((0.0, 1.05)) and bound_ax.get_yscale() == "log"
    # the timing numbers sit beside the histogram: no overlap
    renderer = fig.canvas.get_renderer()
    (hist,) = [a for a in fig.axes if a.get_xlabel() == "seconds per environment"]
    (timing,) = [a for a in fig.axes if a.get_title(loc="left") == "timing"]
    box = timing.texts[0].get_window_extent(renderer)
    assert not box.overlaps(hist.get_window_extent(renderer))
    assert "[cost]" in _texts(plot_calibration(run))


def test_the_arena_title_counts_the_environments_ipopt_ran_in():
    from nmpc_gap.calibration.driver import run_calibration
    from nmpc_gap.calibration.nlp import IpoptSettings
    from nmpc_gap.calibration.reference import ReferenceSettings
    from nmpc_gap.calibration.summary_plot import plot_calibration_summary

    ref = ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3, local_rounds=5,
                            local_samples=24, top_k=2, ipopt=IpoptSettings(max_iter=10))
    run = run_calibration(4, (200,), 0.3, seed=0, reference=ref, workers=1, progress=False)
    ran = sum(1 for r in run.records if any(len(s) for s in r["ipopt_status"]))
    title = plot_calibration_summary(run, max_rank=3).texts[0].get_text()
    assert f"IPOPT in {ran} of 4 environments" in title
    assert "[m]" in _texts(plot_calibration_summary(run, max_rank=3))


def test_progress_prints_the_time_per_environment_and_an_estimate(family_run):
    _, _, _, stderr = family_run
    assert "6 environment(s) to compute in 3 batch(es) of up to 2 on 1 process" in stderr
    assert "calibrate: first batch of 2 environment(s) in " in stderr
    assert "s per environment, 1 in parallel); estimate for all 6: about" in stderr


def test_run_estimate_arithmetic():
    lines: list[str] = []
    est = RunEstimate("validate", 102, 2, parallel=4, write=lines.append)
    est.start(10, 10)
    assert "100 environment(s) to compute in 10 batch(es) of up to 10 on 4 worker" in lines[0]
    est.update([2.0] * 10)  # 90 left x 2 s / 4 in parallel = 45 s to go
    assert "2 s per environment, 4 in parallel" in lines[1] and "(45 s to go)" in lines[1]
    assert est.update([9.0]) is None and len(lines) == 2  # written once
    assert [duration(s) for s in (5, 600, 7200, 3 * 86400)] == ["5 s", "10 min", "2.0 h",
                                                                 "3.0 days"]


def test_validate_default_size_for_a_family_and_the_paper_scale_command(tmp_path):
    ns = argparse.Namespace(environments=None)
    from nmpc_gap.calibration import ArenaFamily

    assert environments(ns, ArenaFamily()) == PAPER_ENVIRONMENTS == 50_000  # the certified one
    assert environments(ns, object()) == FAMILY_ENVIRONMENTS == 1000
    assert environments(argparse.Namespace(environments=7), object()) == 7
    cert = tmp_path / "certificate_np20.json"
    cert.write_text(json.dumps({"timing": {"seconds_per_environment": 0.36,
                                           "executor": "process pool (2 workers)"}}))
    hint = paper_scale_hint(argparse.Namespace(certificates=[cert], family="quad:Q"), 1000)
    assert f"nmpc-gap validate {cert} --family quad:Q --environments 50000" in hint
    assert "about 2.5 h" in hint  # 50000 x 0.36 s / 2 workers
