"""``nmpc-gap figures``: regenerate every figure the docs show (``docs/FIGURES.md``).

From small fixed-seed runs, into ``--out`` (default ``docs/figures``):

* ``episode.gif`` and ``episode_frame.png`` — ``simulate`` episodes of seed 1, the episode
  ``simulate --gif`` picks by default (:func:`nmpc_gap.arena.animation.choose_episode`) and its
  middle frame;
* ``render.png`` — ``env.render()`` of ``nmpc_gap/UnicycleGrid-v0`` mid-episode (trail, legend);
* ``calibration_gaps.png`` and ``calibration_summary.png`` — a calibration of seed 0 (N_p = 200
  and 300 on shared environments);
* ``validation_np{N_p}.png`` — each certificate validated on fresh environments;
* ``numbers.json`` — the numbers the figures and ``docs/FIGURES.md`` show (bounds, the episode's
  length, the validation cutoffs) with the environments they come from, so that a test
  (``tests/test_figures_numbers.py``) recomputes a few of them for the same seeds and fails when
  the committed figures are out of date;
* ``FIGURES.md`` (``--doc``; default ``docs/FIGURES.md`` beside the default ``--out``) — the
  prose around the figures, its numbers from ``numbers.json`` (:mod:`.figures_doc`).

``--quick`` runs a calibration of 40 environments and a validation of 200 with a lighter
reference search (seconds; used by the tests); the default (459 environments, the paper's R,
and 1000 validation environments with the package's reference) takes about a minute on 2 cores.
Registration imports nothing heavy.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

DEFAULT_OUT = pathlib.Path("docs") / "figures"
N_SAMPLES = (200, 300)
"""The N_p calibrated (shared environments)."""
CALIBRATION_SEED = 0
EPISODE_SEED = 1
EPSILON = 0.01
NUMBERS = "numbers.json"
FILES = ("episode.gif", "episode_frame.png", "render.png", "calibration_gaps.png",
         "calibration_summary.png", *(f"validation_np{n}.png" for n in N_SAMPLES), NUMBERS)
"""Every file the command writes into ``--out`` (and the FIGURES.md of ``--doc``)."""
DEFAULT_DOC = pathlib.Path("docs") / "FIGURES.md"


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
    p.add_argument("--doc", type=pathlib.Path, default=None, metavar="FILE",
                   help=f"where the figures' prose goes (default: {DEFAULT_DOC} with the "
                   "default --out, else OUT/FIGURES.md)")
    p.set_defaults(func=run)


def _say(out: pathlib.Path, name: str, t0: float) -> None:
    print(f"nmpc-gap figures: wrote {out / name} ({time.perf_counter() - t0:.1f} s)",
          file=sys.stderr)


def reference_settings(sizes: Sizes) -> Any:
    """The reference search of the figures' calibration (lighter with ``--quick``)."""
    from nmpc_gap.calibration.nlp import IpoptSettings
    from nmpc_gap.calibration.reference import ReferenceSettings

    return (ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3,
                              local_rounds=5, local_samples=24, top_k=2,
                              ipopt=IpoptSettings(max_iter=10))
            if sizes.light_reference else ReferenceSettings())


def run_spec(sizes: Sizes, kind: str) -> Any:
    """The :class:`~nmpc_gap.calibration.spec.RunSpec` of the figures' calibration or
    validation (what :func:`calibration_figures` runs, for recomputing single environments)."""
    from nmpc_gap.calibration.spec import make_spec

    n = sizes.environments if kind == "calibration" else sizes.validation
    return make_spec(n, N_SAMPLES, seed=CALIBRATION_SEED, reference=reference_settings(sizes),
                     dense_check=0.1 if kind == "calibration" else 0.0, kind=kind)


def episode_result(index: int, n_episodes: int, *, record: bool = False) -> Any:
    """Episode ``index`` of ``simulate(n_episodes, EPISODE_SEED)`` run again."""
    from nmpc_gap.arena.waypoint import PercentileMPC
    from nmpc_gap.envs.simulation import episode_seeds, make_env, run_episode

    mpc = PercentileMPC()
    env = make_env(mpc)
    try:
        return run_episode(mpc, env, seed=episode_seeds(EPISODE_SEED, n_episodes)[index],
                           record=record, index=index)
    finally:
        env.close()


