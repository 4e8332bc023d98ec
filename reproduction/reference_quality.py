"""Reference quality and the doorway certificate's coverage (issue 24; REPRODUCTION_FAMILIES.md).

Run from the repository root (it imports the tests' strong multistart,
``tests/calibration/strong_reference.py``, and the README family)::

    python reproduction/reference_quality.py quality doorway 80    # or kinked, readme, bicycle
    python reproduction/reference_quality.py coverage cal 0 459     # calibration environments
    python reproduction/reference_quality.py coverage val 0 1000    # fresh environments
    python reproduction/reference_quality.py tables                 # the markdown tables

``quality``: on instance ``i`` (``SeedSequence(424242, spawn_key=(i,))``, four children for the
scene and the three searches) the old default (``family_reference``), the new default
(``default_reference``) and the strong multistart, with CPU seconds (``time.process_time``).
``coverage``: the doorway's environments as calibration computes them
(``calibration/family_environments.py``: scene stream ``(i, 0)``, reference ``(i, 1)``,
percentile solve ``(i, 3, 300)``; validation ``(2**31, j, ...)``): the percentile cost at
N_p = 300, the new and old defaults, and on fresh ones the strong multistart. Results go to
``$REFERENCE_RUNS`` (default ``./reference_runs``) as JSON, saved every 10 environments.
"""

from __future__ import annotations

import glob
import json
import os
import sys
import time

import numpy as np
from scipy import stats

sys.path.insert(0, "tests/calibration")
OUT = os.environ.get("REFERENCE_RUNS", "reference_runs")
SCENE, REF, PCT, NP = 0, 1, 3, 300


def families():
    from readme_family import GoalPastObstacle

    from nmpc_gap.families import BicycleCorridor, Doorway, KinkedCorridor
    return {"doorway": Doorway(), "kinked": KinkedCorridor(), "readme": GoalPastObstacle(),
            "bicycle": BicycleCorridor()}


def timed(fn, *args, **kwargs):
    t = time.process_time()
    out = fn(*args, **kwargs)
    return out, time.process_time() - t


def save(out, name):
    os.makedirs(OUT, exist_ok=True)
    with open(f"{OUT}/{name}.json", "w") as fh:
        json.dump(out, fh)


def quality(name, n):
    from strong_reference import strong_optimum

    from nmpc_gap.calibration.family_reference import FamilyReferenceSettings, family_reference
    from nmpc_gap.calibration.structured_reference import default_reference
    fam = families()[name]
    out = []
    for i in range(n):
        a, b, c, d = np.random.SeedSequence(424242, spawn_key=(i,)).spawn(4)
        p = fam.sample(np.random.default_rng(a))
        old, t_old = timed(family_reference, p, FamilyReferenceSettings(),
                           np.random.default_rng(b))
        new, t_new = timed(default_reference, p, np.random.default_rng(c))
        (st, _), t_st = timed(strong_optimum, p, np.random.default_rng(d))
        out.append({"i": i, "old": old.value, "new": new.value, "strong": st, "t_old": t_old,
                    "t_new": t_new, "t_strong": t_st, "source": new.source,
                    "evals": new.figures["evaluations"]})
        if len(out) % 10 == 0:
            save(out, f"{name}_partial")
    save(out, f"{name}_{n}")


def coverage(part, start, stop):
    from strong_reference import strong_optimum

    from nmpc_gap.calibration.family_reference import FamilyReferenceSettings, family_reference
    from nmpc_gap.calibration.structured_reference import default_reference
    from nmpc_gap.certify.percentile import percentile_minimize
    from nmpc_gap.families import Doorway
    root = () if part == "cal" else (2**31,)

    def gen(i, *s):
        return np.random.default_rng(np.random.SeedSequence(0, spawn_key=(*root, i, *s)))

    out = []
    for i in range(start, stop):
        p = Doorway().sample(gen(i, SCENE))
        res = percentile_minimize(p.cost, p.space, NP, rng=gen(i, PCT, NP),
                                  tie_break=p.tie_break)
        new, t_new = timed(default_reference, p, gen(i, REF))
        old, t_old = timed(family_reference, p, FamilyReferenceSettings(), gen(i, REF))
        rec = {"i": i, "J": float(res.cost), "new": new.value, "t_new": t_new,
               "old": old.value, "t_old": t_old}
        if part != "cal":
            (rec["strong"], _), rec["t_strong"] = timed(strong_optimum, p, gen(i, 99))
        out.append(rec)
        if len(out) % 10 == 0:
            save(out, f"coverage_{part}_{start}_{stop}")
    save(out, f"coverage_{part}_{start}_{stop}")


