"""``nmpc-gap bench mujoco``: MuJoCo rollouts and the MuJoCo peers (needs the ``mujoco`` extra).

1. **Rollout speed**, on a model nobody here wrote: Gymnasium's ``reacher.xml`` (a two-link
   arm shipped inside the ``gymnasium`` wheel, a core dependency). ``n`` = 300 control
   sequences of ``H`` = 15 steps from one state: a Python loop of ``mj_setState`` /
   ``mj_step`` / ``mj_getState``, :class:`~nmpc_gap.mujoco.MujocoRollout` on 1 and on 2
   threads, and the floor: ``n * H`` bare ``mj_step`` calls split over 2 threads, the bare step
   timed in C (one long rollout on the calling thread, ``n * H`` steps, divided by them).
   Medians over repeats; the targets are >= 2.5x the Python loop and <= 1.5x the floor.
2. **Peers in closed loop** (:mod:`.mujoco_peers`): ours, MJPC's Predictive Sampling rule and
   pytorch_mppi (skipped with a note when it is not installed) on the same episodes of the
   shipped arm family (:class:`~nmpc_gap.mujoco.ArmObstacleFamily`), MuJoCo as the robot: time
   per step, closed-loop task cost (mean fingertip distance to the target over the episode),
   success (reached within 3 cm, no contact), and the a-posteriori certificate
   (:func:`~nmpc_gap.certify_solution`, fresh uniform samples, confidence 0.95) of each
   controller's answer at every ``certify_every``-th step, outside the timing.
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path
from typing import Any

import numpy as np

from nmpc_gap.bench.timing import machine_info
from nmpc_gap.reporting import markdown_table

__all__ = ["run", "report", "rollout_speed", "closed_loop_peers", "peers_report",
           "SPEEDUP_TARGET", "FLOOR_TARGET"]

SPEEDUP_TARGET, FLOOR_TARGET = 2.5, 1.5


def _reacher() -> str:
    """The path of Gymnasium's reacher.xml (found without importing gymnasium.envs.mujoco,
    which needs imageio)."""
    spec = importlib.util.find_spec("gymnasium")
    if spec is None or spec.origin is None:
        raise ValueError("bench mujoco needs gymnasium (a core dependency) for reacher.xml")
    path = Path(spec.origin).parent / "envs" / "mujoco" / "assets" / "reacher.xml"
    if not path.is_file():
        raise ValueError(f"gymnasium ships no {path}")
    return str(path)


def _mujoco_test_xml() -> str:
    """``TEST_XML`` of the ``mujoco`` wheel's own ``rollout_test.py`` (read with ``ast``, not
    imported: it needs absl): a hinge pair with a box on a plane, a filter actuator and an
    accelerometer."""
    import ast

    spec = importlib.util.find_spec("mujoco")
    assert spec is not None and spec.origin is not None
    path = Path(spec.origin).parent / "rollout_test.py"
    if not path.is_file():
        raise ValueError(f"the mujoco wheel ships no {path}")
    for node in ast.parse(path.read_text()).body:
        if (isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)
                and node.targets[0].id == "TEST_XML"):
            return str(ast.literal_eval(node.value))
    raise ValueError(f"{path} has no TEST_XML")


MODELS = {
    "gymnasium/envs/mujoco/assets/reacher.xml (RK4, 0.01 s)": _reacher,
    "mujoco/rollout_test.py TEST_XML (Euler, contact)": _mujoco_test_xml,
}
"""The models timed, none written here: one shipped in the gymnasium wheel, one in mujoco's."""


