"""``nmpc-gap figures``: regenerate every figure the docs show (``docs/FIGURES.md``).

From small fixed-seed runs, into ``--out`` (default ``docs/figures``):

* ``episode.gif`` and ``episode_frame.png`` — ``simulate`` episodes of seed 1, the episode
  ``simulate --gif`` picks by default (:func:`nmpc_gap.arena.animation.choose_episode`) and its
  middle frame;
* ``render.png`` — ``env.render()`` of ``nmpc_gap/UnicycleGrid-v0`` mid-episode (trail, legend);
* ``calibration_gaps.png`` and ``calibration_summary.png`` — a calibration of seed 0 (N_p = 200
  and 300 on shared environments);
* ``validation_np{N_p}.png`` — each certificate validated on fresh environments.

``--quick`` runs a calibration of 40 environments and a validation of 200 with a lighter
reference search (seconds; used by the tests); the default (459 environments, the paper's R,
and 1000 validation environments with the package's reference) takes about a minute on 2 cores.
Registration imports nothing heavy.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
from dataclasses import dataclass
from typing import Any

DEFAULT_OUT = pathlib.Path("docs") / "figures"
N_SAMPLES = (200, 300)
"""The N_p calibrated (shared environments)."""
CALIBRATION_SEED = 0
EPISODE_SEED = 1
FILES = ("episode.gif", "episode_frame.png", "render.png", "calibration_gaps.png",
         "calibration_summary.png", *(f"validation_np{n}.png" for n in N_SAMPLES))
"""Every file the command writes."""


@dataclass(frozen=True)
class Sizes:
    """How large the runs behind the figures are."""

    environments: int
    validation: int
    episodes: int
    max_frames: int
    light_reference: bool


QUICK = Sizes(environments=40, validation=200, episodes=3, max_frames=40, light_reference=True)
FULL = Sizes(environments=459, validation=1000, episodes=12, max_frames=150,
             light_reference=False)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "figures",
        help="regenerate the docs' figures (episode GIF, calibration, validation)",
        description="Regenerate every figure of docs/FIGURES.md from small fixed-seed runs: "
        "an episode GIF and one of its frames, an env.render() frame, the calibration plot, "
        "the one-page calibration summary and one validation figure per certificate.",
    )
    p.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT, metavar="DIR",
                   help=f"output directory (default: {DEFAULT_OUT})")
    p.add_argument("--quick", action="store_true",
                   help=f"smaller runs ({QUICK.environments} calibration, {QUICK.validation} "
                   "validation environments, a lighter reference search): seconds")
    p.add_argument("--workers", type=int, default=-1,
                   help="worker processes of the calibration and validation (default -1: every "
                   "CPU; 1: in-process)")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="do not show progress bars")
    p.set_defaults(func=run)


def _say(out: pathlib.Path, name: str, t0: float) -> None:
    print(f"nmpc-gap figures: wrote {out / name} ({time.perf_counter() - t0:.1f} s)",
          file=sys.stderr)


def episode_figures(out: pathlib.Path, sizes: Sizes, progress: bool) -> None:
    """``episode.gif``, ``episode_frame.png`` and ``render.png``."""
    from nmpc_gap.arena.animation import choose_episode, draw_episode_frame, save_episode_gif
    from nmpc_gap.arena.waypoint import PercentileMPC
    from nmpc_gap.envs.simulation import episode_seeds, make_env, run_episode, simulate

    t0 = time.perf_counter()
    mpc = PercentileMPC()
    summary = simulate(sizes.episodes, EPISODE_SEED, mpc=mpc, progress=progress)
    index, why = choose_episode(summary.results)
    print(f"nmpc-gap figures: animating episode {index} of seed {EPISODE_SEED}: {why}",
          file=sys.stderr)
    env = make_env(mpc)
    try:
        result = run_episode(mpc, env, seed=episode_seeds(EPISODE_SEED, sizes.episodes)[index],
                             record=True, index=index)
    finally:
        env.close()
    save_episode_gif(result, out / "episode.gif", max_frames=sizes.max_frames,
                     seed=EPISODE_SEED)
    _say(out, "episode.gif", t0)
    fig = draw_episode_frame(result, result.steps // 2, seed=EPISODE_SEED)
    fig.savefig(out / "episode_frame.png", dpi=100)
    _say(out, "episode_frame.png", t0)
    _render_frame(out / "render.png", mpc, steps=100)
    _say(out, "render.png", t0)


def _render_frame(path: pathlib.Path, mpc: Any, steps: int) -> None:
    """``env.render()`` after ``steps`` steps of ``mpc``, with the last step's samples shown."""
    import numpy as np
    from PIL import Image

    from nmpc_gap.envs.simulation import make_env

    env = make_env(mpc, render_mode="rgb_array")
    rng = np.random.default_rng(EPISODE_SEED)
    try:
        obs, info = env.reset(seed=EPISODE_SEED)
        sol = None
        for _ in range(max(steps, 1)):
            sol = mpc.solve(obs["agent"], info["scene"], obs["others"], rng=rng,
                            others_velocity=info.get("others_velocity"))
            obs, _, terminated, truncated, info = env.step(sol.control)
            if terminated or truncated:
                break
        if sol is not None:
            env.unwrapped.show_waypoints(sol.result.samples, sol.result.costs, sol.waypoint)
        Image.fromarray(env.render()).save(path)
    finally:
        env.close()


def calibration_figures(out: pathlib.Path, sizes: Sizes, workers: int, progress: bool) -> None:
    """``calibration_gaps.png``, ``calibration_summary.png`` and ``validation_np{N_p}.png``."""
    from nmpc_gap.calibration.driver import run_calibration
    from nmpc_gap.calibration.nlp import IpoptSettings
    from nmpc_gap.calibration.plots import plot_calibration, plot_validation
    from nmpc_gap.calibration.reference import ReferenceSettings
    from nmpc_gap.calibration.summary_plot import plot_calibration_summary
    from nmpc_gap.calibration.validation import validate_many

    t0 = time.perf_counter()
    reference = (ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3,
                                   local_rounds=5, local_samples=24, top_k=2,
                                   ipopt=IpoptSettings(max_iter=10))
                 if sizes.light_reference else ReferenceSettings())
    run = run_calibration(sizes.environments, N_SAMPLES, 0.01, seed=CALIBRATION_SEED,
                          reference=reference, workers=workers, progress=progress)
    plot_calibration(run).savefig(out / "calibration_gaps.png", dpi=110)
    _say(out, "calibration_gaps.png", t0)
    plot_calibration_summary(run).savefig(out / "calibration_summary.png", dpi=90)
    _say(out, "calibration_summary.png", t0)
    results = validate_many([run.certificates[n] for n in N_SAMPLES], sizes.validation,
                            workers=workers, progress=progress)
    for n, result in results.items():
        plot_validation(result).savefig(out / f"validation_np{n}.png", dpi=100)
        _say(out, f"validation_np{n}.png", t0)


def run(args: argparse.Namespace) -> int:
    sizes = QUICK if args.quick else FULL
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    episode_figures(out, sizes, args.progress)
    calibration_figures(out, sizes, args.workers, args.progress)
    print(f"nmpc-gap figures: {len(FILES)} files in {out} ({time.perf_counter() - t0:.1f} s)")
    return 0
