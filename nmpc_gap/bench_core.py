"""``nmpc-gap bench core``: one trial of the paper's benchmark-table procedure on 2-D Rastrigin.

A trial is: draw N_p = 300 uniform samples, evaluate, take the best (Theorem 1), build the
best-10 % subset, draw N_v = 300 more, evaluate, bound the gap (Theorem 2). The floor is the two
cost evaluations themselves, so the figure of merit is the ratio of a trial's time to the time of
its own N_p + N_v cost evaluations (target <= 1.5x single-call, <= 1.2x batched).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .benchmarking import machine_info, markdown_table, time_call
from .functions import get_benchmark
from .gap import bound_gap, bound_gap_batch
from .percentile import percentile_minimize, percentile_minimize_batch

PAPER_MS_PER_TRIAL = 5.18


def run(
    *,
    quick: bool = False,
    repeats: int = 2000,
    batch_trials: int = 100,
    batch_repeats: int = 300,
    seed: int = 0,
) -> dict[str, Any]:
    """Measure single-call and batched trials against their cost-evaluation floor.

    The two are timed in alternating blocks so machine noise hits both alike; ``quick`` takes
    a tenth of the repeats (smoke test).
    """
    if quick:
        repeats, batch_repeats = repeats // 10, batch_repeats // 10
    f = get_benchmark("rastrigin2")
    cost, space = f.cost, f.space
    n_p = n_v = 300
    g = np.random.default_rng(seed)
    x1 = space.sample(n_p, g)
    x2 = space.sample(n_v, g)

    def evals() -> None:
        cost(x1)
        cost(x2)

    def trial() -> None:
        r = percentile_minimize(cost, space, n_p, rng=g)
        bound_gap(cost, space, r, n_v, rng=g)

    # interleave the two measurements so machine noise hits both alike
    ev, tr = [], []
    for _ in range(10):
        ev.append(time_call(evals, repeats=repeats // 10))
        tr.append(time_call(trial, repeats=repeats // 10))
    t_eval = float(np.median(np.concatenate(ev)))
    t_trial = float(np.median(np.concatenate(tr)))

    xb1 = space.sample(n_p * batch_trials, g)
    xb2 = space.sample(n_v * batch_trials, g)

    def batch_evals() -> None:
        cost(xb1)
        cost(xb2)

    def batch_trial() -> None:
        b = percentile_minimize_batch(cost, space, n_p, batch_trials, rng=g)
        bound_gap_batch(cost, space, b, n_v, rng=g)

    bev, btr = [], []
    for _ in range(10):
        bev.append(time_call(batch_evals, repeats=batch_repeats // 10, warmup=1))
        btr.append(time_call(batch_trial, repeats=batch_repeats // 10, warmup=1))
    tb_eval = float(np.median(np.concatenate(bev))) / batch_trials
    tb_trial = float(np.median(np.concatenate(btr))) / batch_trials
    return {
        "function": f.name,
        "n_p": n_p,
        "n_v": n_v,
        "subset": "best 10 %",
        "single_trial_ms": t_trial * 1e3,
        "single_evals_ms": t_eval * 1e3,
        "single_ratio": t_trial / t_eval,
        "batched_trial_ms": tb_trial * 1e3,
        "batched_evals_ms": tb_eval * 1e3,
        "batched_ratio": tb_trial / tb_eval,
        "batch_trials": batch_trials,
        "paper_ms": PAPER_MS_PER_TRIAL,
        "speedup_single_vs_paper": PAPER_MS_PER_TRIAL / (t_trial * 1e3),
        "speedup_batched_vs_paper": PAPER_MS_PER_TRIAL / (tb_trial * 1e3),
        "machine": machine_info(),
    }


def report(res: dict[str, Any]) -> str:
    """Markdown summary of :func:`run`."""
    rows = [
        [
            "single call",
            f"{res['single_trial_ms'] * 1e3:.1f} us",
            f"{res['single_evals_ms'] * 1e3:.1f} us",
            f"{res['single_ratio']:.2f}x",
            "<= 1.5x",
            f"{res['speedup_single_vs_paper']:.0f}x",
        ],
        [
            f"batched ({res['batch_trials']} trials/call)",
            f"{res['batched_trial_ms'] * 1e3:.1f} us",
            f"{res['batched_evals_ms'] * 1e3:.1f} us",
            f"{res['batched_ratio']:.2f}x",
            "<= 1.2x",
            f"{res['speedup_batched_vs_paper']:.0f}x",
        ],
    ]
    m = res["machine"]
    return (
        "One trial of the benchmark-table procedure, 2-D Rastrigin, N_p = N_v = 300, best-10 % "
        "subset (medians).\n\n"
        + markdown_table(
            [
                "mode",
                "trial",
                "its 2 cost evaluations",
                "ratio",
                "target",
                "speed-up vs paper's 5.18 ms",
            ],
            rows,
        )
        + f"\n\nMachine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, "
        f"numpy {m['numpy']}.\n"
    )
