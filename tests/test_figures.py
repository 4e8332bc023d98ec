"""The pictures a user sees: the episode GIF and its frames, ``env.render()``, the calibration
and validation figures, the one-page summary and ``nmpc-gap figures`` (all on Agg)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from nmpc_gap.arena.animation import (  # noqa: E402
    choose_episode,
    cost_range,
    draw_episode_frame,
    save_episode_gif,
)
from nmpc_gap.arena.drawing import PATH_COLOR  # noqa: E402
from nmpc_gap.arena.episodes import EpisodeResult  # noqa: E402
from nmpc_gap.arena.waypoint import PercentileMPC  # noqa: E402
from nmpc_gap.calibration.aggregate import gap_quantile  # noqa: E402
from nmpc_gap.calibration.nlp import IpoptSettings  # noqa: E402
from nmpc_gap.calibration.plots import (  # noqa: E402
    plot_calibration,
    plot_gap_distribution,
    plot_validation,
)
from nmpc_gap.calibration.reference import ReferenceSettings  # noqa: E402
from nmpc_gap.calibration.summary_plot import (  # noqa: E402
    bounds_by_rank,
    plot_calibration_summary,
)
from nmpc_gap.certify.repeated import RepeatedGapCertificate  # noqa: E402
from nmpc_gap.commands.main import build_parser, main  # noqa: E402
from nmpc_gap.envs.simulation import episode_seeds, make_env, run_episode  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FAST_REFERENCE = ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3,
                                   local_rounds=5, local_samples=24, top_k=2,
                                   ipopt=IpoptSettings(max_iter=10))


# --------------------------------------------------------------------------- helpers
def _titles(fig) -> list:
    """The figure's texts (its title) and every axes' own texts (its titles: centre, left and
    right, and any annotation), the non-empty ones."""
    from matplotlib.text import Text

    texts = [t for t in fig.texts if t.get_text()]
    for ax in fig.axes:
        texts += [t for t in ax.get_children() if isinstance(t, Text) and t.get_text()]
    return texts


def _check_figure(fig) -> None:
    """Rendered once with Agg: the image is not one colour (it has many) and every title's
    window extent lies inside the figure's canvas."""
    fig.canvas.draw()
    colours = np.unique(np.asarray(fig.canvas.buffer_rgba())[..., :3].reshape(-1, 3), axis=0)
    assert len(colours) > 20, f"figure has only {len(colours)} colours"
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    titles = _titles(fig)
    assert titles, "the figure has no title"
    for t in titles:
        ext = t.get_window_extent(renderer)
        assert ext.x0 >= box.x0 - 0.5 and ext.x1 <= box.x1 + 0.5, (t.get_text(), ext, box)
        assert ext.y0 >= box.y0 - 0.5 and ext.y1 <= box.y1 + 0.5, (t.get_text(), ext, box)


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def calibration_run():
    from nmpc_gap.calibration.driver import run_calibration

    return run_calibration(8, (200, 300), 0.01, seed=0, reference=FAST_REFERENCE, workers=1,
                           progress=False)


@pytest.fixture(scope="module")
def validation_results(calibration_run):
    from nmpc_gap.calibration.validation import validate_many

    return validate_many(list(calibration_run.certificates.values()), 12, workers=1,
                         progress=False)


@pytest.fixture(scope="module")
def episode():
    """A short recorded episode (12 steps, truncated)."""
    mpc = PercentileMPC()
    env = make_env(mpc)
    try:
        return run_episode(mpc, env, seed=episode_seeds(1, 3)[2], record=True, max_steps=12,
                           index=2)
    finally:
        env.close()


# --------------------------------------------------------------------------- episode GIF
def test_gif_has_frames_and_one_colour_range(episode, tmp_path):
    from PIL import Image

    path = tmp_path / "ep.gif"
    n = save_episode_gif(episode, path, every=3, seed=1)
    with Image.open(path) as im:
        assert im.n_frames == n > 1
        im.seek(n - 1)
        assert im.info["duration"] >= 1500  # the final frame is held
    rec = episode.recording
    costs = rec.costs.astype(float)
    feasible = costs[costs < rec.infeasible_cost]
    assert cost_range(rec) == (float(feasible.min()), float(feasible.max()))
    # every frame's colour bar (and its samples' colours) use that one range
    for k in (0, 6, rec.n_steps):
        fig = draw_episode_frame(episode, k, seed=1)
        ax, cax = fig.axes[0], fig.axes[1]
        assert cax.get_ylim() == pytest.approx(cost_range(rec))
        for coll in ax.collections:
            if coll.get_array() is not None:
                assert (coll.norm.vmin, coll.norm.vmax) == pytest.approx(cost_range(rec))