def cp(k, n):
    lo = 0.0 if k == 0 else stats.beta.ppf(0.025, k, n - k + 1)
    hi = 1.0 if k == n else stats.beta.ppf(0.975, k + 1, n - k)
    return lo, hi


def load(pattern_names):
    for f in pattern_names:
        if os.path.exists(f):
            with open(f) as fh:
                return json.load(fh)
    return None


def column(d, key):
    return np.array([r[key] for r in d])


def tables():
    from nmpc_gap.certify.repeated import RepeatedGapCertificate
    val = [r for f in sorted(glob.glob(f"{OUT}/coverage_val_*.json")) for r in load([f])]
    fam = {"doorway (fresh)": val}
    for name, label in [("kinked", "kinked corridor"), ("readme", "README family"),
                        ("bicycle", "BicycleCorridor")]:
        d = load([f"{OUT}/{name}_{n}.json" for n in (80, 50, 40)] + [f"{OUT}/{name}_partial.json"])
        if d:
            fam[label] = d
    print("| family | n | old default beaten > 1 mm / > 1 cm (max) | new default beaten > 1 mm "
          "/ > 1 cm (95 % CP of > 1 mm) | max (new - strong) | new beat strong by > 1 mm | "
          "CPU s per environment, median: old / new / strong |")
    print("|---|---|---|---|---|---|---|")
    for label, d in fam.items():
        o, nw, s = column(d, "old"), column(d, "new"), column(d, "strong")
        n, k = len(d), int(np.sum(nw - s > 1e-3))
        lo, hi = cp(k, n)
        t = [np.median(column(d, key)) for key in ("t_old", "t_new", "t_strong")]
        print(f"| {label} | {n} | {np.mean(o - s > 1e-3):.1%} / {np.mean(o - s > 1e-2):.1%} "
              f"({np.max(o - s):.3f}) | {k / n:.1%} / {np.mean(nw - s > 1e-2):.1%} "
              f"({lo:.3f}-{hi:.3f}) | {np.max(nw - s):.2g} | {int(np.sum(s - nw > 1e-3))} | "
              f"{t[0]:.2f} / {t[1]:.2f} / {t[2]:.2f} |")
    cal = load([f"{OUT}/coverage_cal_0_459.json"])
    J, vJ = column(cal, "J"), column(val, "J")
    g_strong = vJ - np.minimum.reduce([vJ, column(val, "strong"), column(val, "new"),
                                       column(val, "old")])
    m = len(val)
    print(f"\ncalibration R = {len(cal)}, fresh environments {m}")
    for lab in ("new", "old"):
        gaps = J - np.minimum(J, column(cal, lab))
        c = RepeatedGapCertificate.from_gaps(gaps, 0.01)
        k = int(np.sum(g_strong <= c.bound))
        own = vJ - np.minimum(vJ, column(val, lab))
        lo, hi = cp(k, m)
        print(f"{lab} default: bound {c.bound:.4f} (confidence {c.confidence:.4f}); coverage "
              f"against the strong reference {k}/{m} = {k / m:.4f} (95 % CP {lo:.4f}-{hi:.4f});"
              f" against its own reference {np.mean(own <= c.bound):.4f}")
    print(f"fresh gaps against the strong reference: q99 {np.quantile(g_strong, 0.99):.4f}, "
          f"max {g_strong.max():.4f}")


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "quality":
        quality(args[0], int(args[1]))
    elif cmd == "coverage":
        coverage(args[0], int(args[1]), int(args[2]))
    elif cmd == "tables":
        tables()
    else:
        raise SystemExit(f"unknown command {cmd!r}: quality, coverage or tables")