def episode_figures(out: pathlib.Path, sizes: Sizes, progress: bool) -> dict[str, Any]:
    """``episode.gif``, ``episode_frame.png`` and ``render.png``; the episode's numbers."""
    from nmpc_gap.arena.animation import choose_episode, draw_episode_frame, save_episode_gif
    from nmpc_gap.arena.waypoint import PercentileMPC
    from nmpc_gap.envs.simulation import simulate

    t0 = time.perf_counter()
    mpc = PercentileMPC()
    summary = simulate(sizes.episodes, EPISODE_SEED, mpc=mpc, progress=progress)
    index, why = choose_episode(summary.results)
    print(f"nmpc-gap figures: animating episode {index} of seed {EPISODE_SEED}: {why}",
          file=sys.stderr)
    result = episode_result(index, sizes.episodes, record=True)
    save_episode_gif(result, out / "episode.gif", max_frames=sizes.max_frames,
                     seed=EPISODE_SEED)
    _say(out, "episode.gif", t0)
    fig = draw_episode_frame(result, result.steps // 2, seed=EPISODE_SEED)
    fig.savefig(out / "episode_frame.png", dpi=100)
    _say(out, "episode_frame.png", t0)
    _render_frame(out / "render.png", mpc, steps=100)
    _say(out, "render.png", t0)
    rec = result.recording
    return {"seed": EPISODE_SEED, "episodes": sizes.episodes, "index": index, "why": why,
            "steps": int(result.steps), "seconds": round(result.steps * rec.dt, 6),
            "termination": str(result.termination),
            "successes": int(sum(r.success for r in summary.results)),
            "frame": int(result.steps // 2), "annulus": [float(a) for a in rec.annulus],
            "cell_size": [round(float(c), 6) for c in rec.scene.cell_size],
            "n_samples": int(mpc.config.n_samples)}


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


def _ok_indices(n: int, failed: list[Any]) -> list[int]:
    bad = {int(i) for i, _ in failed}
    return [i for i in range(n) if i not in bad]


def calibration_figures(out: pathlib.Path, sizes: Sizes, workers: int, progress: bool
                        ) -> dict[str, Any]:
    """``calibration_gaps.png``, ``calibration_summary.png`` and ``validation_np{N_p}.png``;
    their numbers, each with the environment it comes from."""
    import numpy as np

    from nmpc_gap.calibration.driver import run_calibration
    from nmpc_gap.calibration.plots import plot_calibration, plot_validation
    from nmpc_gap.calibration.summary_plot import plot_calibration_summary
    from nmpc_gap.calibration.validation import validate_many

    t0 = time.perf_counter()
    run = run_calibration(sizes.environments, N_SAMPLES, EPSILON, seed=CALIBRATION_SEED,
                          reference=reference_settings(sizes), workers=workers,
                          progress=progress)
    plot_calibration(run).savefig(out / "calibration_gaps.png", dpi=110)
    _say(out, "calibration_gaps.png", t0)
    plot_calibration_summary(run).savefig(out / "calibration_summary.png", dpi=90)
    _say(out, "calibration_summary.png", t0)
    results = validate_many([run.certificates[n] for n in N_SAMPLES], sizes.validation,
                            workers=workers, progress=progress)
    for n, result in results.items():
        plot_validation(result).savefig(out / f"validation_np{n}.png", dpi=100)
        _say(out, f"validation_np{n}.png", t0)
    ok = [r for r in run.records if r.get("ok")]
    ipopt_ran = sum(1 for r in ok if any(len(s) for s in r["ipopt_status"]))
    numbers: dict[str, Any] = {
        "calibration": {"seed": CALIBRATION_SEED, "environments": sizes.environments,
                        "epsilon": EPSILON, "ipopt_environments": ipopt_ran,
                        "units": next(iter(run.certificates.values())).units},
        "validation": {"environments": sizes.validation},
    }
    for k, n in enumerate(N_SAMPLES):
        cert = run.certificates[n]
        worst = max(ok, key=lambda r: r["gap"][k])
        numbers["calibration"][str(n)] = {
            "bound": cert.bound, "bound_environment": int(worst["index"]),
            "confidence": cert.confidence, "q99": cert.gap_summary["q99"],
            "median": cert.gap_summary["median"], "failures": cert.failures}
        r = results[n]
        at = int(np.flatnonzero(r.gaps == r.cutoff)[0])
        numbers["validation"][str(n)] = {
            "cutoff": r.cutoff,
            "cutoff_environment": _ok_indices(sizes.validation, r.failed)[at],
            "fraction_under": r.fraction_under, "interval": list(r.interval),
            "covers": bool(r.bound_covers_cutoff), "consistent": bool(r.consistent),
            "failures": r.failures}
    return numbers


def recompute(numbers: dict[str, Any]) -> dict[str, Any]:
    """The numbers of ``numbers.json`` that a few environments give, computed again for the same
    seeds: the episode's length and end, each certificate's bound (its environment's gap) and
    each validation cutoff (its environment's gap). Cheap: no figure is drawn, no full run."""
    from nmpc_gap.calibration.environments import compute_environment

    sizes = Sizes(**numbers["sizes"])
    ep = numbers["episode"]
    result = episode_result(ep["index"], ep["episodes"])
    out: dict[str, Any] = {"episode": {"steps": int(result.steps),
                                       "termination": str(result.termination)}}
    for kind, key, what in (("calibration", "bound_environment", "bound"),
                            ("validation", "cutoff_environment", "cutoff")):
        spec = run_spec(sizes, kind)
        out[kind] = {}
        for k, n in enumerate(N_SAMPLES):
            rec = compute_environment(spec, numbers[kind][str(n)][key])
            out[kind][str(n)] = {what: rec["gap"][k] if rec.get("ok") else rec.get("reason")}
    return out


def run(args: argparse.Namespace) -> int:
    from nmpc_gap._version import __version__
    from nmpc_gap.commands.figures_doc import render

    sizes = QUICK if args.quick else FULL
    out = pathlib.Path(args.out)
    doc = pathlib.Path(args.doc) if args.doc is not None else (
        DEFAULT_DOC if out == DEFAULT_OUT else out / "FIGURES.md")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    numbers: dict[str, Any] = {
        "command": "nmpc-gap figures" + (" --quick" if args.quick else ""),
        "package_version": __version__, "sizes": asdict(sizes),
        "episode": episode_figures(out, sizes, args.progress),
        **calibration_figures(out, sizes, args.workers, args.progress),
    }
    (out / NUMBERS).write_text(json.dumps(numbers, indent=2) + "\n")
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(render(numbers, out, doc))
    print(f"nmpc-gap figures: {len(FILES)} files in {out} and {doc} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0