def test_frame_shows_annulus_paths_metres_and_names_the_episode(episode):
    from matplotlib.patches import Circle

    rec = episode.recording
    fig = draw_episode_frame(episode, 6, seed=1)
    _check_figure(fig)
    ax = fig.axes[0]
    radii = sorted(p.get_radius() for p in ax.patches if isinstance(p, Circle)
                   and np.allclose(p.center, rec.agent[6, :2]) and p.get_facecolor()[3] == 0)
    assert radii == pytest.approx(sorted(rec.annulus))
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert len(ax.get_xticks()) >= 5
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    for want in ("path driven", "other robots' paths", "waypoint annulus", "start"):
        assert want in labels
    assert "whole trajectory" not in labels
    # the path is revealed as it is driven (issue 27 finding 8): at frame 6 no line reaches
    # further than step 6, the robot's path and each other robot's path end where they are
    lengths = sorted(len(line.get_xdata()) for line in ax.get_lines())
    assert max(lengths) == 7, lengths
    for j in range(rec.others.shape[1]):
        assert any(len(line.get_xdata()) == 7 and np.allclose(line.get_xydata()[-1],
                                                              rec.others[6, j, :2])
                   for line in ax.get_lines()), f"other robot {j} has no trail"
    # ticks on the cell edges: 0.4 m columns, 0.48 m rows
    w, h = rec.scene.cell_size
    assert (w, h) == pytest.approx((0.4, 0.48))
    assert np.diff(ax.get_yticks()) == pytest.approx(np.full(5, h))
    assert ax.get_yticks()[0] == pytest.approx(rec.scene.workspace_low[1])
    assert np.diff(ax.get_xticks()) == pytest.approx(np.full(8, w))
    title = fig.texts[0].get_text()
    assert "episode 2" in title and "seed 1" in title and "time limit" in title


def test_final_frame_marks_the_goal_or_collision(episode):
    for termination, label in (("goal", "goal reached"), ("agent", "collision")):
        fig = draw_episode_frame(episode, seed=1, termination=termination)
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert any(s.startswith(label) and "(step 12)" in s for s in labels), labels
        end = episode.recording.agent[-1, :2]
        marks = [line for line in fig.axes[0].get_lines()
                 if line.get_marker() in ("o", "X") and line.get_markersize() >= 20
                 and np.allclose(np.ravel(line.get_xydata())[:2], end)]
        assert len(marks) == 1
    fig = draw_episode_frame(episode, seed=1)  # truncated: no marker
    assert not [line for line in fig.axes[0].get_lines() if line.get_markersize() >= 20]


def _result(index: int, success: bool, steps: int, termination: str) -> EpisodeResult:
    return EpisodeResult(index=index, success=success, steps=steps, truncated=False,
                         termination=termination, obstacle_entries=0, workspace_exits=0,
                         agent_collisions=0, fallback_collisions=0, fallbacks=0,
                         step_times=np.zeros(steps), final_distance=0.0,
                         min_agent_distance=np.inf, start_distance=1.0)


def test_default_episode_is_the_longest_success_else_the_first_failure():
    results = [_result(0, True, 5, "goal"), _result(1, False, 30, "agent"),
               _result(2, True, 200, "goal"), _result(3, True, 200, "goal")]
    index, why = choose_episode(results)
    assert index == 2 and "longest successful" in why and "200 steps" in why
    failed = [_result(4, False, 9, "truncated"), _result(5, False, 3, "obstacle")]
    index, why = choose_episode(failed)
    assert index == 4 and "first failed" in why
    with pytest.raises(ValueError, match="results"):
        choose_episode([])


