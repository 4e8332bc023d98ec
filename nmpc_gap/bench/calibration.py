"""``nmpc-gap bench calibration``: wall-clock of the calibration and validation (BENCHMARKS.md).

Measures, on this machine:

* ``nmpc-gap calibrate`` on its defaults (R = 459, N_p = 300, epsilon = 0.01, reference with
  2000 samples + rim grid + exact local search and polish + IPOPT where it can still win, 10 %
  dense check) with 1 and with 2 worker processes; the speed-up from 1 to 2 workers (targets:
  <= 30 s on 2 cores, >= 1.7x);
* the machine's own ceiling for that speed-up: two copies of a fixed CPU-bound job in two
  processes against one copy in one (2.0 on two free cores; a shared host gives less);
* validation throughput with 2 workers on ``validation_environments`` fresh environments
  (environments per second, pool start-up included) and the projected time of the paper's
  50 000 (target <= 6 min on 2 cores), with the time per environment inside a worker.

Benchmarks are not tests: nothing here asserts on time. The load average before and after is
recorded because other processes on the machine change the figures.
"""

from __future__ import annotations

import time
from typing import Any

__all__ = ["run", "report"]

TARGET_CALIBRATION_S = 30.0
TARGET_VALIDATION_S = 6 * 60.0
TARGET_SPEEDUP = 1.7


def _burn(_: int = 0) -> float:
    """A fixed CPU-bound job (Python loop + small numpy calls, like an environment); seconds."""
    import numpy as np

    t0 = time.perf_counter()
    x = 0
    for i in range(3_000_000):
        x += i * i
    a = np.random.default_rng(0).random(2000)
    for _ in range(1500):
        np.cos(a).sum()
    return time.perf_counter() - t0


def parallel_ceiling(workers: int = 2, repeats: int = 5) -> float:
    """How much faster ``workers`` processes finish ``workers`` copies of a CPU-bound job than one
    process finishes one copy, times ``workers``: the speed-up this machine allows right now.

    2.0 on two free cores; less when the cores are shared (a busy neighbour, hyper-threads).
    Medians of ``repeats`` alternating single and parallel runs.
    """
    import statistics
    from concurrent.futures import ProcessPoolExecutor

    single, parallel = [], []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(_burn, range(workers)))  # start the workers
        for _ in range(repeats):
            single.append(_burn())
            t0 = time.perf_counter()
            list(pool.map(_burn, range(workers)))
            parallel.append(time.perf_counter() - t0)
    return workers * statistics.median(single) / statistics.median(parallel)


def run(*, quick: bool = False, seed: int = 0) -> dict[str, Any]:
    """Time calibration (1 and 2 workers) and validation (2 workers); return the figures."""
    from nmpc_gap.bench.timing import machine_info
    from nmpc_gap.calibration.driver import run_calibration
    from nmpc_gap.calibration.executors import available_cpus, load_average
    from nmpc_gap.calibration.validation import validate

    n_env = 60 if quick else 459
    n_val = 100 if quick else 2000
    res: dict[str, Any] = {"machine": machine_info(), "available_cpus": available_cpus(),
                           "quick": quick, "n_environments": n_env, "load_before": load_average()}
    # warm-up: numba's cached kernels, the IPOPT solver and the environment sampler are built
    # once per process; forked workers inherit them, so both timed runs start warm
    run_calibration(4, 300, 0.01, seed=seed + 1, workers=1, progress=False)
    times: dict[int, float] = {}
    runs = {}
    for w in (1, 2):
        t0 = time.perf_counter()
        runs[w] = run_calibration(n_env, 300, 0.01, seed=seed, workers=w, progress=False)
        times[w] = time.perf_counter() - t0
    cert = runs[2].certificate
    same = cert.content() == runs[1].certificate.content()
    ceiling = parallel_ceiling(2)
    env_seconds = {w: sum(r["seconds"] for r in runs[w].records) for w in runs}
    t0 = time.perf_counter()
    val = validate(cert, n_val, workers=2, progress=False)
    t_val = time.perf_counter() - t0
    dc = cert.reference["dense_check"]
    res.update(
        calibration_seconds_1_worker=times[1],
        calibration_seconds_2_workers=times[2],
        speedup=times[1] / times[2],
        parallel_ceiling=ceiling,
        environment_seconds_1_worker=env_seconds[1],
        environment_seconds_2_workers=env_seconds[2],
        contention=env_seconds[2] / env_seconds[1],
        parallel_efficiency=env_seconds[2] / (2 * times[2]),
        identical_certificates=same,
        bound=cert.bound,
        confidence=cert.confidence,
        seconds_per_environment=runs[1].timing["seconds_per_environment"],
        dense_checked=dc["n_checked"],
        dense_beaten=dc["beaten_count"],
        dense_max_beaten_by=dc["max_beaten_by"],
        ipopt=cert.reference["ipopt"],
        validation_environments=n_val,
        validation_seconds=t_val,
        validation_rate=n_val / t_val,
        validation_50000_extrapolated_seconds=50_000 * t_val / n_val,
        validation_seconds_per_environment=val.timing.get("seconds_per_environment"),
        validation_load=val.timing.get("load_average"),
        validation_fraction_under=val.fraction_under,
        validation_cutoff=val.cutoff,
        load_after=load_average(),
    )
    return res


