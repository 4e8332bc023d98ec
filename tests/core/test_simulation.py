"""Closed-loop simulation (nmpc_gap.envs.simulation), episode records (nmpc_gap.arena.episodes),
the GIF writer and ``nmpc-gap simulate``."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from nmpc_gap.arena.episodes import SUMMARY_KEYS, EpisodeResult, SimulationSummary  # noqa: E402
from nmpc_gap.arena.scene import Scene  # noqa: E402
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC  # noqa: E402
from nmpc_gap.commands.main import main  # noqa: E402
from nmpc_gap.envs.simulation import episode_seeds, make_env, run_episode, simulate  # noqa: E402
from nmpc_gap.mpc.certificate import CalibrationCertificate, config_hash  # noqa: E402

REQUIRED_KEYS = {"episodes", "success_rate", "obstacle_entries", "agent_collisions",
                 "fallback_collisions", "fallbacks", "mean_steps_to_goal", "step_time_ms"}
COUNT_KEYS = ("obstacle_entries", "agent_collisions", "fallback_collisions", "fallbacks")


def _without_timings(d: dict) -> dict:
    return {k: v for k, v in d.items() if k != "step_time_ms"}


@pytest.fixture(scope="module")
def summary3():
    """Three seeded episodes through the Python API (shared by several tests)."""
    return simulate(3, seed=0, progress=False)


# ----------------------------------------------------------------------------- API
def test_summary_keys_and_types(summary3):
    d = summary3.to_dict()
    assert set(SUMMARY_KEYS) == REQUIRED_KEYS
    assert REQUIRED_KEYS <= set(d)
    assert list(d)[: len(SUMMARY_KEYS)] == list(SUMMARY_KEYS)
    assert d["episodes"] == 3 and isinstance(d["episodes"], int)
    assert isinstance(d["success_rate"], float) and 0.0 <= d["success_rate"] <= 1.0
    for key in COUNT_KEYS:
        assert isinstance(d[key], int) and d[key] >= 0
    assert d["mean_steps_to_goal"] is None or d["mean_steps_to_goal"] > 0
    t = d["step_time_ms"]
    assert set(t) == {"p50", "p95", "p99"}
    assert all(isinstance(v, float) and v > 0 for v in t.values())
    assert t["p50"] <= t["p95"] <= t["p99"]
    json.dumps(d)  # JSON-serialisable
    assert "success rate" in summary3.format() and "fallback" in summary3.format()


def test_episode_results_are_consistent(summary3):
    assert summary3.total_steps == sum(r.steps for r in summary3.results)
    assert summary3.step_times.shape == (summary3.total_steps,)
    for i, r in enumerate(summary3.results):
        assert isinstance(r, EpisodeResult) and r.index == i
        assert r.steps == r.step_times.shape[0] >= 1
        assert r.success == (r.termination == "goal")
        assert r.truncated == (r.termination == "truncated")
        if r.success:
            assert r.final_distance == pytest.approx(0.0, abs=1e-9)
        assert r.recording is None


def test_determinism_and_order_independence(summary3):
    again = simulate(3, seed=0, progress=False)
    assert _without_timings(again.to_dict(per_episode=True)) == _without_timings(
        summary3.to_dict(per_episode=True))
    # episode 2 alone (its own seed from the same spawn) gives the same outcome
    alone = simulate(3, seed=0, progress=False, episodes=[2])
    assert alone.results[0].to_dict() == summary3.results[2].to_dict()
    # a different root seed gives different scenes
    other = simulate(3, seed=1, progress=False)
    assert [r.start_distance for r in other.results] != [r.start_distance
                                                          for r in summary3.results]


def test_episodes_without_fallback_are_unchanged():
    # step counts of seed 0's first episodes of the paper's problem, identical before and after
    # issue 14 (new fallback, planning from the exact state) and issue 16 (the faster step):
    # none of them falls back
    paper = simulate(3, seed=0, progress=False, config=MPCConfig(line_of_sight=False))
    assert [(r.steps, r.termination, r.fallbacks) for r in paper.results] == [
        (453, "goal", 0), (403, "goal", 0), (107, "goal", 0)]


def test_line_of_sight_default_changes_only_what_it_should(summary3):
    # the default (line-of-sight rule) drives the same three episodes to the goal
    assert [(r.termination, r.fallbacks) for r in summary3.results] == [("goal", 0)] * 3
    assert [r.steps for r in summary3.results] != [453, 403, 107]  # the rule is active


def test_episode_does_not_depend_on_controller_rng():
    env = make_env()
    seed = episode_seeds(0, 1)[0]
    a = run_episode(PercentileMPC(rng=1), env, seed=seed, max_steps=40)
    b = run_episode(PercentileMPC(rng=2), env, seed=seed, max_steps=40)
    env.close()
    assert a.to_dict() == b.to_dict()


def test_bad_arguments():
    with pytest.raises(ValueError, match="n_episodes"):
        simulate(0, progress=False)
    with pytest.raises(ValueError, match="seed"):
        simulate(1, seed=-1, progress=False)
    with pytest.raises(ValueError, match="episodes must be indices"):
        simulate(2, progress=False, episodes=[5])
    env = make_env()
    with pytest.raises(ValueError, match="max_steps"):
        run_episode(PercentileMPC(), env, seed=0, max_steps=0)
    with pytest.raises(TypeError, match="mpc must be a PercentileMPC"):
        run_episode(object(), env, seed=0)  # type: ignore[arg-type]
    env.close()


# ------------------------------------------------------------------- counting rules
class _Forced(PercentileMPC):
    """Applies a fixed control and reports the step as feasible (to test the counters)."""

    def __init__(self, control, **kw):
        super().__init__(**kw)
        self.forced = np.asarray(control, dtype=float)

    def solve(self, *args, **kwargs):
        sol = super().solve(*args, **kwargs)
        return dataclasses.replace(sol, control=self.forced, feasible=True, fallback=False)


_OBSTACLES = ((0, 0), (0, 7), (4, 0), (4, 7), (2, 4), (0, 3), (4, 3), (1, 1))
_GOALS = ((2, 0), (3, 6), (1, 6))


def test_obstacle_entry_is_counted():
    # the robot starts 1 cm left of obstacle cell (2, 4) = [0, 0.4] x [-0.24, 0.24], facing it
    scene = Scene(_OBSTACLES, _GOALS, agent=(-0.01, 0.0, 0.0), others=((-1.0, 0.9, 0.0),))
    env = make_env(others_motion="static")
    r = run_episode(_Forced([0.2, 0.0]), env, seed=0, scene=scene)
    env.close()
    assert (r.termination, r.steps, r.obstacle_entries, r.success) == ("obstacle", 2, 1, False)
    assert r.agent_collisions == r.fallback_collisions == r.workspace_exits == 0


def test_agent_collision_split_by_feasibility():
    start = (-0.6, 0.0, 0.0)
    other = ((-0.45, 0.0, np.pi),)  # 0.15 m ahead, static: h < 0, so the MPC falls back
    scene = Scene(_OBSTACLES, _GOALS, agent=start, others=other)
    env = make_env(others_motion="static")
    forced = run_episode(_Forced([0.2, 0.0]), env, seed=0, scene=scene)
    assert (forced.termination, forced.agent_collisions, forced.fallback_collisions) == (
        "agent", 1, 0)
    assert forced.min_agent_distance < 0.11
    # the real controller in the same scene stops and turns (fallback) and never collides
    real = run_episode(PercentileMPC(), env, seed=0, scene=scene, max_steps=30)
    assert real.fallbacks >= 1 and real.agent_collisions == real.fallback_collisions == 0
    # robots that start overlapping collide on the first step, during a fallback
    overlap = Scene(_OBSTACLES, _GOALS, agent=start, others=((-0.55, 0.0, 0.0),))
    r = run_episode(PercentileMPC(), env, seed=0, scene=overlap)
    env.close()
    assert (r.termination, r.steps, r.fallbacks, r.fallback_collisions, r.agent_collisions) == (
        "agent", 1, 1, 1, 0)


class _StopAndTurn(PercentileMPC):
    """The fallback before issue 14: a fixed "stop and turn" whenever nothing is feasible."""

    def solve(self, *args, **kwargs):
        sol = super().solve(*args, **kwargs)
        if not sol.fallback:
            return sol
        return dataclasses.replace(sol, control=np.array([0.0, self.config.fallback_turn_rate]))


def test_fallback_escapes_a_robot_driving_at_it():
    # the other robot starts 0.15 m ahead in the same cell, facing the robot, and drives to the
    # cell's centre, where the robot stands: nothing is feasible (h < 0), standing still collides
    scene = Scene(_OBSTACLES, _GOALS, agent=(-0.6, 0.0, 0.0), others=((-0.45, 0.0, np.pi),))
    env = make_env()
    still = run_episode(_StopAndTurn(), env, seed=0, scene=scene, max_steps=60)
    assert (still.termination, still.fallback_collisions, still.start_contact) == (
        "agent", 1, False)
    escape = run_episode(PercentileMPC(), env, seed=0, scene=scene, max_steps=60)
    env.close()
    assert escape.fallbacks >= 1 and escape.termination == "truncated"
    assert escape.agent_collisions == escape.fallback_collisions == 0
    assert escape.min_agent_distance == pytest.approx(0.15)  # it never got nearer


def test_start_contacts_are_counted_apart():
    start = (-0.6, 0.0, 0.0)
    env = make_env(others_motion="static")
    overlap = Scene(_OBSTACLES, _GOALS, agent=start, others=((-0.55, 0.0, 0.0),))
    contact = run_episode(PercentileMPC(), env, seed=0, scene=overlap)
    near = Scene(_OBSTACLES, _GOALS, agent=start, others=((-0.45, 0.0, np.pi),))
    forced = run_episode(_Forced([0.2, 0.0]), env, seed=0, scene=near, index=1)
    env.close()
    assert contact.start_contact and contact.fallback_collisions == 1
    assert contact.avoidable_collisions == 0 and contact.to_dict()["start_contact"] is True
    assert not forced.start_contact and forced.agent_collisions == 1
    assert forced.avoidable_collisions == 1
    summary = SimulationSummary(results=(contact, forced), seed=0, config=MPCConfig())
    d = summary.to_dict()
    assert (d["start_contacts"], d["avoidable_collisions"]) == (1, 1)
    assert [e["start_contact"] for e in d["failed_episodes"]] == [True, False]
    assert "start contacts:      1 episodes" in summary.format()
    assert "1 agent collisions in the other episodes" in summary.format()


@pytest.mark.parametrize(("seed", "episode", "before"), [
    (12345, 16, "obstacle"),  # planned from float32, ended 7.3e-9 m inside an obstacle
    (1, 97, "workspace"),  # planned from float32, left W by 1.4e-8 m
    (12345, 19, "agent"),  # stood still for 129 fallback steps while the other closed in
    (12345, 125, "agent"),
    (777, 42, "agent"),
])
def test_issue_14_episodes_reach_the_goal(seed, episode, before):
    r = simulate(200, seed, progress=False, episodes=[episode]).results[0]
    assert r.termination == "goal", (before, r.to_dict())
    assert r.obstacle_entries == r.workspace_exits == 0
    assert r.agent_collisions == r.fallback_collisions == 0


# -------------------------------------------------------------------- reliability
def test_reliability_smoke(coverage_check):
    """20 seeded episodes: no obstacle entries / workspace exits / collisions while feasible, and
    a success count consistent with the >= 90 % target (one-sided binomial test, alpha 1e-3).
    The full measurement: `nmpc-gap simulate --episodes 200 --seed 0 --json runs/sim200.json`."""
    s = simulate(20, seed=0, progress=False)
    assert s.obstacle_entries == 0
    assert s.workspace_exits == 0
    assert s.agent_collisions == 0
    assert coverage_check(s.successes, s.episodes, 0.9), s.format()


# ---------------------------------------------------------------------------- GIF
def test_gif_is_written(tmp_path):
    from PIL import Image

    from nmpc_gap.arena.animation import save_episode_gif

    env = make_env()
    r = run_episode(PercentileMPC(), env, seed=episode_seeds(0, 1)[0], record=True,
                    max_steps=12)
    env.close()
    rec = r.recording
    assert rec is not None and rec.n_steps == r.steps == 12
    assert rec.agent.shape == (13, 3) and rec.others.shape == (13, 1, 3)
    assert rec.waypoints.shape == (12, 300, 2) and rec.costs.shape == (12, 300)
    assert rec.chosen.shape == (12, 2) and rec.fallback.shape == (12,)
    path = tmp_path / "sub" / "episode.gif"
    n = save_episode_gif(r, path, every=3)
    assert n == 5  # frames 0, 3, 6, 9, 12
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == n > 1
    with pytest.raises(ValueError, match="without recording"):
        save_episode_gif(dataclasses.replace(r, recording=None), tmp_path / "x.gif")


def test_frame_indices():
    from nmpc_gap.arena.animation import frame_indices

    assert frame_indices(10, 3).tolist() == [0, 3, 6, 9, 10]
    idx = frame_indices(1500, 3, 300)
    assert idx.size <= 300 and idx[0] == 0 and idx[-1] == 1500
    assert frame_indices(0, 3).tolist() == [0]
    with pytest.raises(ValueError, match="every"):
        frame_indices(10, 0)


# ---------------------------------------------------------------------------- CLI
def test_cli_json_matches_api(tmp_path, summary3, capsys):
    p = tmp_path / "sim.json"
    assert main(["simulate", "--episodes", "3", "--seed", "0", "--json", str(p),
                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    for word in ("success rate", "collisions", "mean steps to goal", "p50", "p95", "p99",
                 "fallback"):
        assert word in out
    d = json.loads(p.read_text())
    assert REQUIRED_KEYS <= set(d)
    assert set(d["step_time_ms"]) == {"p50", "p95", "p99"}
    assert _without_timings(d) == _without_timings(json.loads(json.dumps(summary3.to_dict())))


def test_cli_gif(tmp_path, capsys):
    from PIL import Image

    gif = tmp_path / "ep.gif"
    assert main(["simulate", "--episodes", "1", "--seed", "0", "--max-steps", "9",
                 "--samples", "100", "--gif", str(gif), "--no-progress"]) == 0
    assert "animation of episode 0" in capsys.readouterr().out
    with Image.open(gif) as im:
        assert im.n_frames > 1


def _certificate(tmp_path, mpc: PercentileMPC):
    cfg = mpc.configuration()
    cert = CalibrationCertificate(bound=0.03, epsilon=0.01, confidence=1 - 0.99**459,
                                  n_environments=459, n_samples=mpc.config.n_samples,
                                  config_hash=config_hash(cfg), config=cfg)
    path = tmp_path / "cert.json"
    cert.to_json(path)
    return path


def test_cli_certificate(tmp_path, capsys):
    path = _certificate(tmp_path, PercentileMPC(config=MPCConfig(n_samples=50)))
    out = tmp_path / "sim.json"
    assert main(["simulate", "--episodes", "1", "--max-steps", "5", "--certificate", str(path),
                 "--json", str(out), "--no-progress"]) == 0
    d = json.loads(out.read_text())
    assert d["gap_bound"] == 0.03 and d["config"]["n_samples"] == 50
    assert "certificate" in capsys.readouterr().out
    # a certificate for another configuration: exit code 2, naming the differing field
    assert main(["simulate", "--episodes", "1", "--max-steps", "5", "--certificate", str(path),
                 "--samples", "300", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "mpc.n_samples" in err and "50" in err and "300" in err
    # and one whose scene distribution differs from the environment's
    assert main(["simulate", "--episodes", "1", "--max-steps", "5", "--certificate", str(path),
                 "--others", "2", "--no-progress"]) == 2
    assert "n_others" in capsys.readouterr().err


def test_cli_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--episodes", "0"])
    assert "positive integer" in capsys.readouterr().err
    assert main(["simulate", "--episodes", "2", "--gif", "x.gif", "--gif-episode", "2",
                 "--no-progress"]) == 2
    assert "--gif-episode" in capsys.readouterr().err


def test_imports_stay_light(fresh_imports):
    loaded = fresh_imports(
        "import nmpc_gap.arena.episodes, nmpc_gap.arena.animation, nmpc_gap.commands.main; "
        "nmpc_gap.commands.main.build_parser()",
        ("gymnasium", "matplotlib"))
    assert loaded == []