def test_simulate_says_which_episode_it_animates(tmp_path, capsys):
    gif = tmp_path / "ep.gif"
    assert main(["simulate", "--episodes", "2", "--seed", "0", "--max-steps", "6", "--samples",
                 "50", "--gif", str(gif), "--gif-max-frames", "3", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "animating episode 0: no episode succeeded; the first failed one" in out
    assert main(["simulate", "--episodes", "2", "--seed", "0", "--max-steps", "6", "--samples",
                 "50", "--gif", str(gif), "--gif-episode", "1", "--gif-max-frames", "3",
                 "--no-progress"]) == 0
    assert "animating episode 1: as asked by --gif-episode" in capsys.readouterr().out


# --------------------------------------------------------------------------- env.render()
def test_render_has_trail_and_legend():
    import gymnasium as gym

    from nmpc_gap.envs.rendering import LEGEND_HEIGHT, ArenaRenderer

    env = gym.make("nmpc_gap/UnicycleGrid-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=3)
    orange = np.array([int(PATH_COLOR[i:i + 2], 16) for i in (1, 3, 5)])
    arena = slice(0, int(480 * (1 - LEGEND_HEIGHT)) - 2)

    def trail_pixels() -> int:
        frame = env.render()[arena].astype(int)
        return int(np.sum(np.abs(frame - orange).sum(axis=2) < 40))

    assert trail_pixels() == 0  # no path yet
    start = env.unwrapped.agent_pose[:2]
    for _ in range(40):
        obs, _, terminated, _, info = env.step(np.array([0.15, 0.5]))
        if terminated:
            break
    assert np.linalg.norm(env.unwrapped.agent_pose[:2] - start) > 0.1
    assert trail_pixels() > 30
    env.close()
    renderer = ArenaRenderer()
    scene = info["scene"]
    renderer.render(scene, scene.agent, scene.others, trail=[[0.0, 0.0], [0.3, 0.2]])
    labels = [t.get_text() for t in renderer.figure.legends[0].get_texts()]
    assert {"robot", "other robots", "obstacle", "goal", "path driven"} <= set(labels)


# --------------------------------------------------------------------------- calibration
def test_calibration_plot_title_legend_and_one_quantile(calibration_run):
    fig = plot_calibration(calibration_run)
    _check_figure(fig)
    renderer = fig.canvas.get_renderer()
    gaps = calibration_run.gaps()
    for k, (ax, n) in enumerate(zip(fig.axes, calibration_run.spec.n_samples, strict=True)):
        cert = calibration_run.certificates[n]
        xs = sorted(float(line.get_xdata()[0]) for line in ax.get_lines())
        # the dashed line is the JSON's q99 (one definition, numpy's "higher")
        assert cert.gap_summary["q99"] == pytest.approx(gap_quantile(gaps[k], 0.99))
        assert xs == pytest.approx(sorted([cert.bound, cert.gap_summary["q99"]]))
        assert "higher" in " ".join(t.get_text() for t in ax.get_legend().get_texts())
        legend = ax.get_legend().get_window_extent(renderer)
        bars = sorted(ax.patches, key=lambda p: p.get_height())[-5:]
        for bar in bars:
            assert not legend.overlaps(bar.get_window_extent(renderer)), "legend covers bars"


def test_gap_distribution_long_title_fits():
    ax = plot_gap_distribution(np.random.default_rng(0).exponential(0.005, 500), 0.03,
                               title="N_p = 300: R = 459 calibration environments")
    _check_figure(ax.figure)


def test_summary_figure(calibration_run):
    fig = plot_calibration_summary(calibration_run, max_rank=5)
    _check_figure(fig)
    gaps = calibration_run.gaps()[0]
    ranks, bounds, conf = bounds_by_rank(gaps, 0.01, 5)
    assert ranks.tolist() == [1, 2, 3, 4, 5]
    for k, b, c in zip(ranks, bounds, conf, strict=True):
        cert = RepeatedGapCertificate.from_gaps(gaps, 0.01, rank=int(k))
        assert (b, c) == (cert.bound, cert.confidence)
    assert np.all(np.diff(bounds) <= 0) and np.all(np.diff(conf) <= 0)  # smaller, less sure
    text = " ".join(t.get_text() for t in fig.texts)
    assert "R = 8" in text and "epsilon = 0.01" in text


def test_validation_figure_per_certificate(validation_results):
    for result in validation_results.values():
        fig = plot_validation(result)
        _check_figure(fig)
        hist, cover = fig.axes
        xs = sorted(float(line.get_xdata()[0]) for line in hist.get_lines())
        assert xs == pytest.approx(sorted([result.bound, result.cutoff]))
        bar = cover.containers[0]  # the errorbar: the share under the bound and its interval
        segment = bar.lines[2][0].get_segments()[0]
        assert sorted(segment[:, 0]) == pytest.approx(sorted(result.interval))
        assert bar.lines[0].get_xdata()[0] == pytest.approx(result.fraction_under)
    fig = plot_validation(list(validation_results.values()))
    assert len(fig.axes) == 2 * len(validation_results)


# --------------------------------------------------------------------------- the command
@pytest.mark.slow
def test_figures_quick_writes_every_file(tmp_path, capsys):
    from PIL import Image

    from nmpc_gap.commands.figures import FILES

    assert main(["figures", "--quick", "--out", str(tmp_path), "--workers", "1",
                 "--no-progress"]) == 0
    for name in FILES:
        path = tmp_path / name
        assert path.is_file() and path.stat().st_size > 0, name
        if name.endswith(".json"):
            continue
        with Image.open(path) as im:
            assert len(np.unique(np.asarray(im.convert("RGB")).reshape(-1, 3), axis=0)) > 20
    with Image.open(tmp_path / "episode.gif") as im:
        assert im.n_frames > 1
    assert f"{len(FILES)} files" in capsys.readouterr().out


def test_docs_figures_and_output_defaults():
    figures = ROOT / "docs" / "FIGURES.md"
    text = figures.read_text()
    from nmpc_gap.commands.figures import FILES

    for name in FILES:
        assert f"figures/{name}" in text, name
    assert "nmpc-gap figures" in text
    parser = build_parser()
    assert parser.parse_args(["reproduce", "tsp"]).out == Path("nmpc-gap-reproduction")
    assert parser.parse_args(["figures"]).out == Path("docs/figures")
    ignored = (ROOT / ".gitignore").read_text().split()
    assert "nmpc-gap-calibration/" in ignored and "nmpc-gap-reproduction/" in ignored


def test_episode_recording_keeps_the_annulus(episode):
    rec = episode.recording
    assert rec.annulus == (PercentileMPC().config.r_min, PercentileMPC().config.r_max)
    bare = dataclasses.replace(rec, annulus=None)
    fig = draw_episode_frame(bare, 0)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "waypoint annulus" not in labels