def _fmt_load(v: list[float] | None) -> str:
    return "n/a" if v is None else ", ".join(f"{x:.2f}" for x in v)


def _per_environment(res: dict[str, Any]) -> str:
    t = res.get("validation_seconds_per_environment")
    if t is None:
        return ""
    met = res["validation_50000_extrapolated_seconds"] <= TARGET_VALIDATION_S
    return f"{t * 1e3:.1f} ms per environment in a worker; {'met' if met else 'NOT met'}"


def report(res: dict[str, Any]) -> str:
    """Markdown summary of :func:`run`."""
    from nmpc_gap.reporting import markdown_table

    n = res["n_environments"]
    rows = [
        [f"calibrate R={n}, N_p=300, 1 worker", f"{res['calibration_seconds_1_worker']:.1f} s",
         "", f"{res['seconds_per_environment'] * 1e3:.0f} ms/environment"],
        [f"calibrate R={n}, N_p=300, 2 workers", f"{res['calibration_seconds_2_workers']:.1f} s",
         f"<= {TARGET_CALIBRATION_S:.0f} s (R=459)", ""],
        ["speed-up 1 -> 2 workers", f"{res['speedup']:.2f}x", f">= {TARGET_SPEEDUP}x",
         "identical certificates" if res["identical_certificates"] else "CERTIFICATES DIFFER"],
        ["time in environments, 2 workers / 1 worker",
         f"{res['contention']:.2f}x" if "contention" in res else "n/a", "1.00x ideal",
         "> 1: the cores slow each other down (the machine, not the pool)"],
        ["busy share of the 2 workers",
         f"{res['parallel_efficiency']:.0%}" if "parallel_efficiency" in res else "n/a",
         "100 % ideal", "the rest is pool start-up, batch tails and the parent"],
        ["the machine's own 2-process ceiling (a fixed CPU-bound job)",
         f"{res['parallel_ceiling']:.2f}x" if "parallel_ceiling" in res else "n/a", "2.00x ideal",
         "what two busy processes get from the 2 cores right now"],
        [f"validate {res['validation_environments']} environments, 2 workers",
         f"{res['validation_seconds']:.1f} s", "",
         f"{res['validation_rate']:.1f} environments/s (pool start-up included)"],
        ["validate 50 000, 2 workers (projected from that rate)",
         f"{res['validation_50000_extrapolated_seconds'] / 60:.1f} min",
         f"<= {TARGET_VALIDATION_S / 60:.0f} min", _per_environment(res)],
    ]
    m = res["machine"]
    ip = res["ipopt"]
    return (
        "Offline calibration (Theorem 3) and validation wall-clock"
        + (" (quick)" if res["quick"] else "") + ".\n\n"
        + markdown_table(["what", "measured", "target", "note"], rows)
        + f"\n\nBound (N_p = 300): {res['bound']:.4g} m at confidence {res['confidence']:.4f}; "
        f"validation: P[gap <= bound] = {res['validation_fraction_under']:.4f}, empirical 99 % "
        f"cutoff {res['validation_cutoff']:.4g} m. Dense check: beaten by > 0.1 mm in "
        f"{res['dense_beaten']}/{res['dense_checked']} environments (max "
        f"{res['dense_max_beaten_by']:.2g} m). IPOPT: {ip['solves']} solves, {ip['failures']} "
        f"not converged ({ip['statuses']}).\n\n"
        f"Machine: {m['cpu']}, {res['available_cpus']} CPUs available ({m['cores']} total), "
        f"Python {m['python']}, numpy {m['numpy']}. Load average (1, 5, 15 min) before: "
        f"{_fmt_load(res['load_before'])}; after: {_fmt_load(res['load_after'])}.\n\n"
        "Reproduce: `nmpc-gap bench calibration` (or `nmpc-gap calibrate --workers 1` / "
        "`--workers 2`, and `nmpc-gap validate nmpc-gap-calibration/certificate_np300.json "
        "--environments 50000 --workers 2`).\n"
    )
