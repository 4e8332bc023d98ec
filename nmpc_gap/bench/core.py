"""``nmpc-gap bench core``: one trial of the paper's benchmark-table procedure on 2-D Rastrigin.

A trial is: draw N_p = 300 uniform samples, evaluate, take the best (Theorem 1), build the
best-10 % subset, draw N_v = 300 more, evaluate, bound the gap (Theorem 2). Single-call: one
:func:`~nmpc_gap.certified_minimize` (one draw of the 600 decisions); the same trial as two
calls, ``percentile_minimize`` then ``bound_gap``, is timed beside it. Batched: 100 trials per
``percentile_minimize_batch`` / ``bound_gap_batch`` pair.

The floor is the work a trial cannot avoid: drawing its own decisions and evaluating the cost on
them, on samples just drawn. The figure of merit (issue 16) is the median time of a trial over
the median time of that floor, "draw the trial's samples, as the trial draws them, and evaluate
the cost on them as the trial does" (single call: one draw of N_p + N_v and the two halves
evaluated; two calls and batched: a draw of N_p and one of N_v, each evaluated), timed in
blocks interleaved with the trials in the same run: target <= 1.25x single-call, <= 1.1x
batched. The older, stricter reading is reported beside it: the evaluations alone (floor minus
the median time of the draws), against which the trial's own draw counts as overhead.

A third reading times the evaluations inside the trial itself (the cost wrapped in a timer: per
trial, the time in its two cost calls against the rest, which includes the trial's draw and the
wrapper's clock calls). (Evaluating one fixed array over and over is
not the same work: on this machine numpy's vectorised ``cos`` runs about 30 % faster on 300
points it has just seen, and a fixed 30 000-point batch stays in cache where fresh ones do not;
those figures are reported too, as ``*_fixed_evals_ms``, and would understate or overstate the
floor.)
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from nmpc_gap.bench.timing import machine_info, time_call
from nmpc_gap.certify.gap import bound_gap, bound_gap_batch, certified_minimize
from nmpc_gap.certify.percentile import percentile_minimize, percentile_minimize_batch
from nmpc_gap.experiments.functions import get_benchmark
from nmpc_gap.reporting import markdown_table

PAPER_MS_PER_TRIAL = 5.18
SINGLE_TARGET = 1.25
"""Issue 16: a single-call trial <= 1.25x its own draw and evaluations."""
BATCHED_TARGET = 1.1
"""Issue 16: a batched trial <= 1.1x its own draws and evaluations."""


def _interleaved(fns: dict[str, Any], repeats: int, blocks: int = 10,
                 warmup: int = 5) -> dict[str, float]:
    """Median seconds per call of each function, timed in alternating blocks."""
    times: dict[str, list[np.ndarray]] = {k: [] for k in fns}
    for _ in range(blocks):
        for k, fn in fns.items():
            times[k].append(time_call(fn, repeats=max(1, repeats // blocks), warmup=warmup))
    return {k: float(np.median(np.concatenate(v))) for k, v in times.items()}


def _mode(cost: Any, space: Any, n_p: int, n_v: int, trials: int, repeats: int,
          g: np.random.Generator, warmup: int) -> dict[str, float]:
    """Trial, floor and fixed-array figures (seconds per trial) for ``trials`` per call."""
    x1 = space.sample(n_p * trials, g)
    x2 = space.sample(n_v * trials, g)

    def draw_and_evaluate() -> None:  # as the two calls and the batched pair draw
        cost(space.sample(n_p * trials, g))
        cost(space.sample(n_v * trials, g))

    def draw() -> None:
        space.sample(n_p * trials, g)
        space.sample(n_v * trials, g)

    def fixed() -> None:
        cost(x1)
        cost(x2)

    fns: dict[str, Any] = {}
    if trials == 1:
        def one_call() -> None:
            certified_minimize(cost, space, n_p, n_v, rng=g)

        def two_calls() -> None:
            r = percentile_minimize(cost, space, n_p, rng=g)
            bound_gap(cost, space, r, n_v, rng=g)

        def draw_once_and_evaluate() -> None:  # as certified_minimize draws: once
            x = space.sample(n_p + n_v, g)
            cost(x[:n_p])
            cost(x[n_p:])

        def draw_once() -> None:
            space.sample(n_p + n_v, g)

        fns.update(trial=one_call, two_calls=two_calls, floor=draw_once_and_evaluate,
                   floor_draw=draw_once)
    else:
        def trial() -> None:
            b = percentile_minimize_batch(cost, space, n_p, trials, rng=g)
            bound_gap_batch(cost, space, b, n_v, rng=g)

        fns.update(trial=trial)
    fns.update(draw_and_evaluate=draw_and_evaluate, draw=draw, fixed=fixed)
    t = _interleaved(fns, repeats, warmup=warmup)
    floor = t.get("floor", t["draw_and_evaluate"])
    draw_t = t.get("floor_draw", t["draw"])
    out = {
        "trial": t["trial"] / trials,
        "floor": floor / trials,
        "draw": draw_t / trials,
        "evals": (floor - draw_t) / trials,
        "fixed": t["fixed"] / trials,
    }
    if "two_calls" in t:
        out["two_calls"] = t["two_calls"]
        out["two_calls_floor"] = t["draw_and_evaluate"]
    return out


def _in_situ(cost: Any, space: Any, n_p: int, n_v: int, repeats: int,
             g: np.random.Generator) -> dict[str, float]:
    """Per-trial time inside and outside the cost calls of ``certified_minimize`` (medians).

    The second reading of "its own evaluations": the cost is wrapped in a timer and each
    trial's time is split into the time spent in its two cost calls and the rest (the
    library's work, plus the wrapper's two clock calls per evaluation, so slightly overstated).
    """
    clock = time.perf_counter
    inside = [0.0]

    def timed_cost(X: np.ndarray) -> np.ndarray:
        t0 = clock()
        out = cost(X)
        inside[0] += clock() - t0
        return out

    tot, ins = np.empty(repeats), np.empty(repeats)
    for _ in range(5):
        certified_minimize(timed_cost, space, n_p, n_v, rng=g)
    for r in range(repeats):
        inside[0] = 0.0
        t0 = clock()
        certified_minimize(timed_cost, space, n_p, n_v, rng=g)
        tot[r] = clock() - t0
        ins[r] = inside[0]
    return {"trial": float(np.median(tot)), "inside": float(np.median(ins)),
            "outside": float(np.median(tot - ins))}


def run(
    *,
    quick: bool = False,
    repeats: int = 2000,
    batch_trials: int = 100,
    batch_repeats: int = 300,
    seed: int = 0,
) -> dict[str, Any]:
    """Measure single-call and batched trials against their cost-evaluation floor.

    The trial and the floor's parts are timed in alternating blocks so machine noise hits them
    alike; ``quick`` takes a tenth of the repeats (smoke test).
    """
    if quick:
        repeats, batch_repeats = repeats // 10, batch_repeats // 10
    f = get_benchmark("rastrigin2")
    cost, space = f.cost, f.space
    n_p = n_v = 300
    g = np.random.default_rng(seed)
    single = _mode(cost, space, n_p, n_v, 1, repeats, g, warmup=5)
    batched = _mode(cost, space, n_p, n_v, batch_trials, batch_repeats, g, warmup=1)
    situ = _in_situ(cost, space, n_p, n_v, repeats, g)
    return {
        "function": f.name,
        "n_p": n_p,
        "n_v": n_v,
        "subset": "best 10 %",
        "single_trial_ms": single["trial"] * 1e3,
        "single_floor_ms": single["floor"] * 1e3,
        "single_draw_ms": single["draw"] * 1e3,
        "single_floor_ratio": single["trial"] / single["floor"],
        "single_evals_ms": single["evals"] * 1e3,
        "single_ratio": single["trial"] / single["evals"],
        "single_fixed_evals_ms": single["fixed"] * 1e3,
        "in_situ_trial_ms": situ["trial"] * 1e3,
        "in_situ_evals_ms": situ["inside"] * 1e3,
        "in_situ_library_ms": situ["outside"] * 1e3,
        "in_situ_ratio": situ["trial"] / situ["inside"],
        "two_calls_trial_ms": single["two_calls"] * 1e3,
        "two_calls_floor_ms": single["two_calls_floor"] * 1e3,
        "two_calls_floor_ratio": single["two_calls"] / single["two_calls_floor"],
        "two_calls_ratio": single["two_calls"] / single["evals"],
        "batched_trial_ms": batched["trial"] * 1e3,
        "batched_floor_ms": batched["floor"] * 1e3,
        "batched_draw_ms": batched["draw"] * 1e3,
        "batched_floor_ratio": batched["trial"] / batched["floor"],
        "batched_evals_ms": batched["evals"] * 1e3,
        "batched_ratio": batched["trial"] / batched["evals"],
        "batched_fixed_evals_ms": batched["fixed"] * 1e3,
        "batch_trials": batch_trials,
        "targets": {"single_floor_ratio": SINGLE_TARGET, "batched_floor_ratio": BATCHED_TARGET},
        "paper_ms": PAPER_MS_PER_TRIAL,
        "speedup_single_vs_paper": PAPER_MS_PER_TRIAL / (single["trial"] * 1e3),
        "speedup_batched_vs_paper": PAPER_MS_PER_TRIAL / (batched["trial"] * 1e3),
        "machine": machine_info(),
    }


def _us(ms: float | None) -> str:
    return "" if ms is None else f"{ms * 1e3:.1f} us"


def _x(ratio: float | None) -> str:
    return "" if ratio is None else f"{ratio:.2f}x"


def report(res: dict[str, Any]) -> str:
    """Markdown summary of :func:`run`."""
    targets = res.get("targets", {})

    def target(key: str) -> str:
        return f"<= {targets[key]}x" if key in targets else ""

    rows = [
        [
            "single call (`certified_minimize`)",
            _us(res["single_trial_ms"]),
            _us(res.get("single_floor_ms")),
            _x(res.get("single_floor_ratio")),
            target("single_floor_ratio"),
            _us(res["single_evals_ms"]),
            _x(res["single_ratio"]),
            f"{res['speedup_single_vs_paper']:.0f}x",
        ],
        *([[
            "single call, evaluations timed inside the trial",
            _us(res["in_situ_trial_ms"]),
            "",
            "",
            "",
            f"{_us(res['in_situ_evals_ms'])} (in the trial)",
            _x(res["in_situ_ratio"]),
            "",
        ]] if "in_situ_trial_ms" in res else []),
        *([[
            "two calls (`percentile_minimize` + `bound_gap`)",
            _us(res["two_calls_trial_ms"]),
            _us(res.get("two_calls_floor_ms")),
            _x(res.get("two_calls_floor_ratio")),
            "",
            _us(res["single_evals_ms"]),
            _x(res["two_calls_ratio"]),
            f"{res['paper_ms'] / res['two_calls_trial_ms']:.0f}x",
        ]] if "two_calls_trial_ms" in res else []),
        [
            f"batched ({res['batch_trials']} trials/call)",
            _us(res["batched_trial_ms"]),
            _us(res.get("batched_floor_ms")),
            _x(res.get("batched_floor_ratio")),
            target("batched_floor_ratio"),
            _us(res["batched_evals_ms"]),
            _x(res["batched_ratio"]),
            f"{res['speedup_batched_vs_paper']:.0f}x",
        ],
    ]
    m = res["machine"]
    rep = (
        "\n\nThe floor is the trial's own draw and two evaluations, on samples just drawn "
        "(a single call draws its N_p + N_v decisions at once, the two calls and the batched "
        "pair draw N_p and N_v apart); the evaluations alone are that floor minus the time of "
        "the draws, so the trial's draw counts against it there. The same evaluations on one "
        f"fixed pair of arrays take {_us(res['single_fixed_evals_ms'])} single and "
        f"{_us(res['batched_fixed_evals_ms'])} per trial batched."
        if "single_fixed_evals_ms" in res else ""
    )
    return (
        "One trial of the benchmark-table procedure, 2-D Rastrigin, N_p = N_v = 300, best-10 % "
        "subset (medians of interleaved blocks in one run).\n\n"
        + markdown_table(
            [
                "mode",
                "trial",
                "its draw + 2 cost evaluations",
                "ratio",
                "target",
                "its 2 evaluations alone",
                "ratio",
                "speed-up vs paper's 5.18 ms",
            ],
            rows,
        )
        + rep
        + f"\n\nMachine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, "
        f"numpy {m['numpy']}.\n"
    )