def rollout_speed(*, quick: bool = False, seed: int = 0, n: int = 300, horizon: int = 15,
                  model: str = next(iter(MODELS))) -> dict[str, Any]:
    """Median milliseconds of the Python loop, the rollout on 1 and 2 threads and the floor."""
    import mujoco

    from nmpc_gap.mujoco import FULLPHYSICS, MujocoRollout

    path = MODELS[model]()
    r1, r2 = MujocoRollout(path, nthread=1), MujocoRollout(path, nthread=2)
    bare = MujocoRollout(path, nthread=0)
    m = r1.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    d.qpos[:] = rng.uniform(-0.5, 0.5, m.nq)
    mujoco.mj_forward(m, d)
    x0 = r1.initial_state(d)
    low = np.where(np.isfinite(r1.ctrl_low), r1.ctrl_low, -1.0)  # unlimited: [-1, 1]
    high = np.where(np.isfinite(r1.ctrl_high), r1.ctrl_high, 1.0)
    Z = rng.uniform(np.tile(low, horizon), np.tile(high, horizon), (n, horizon * m.nu))
    U = Z.reshape(n, horizon, m.nu)
    out = np.empty((n, horizon + 1, r1.nstate))

    def python_loop() -> None:
        for i in range(n):
            mujoco.mj_setState(m, d, x0, FULLPHYSICS)
            out[i, 0] = x0
            for j in range(horizon):
                d.ctrl[:] = U[i, j]
                mujoco.mj_step(m, d)
                mujoco.mj_getState(m, d, out[i, j + 1], FULLPHYSICS)

    long_z = Z.reshape(1, n * horizon * m.nu)  # one sequence of all n * H controls
    fns = {"python_loop": python_loop, "rollout_1_thread": lambda: r1(x0, Z),
           "rollout_2_threads": lambda: r2(x0, Z), "bare_steps_1_thread": lambda: bare(x0, long_z)}
    repeats = 5 if quick else 21
    times: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(2):
        for f in fns.values():
            f()
    for _ in range(repeats):  # interleaved, so a burst of load hits every method alike
        for k, f in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            f()
            times[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    med = {k: float(np.median(v) * 1e3) for k, v in times.items()}
    med_cpu = {k: float(np.median(v) * 1e3) for k, v in cpu.items()}
    floor = med["bare_steps_1_thread"] / 2
    for r in (r1, r2, bare):
        r.close()
    return {
        "model": model, "n": n, "horizon": horizon,
        "repeats": repeats, "median_ms": med, "median_cpu_ms": med_cpu,
        "bare_step_us": med["bare_steps_1_thread"] * 1e3 / (n * horizon),
        "floor_2_threads_ms": floor,
        "speedup_over_python": med["python_loop"] / med["rollout_2_threads"],
        "over_floor": med["rollout_2_threads"] / floor,
        "speedup_pass": bool(med["python_loop"] / med["rollout_2_threads"] >= SPEEDUP_TARGET),
        "floor_pass": bool(med["rollout_2_threads"] / floor <= FLOOR_TARGET),
    }


def closed_loop_peers(*, quick: bool = False, seed: int = 0, n_samples: int = 300,
                      certify_every: int = 5, certify_samples: int = 1000) -> dict[str, Any]:
    """Every controller on the same arm episodes, MuJoCo as the robot (module docstring)."""
    from nmpc_gap.bench import mujoco_peers as mp
    from nmpc_gap.certify.aposteriori import certify_solution
    from nmpc_gap.mujoco import ArmObstacleFamily
    from nmpc_gap.mujoco.closed_loop import run_closed_loop

    family = ArmObstacleFamily(nthread=2)
    model = family.rollout().model
    n_episodes, max_controls = (1, 8) if quick else (6, 100)
    if quick:
        certify_every, certify_samples = 4, 200
    rows: dict[str, Any] = {}
    classes: list[Any] = [mp.OursStep, mp.PredictiveSamplingStep]
    notes = []
    if mp.mppi_available():
        classes.append(mp.MPPIStep)
    else:
        notes.append('pytorch_mppi: skipped, not installed (pip install torch==2.13.0, then '
                     'pip install "nmpc-gap[peers]").')
        rows[mp.MPPIStep.name] = {"available": False}
    certifier = family.controller(n_samples)
    for cls in classes:
        ctrl = cls(family, n_samples, seed)
        seconds: list[float] = []
        pct: list[float] = []
        costs, success, contacts = [], [], []
        for ep in range(n_episodes):
            x0, params = family.scenario(np.random.default_rng([seed, ep]))
            ctrl.reset(ep)
            count = [0]

            def solve(x: np.ndarray, p: dict[str, Any], ctrl: Any = ctrl,
                      count: list[int] = count, ep: int = ep, seconds: list[float] = seconds,
                      pct: list[float] = pct) -> np.ndarray:
                t0 = time.perf_counter()
                z = ctrl(x, p)
                seconds.append(time.perf_counter() - t0)
                if count[0] % certify_every == 0:
                    prob = certifier.problem(x, params=p)
                    cert = certify_solution(prob.cost, prob.space, z, certify_samples,
                                            rng=np.random.default_rng([seed, ep, count[0], 7]))
                    pct.append(cert.percentile)
                count[0] += 1
                return z[: model.nu]

            res = run_closed_loop(solve, model, x0, params,
                                  steps_per_control=family.steps_per_control,
                                  max_controls=max_controls)
            costs.append(res.task_cost)
            success.append(res.success)
            contacts.append(res.max_contacts)
        rows[cls.name] = {
            "available": True,
            "median_ms": float(np.median(seconds) * 1e3),
            "p95_ms": float(np.percentile(seconds, 95) * 1e3),
            "task_cost_mean": float(np.mean(costs)),
            "success_rate": float(np.mean(success)),
            "episodes_with_contact": int(np.sum(np.array(contacts) > 0)),
            "certified_percentile_median": float(np.median(pct)),
            "certified_percentile_min": float(np.min(pct)),
            "n_certified": len(pct),
        }
    return {"n_episodes": n_episodes, "max_controls": max_controls, "n_samples": n_samples,
            "certify_every": certify_every, "certify_samples": certify_samples,
            "controllers": rows, "notes": notes}


def peers_report(res: dict[str, Any]) -> str:
    """Markdown table of :func:`closed_loop_peers`."""
    rows = []
    for name, r in res["controllers"].items():
        if not r["available"]:
            rows.append([name, "-", "-", "-", "-", "-", "-"])
            continue
        rows.append([name, f"{r['median_ms']:.1f}", f"{r['p95_ms']:.1f}",
                     f"{r['task_cost_mean']:.3f}", f"{r['success_rate']:.0%}",
                     str(r["episodes_with_contact"]),
                     f"{r['certified_percentile_median']:.3f} "
                     f"(min {r['certified_percentile_min']:.3f})"])
    return (
        f"MuJoCo arm family in closed loop ({res['n_episodes']} episodes, at most "
        f"{res['max_controls']} controls of 0.05 s, {res['n_samples']} samples per step for "
        "every controller, the same rollout and augmented cost):\n\n"
        + markdown_table(["controller", "median step (ms)", "p95 (ms)",
                          "task cost (mean tip distance, m)", "success", "episodes with contact",
                          f"certified percentile, median (certify_solution, N = "
                          f"{res['certify_samples']}, c = 0.95)"], rows)
        + ("\n\n" + " ".join(res["notes"]) if res["notes"] else "") + "\n"
    )


def run(*, quick: bool = False, seed: int = 0) -> dict[str, Any]:
    """Rollout speed and the closed-loop peers."""
    import os

    load0 = os.getloadavg()
    speed = [rollout_speed(quick=quick, seed=seed, model=k) for k in MODELS]
    peers = closed_loop_peers(quick=quick, seed=seed)
    return {"rollout": speed, "peers": peers, "machine": machine_info(),
            "load_average": [list(load0), list(os.getloadavg())],
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def speed_report(s: dict[str, Any]) -> str:
    """Markdown table of one :func:`rollout_speed`."""
    med, cpu = s["median_ms"], s.get("median_cpu_ms", {})

    def c(k: str) -> str:
        return f"{cpu[k]:.2f}" if k in cpu else "-"

    rows = [["Python loop of mj_setState / mj_step / mj_getState", f"{med['python_loop']:.2f}",
             "1.00x", c("python_loop")],
            ["MujocoRollout, 1 thread", f"{med['rollout_1_thread']:.2f}",
             f"{med['python_loop'] / med['rollout_1_thread']:.2f}x", c("rollout_1_thread")],
            ["MujocoRollout, 2 threads", f"{med['rollout_2_threads']:.2f}",
             f"{s['speedup_over_python']:.2f}x", c("rollout_2_threads")],
            [f"floor: {s['n'] * s['horizon']} bare mj_step ({s['bare_step_us']:.2f} us in C) / "
             "2 threads", f"{s['floor_2_threads_ms']:.2f}",
             f"{med['python_loop'] / s['floor_2_threads_ms']:.2f}x",
             f"{cpu['bare_steps_1_thread']:.2f} (1 thread)" if cpu else "-"]]
    return (
        f"MuJoCo rollouts of {s['n']} sequences x {s['horizon']} steps on `{s['model']}` "
        f"(medians of {s['repeats']} interleaved repeats):\n\n"
        + markdown_table(["method", "median wall (ms)", "speed-up over the Python loop",
                          "median CPU (ms, all threads)"], rows)
        + f"\n\nMujocoRollout on 2 threads: {s['speedup_over_python']:.2f}x the Python loop "
        f"(target >= {SPEEDUP_TARGET}x: {'pass' if s['speedup_pass'] else 'fail'}), "
        f"{s['over_floor']:.2f}x the floor (target <= {FLOOR_TARGET}x: "
        f"{'pass' if s['floor_pass'] else 'fail'}).\n\n"
    )


def report(res: dict[str, Any]) -> str:
    """Markdown summary of :func:`run`."""
    m = res["machine"]
    return (
        "".join(speed_report(s) for s in res["rollout"])
        + peers_report(res["peers"])
        + f"\nMachine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy "
        f"{m['numpy']}; load average {res['load_average'][0][0]:.1f} at the start, "
        f"{res['load_average'][1][0]:.1f} at the end ({res['utc']}).\n"
    )
