"""The core's results are those of the code before the speed work of issue 16, on any CPU.

``data/core_results.json.gz`` holds what the implementation *before* the hot paths of
``certified_minimize`` / ``bound_gap`` / ``percentile_minimize(_batch)`` / ``bound_gap_batch``
were reworked returned (the code of commit 04614b6; first recorded as SHA-256 digests on an
AVX-512 machine, re-recorded as values by ``python tests/core/test_results_unchanged.py`` from
code that reproduced every one of those digests, so the values are the old code's). Every case
runs a fixed seed on a fixed problem and records every field of the returned objects: types,
dtypes, shapes, integers, strings and booleans exactly, floats as values. The comparison:

- floats within ``RTOL = 1e-12`` and ``ATOL = 1e-11``: the costs are the benchmark functions
  (sums of at most 10 terms of size <= 100 with ``sin``/``cos``/``exp``/``sqrt``, whose numpy
  SIMD kernels differ by a few ulp between AVX-512, AVX2 and the baseline: at most ~1e-13
  absolute, and the certificate's fields are a few more operations on them); a changed
  algorithm moves them by far more (a different sample, subset or variance);
- ``-0.0 == 0.0``: x86-simd-sort orders signed zeros differently at each SIMD level, so the
  ``signed_zeros`` costs (plateaus of +0.0 and -0.0) compare by value; they still catch a change
  of sorting or selection that changes values or their order;
- a chosen ``index`` exactly, except a near tie: the recorded costs at the recorded and the
  computed index differ, but by no more than the tolerance (exact ties are decided by the
  deterministic tie rule, so they must match); at most ``MAX_NEAR_TIES`` per case.
"""

from __future__ import annotations

import gzip
import json
import pathlib
import sys
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from nmpc_gap import (
    Box,
    Finite,
    Permutations,
    bound_gap,
    bound_gap_batch,
    certified_minimize,
    percentile_minimize,
    percentile_minimize_batch,
)
from nmpc_gap.certify.subsets import subset_costs
from nmpc_gap.experiments.functions import get_benchmark

if __name__ == "__main__":  # run as a script: golden.py sits in tests/
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from golden import close_mask, scalar_close  # noqa: E402

pytestmark = pytest.mark.golden

DATA = pathlib.Path(__file__).parent / "data" / "core_results.json.gz"
RTOL = 1e-12
ATOL = 1e-11
MAX_NEAR_TIES = 1


def _array(a: Any) -> Any:
    if a is None:
        return None
    a = np.asarray(a)
    data = a.ravel().tolist() if a.dtype.kind in "fbiu" else [str(v) for v in a.ravel()]
    return {"array": str(a.dtype), "shape": list(a.shape), "data": data}


def _scalar(v: Any) -> Any:
    """A scalar with its Python/numpy type, so an int turning into a float is a change."""
    if v is None:
        return None
    if isinstance(v, float | np.floating):
        return [type(v).__name__, float(v)]
    return [type(v).__name__, v if isinstance(v, str | bool) else int(v)]


def _percentile(r: Any) -> dict[str, Any]:
    return {
        "type": type(r).__name__,
        "x": _array(r.x),
        "cost": _scalar(r.cost),
        "index": _scalar(r.index),
        "samples": _array(r.samples),
        "costs": _array(r.costs),
        "n_samples": _scalar(r.n_samples),
        "confidence_0.01": _scalar(r.confidence(0.01)),
    }


def _batch(b: Any) -> dict[str, Any]:
    return {
        "type": type(b).__name__,
        **{k: _array(getattr(b, k)) for k in ("x", "cost", "index", "samples", "costs")},
        "n_samples": _scalar(b.n_samples),
        "n_trials": _scalar(b.n_trials),
        "item0": _percentile(b[0]),
    }


_GAP_ARRAYS = ("samples", "values", "subset_values", "variances")
_GAP_SCALARS = ("bound", "epsilon", "confidence", "n_samples", "subset_size", "subset_rule",
                "subset_fraction", "solution_cost", "n_percentile_samples", "p_hat", "p_lower",
                "p_confidence", "reference_value", "fairness_samples", "fairness_supported",
                "optimum_lower_bound")


def _as_set(a: Any) -> Any:
    """``subset_values`` are "in no particular order": ``np.partition`` orders them differently
    at each SIMD level, so they are recorded (and compared) sorted, as the set they are."""
    return None if a is None else np.sort(a, axis=-1)


def _gap(c: Any) -> dict[str, Any]:
    out = {"type": type(c).__name__, "to_dict": c.to_dict()}
    out.update({k: _array(_as_set(getattr(c, k)) if k == "subset_values" else getattr(c, k))
                for k in _GAP_ARRAYS})
    out.update({k: _scalar(getattr(c, k)) for k in _GAP_SCALARS})
    return out


def _gap_batch(b: Any) -> dict[str, Any]:
    out = {"type": type(b).__name__, "len": len(b)}
    out.update({k: _array(_as_set(getattr(b, k)) if k == "subset_values" else getattr(b, k))
                for k in ("bounds", "subset_values", "values", "subsets", "variances")})
    out.update({k: _scalar(getattr(b, k)) for k in ("epsilon", "confidence", "n_samples",
                                                    "subset_size", "subset_rule")})
    return out


def _plateau(X: np.ndarray) -> np.ndarray:
    """A cost with many exact ties (rounded Rastrigin), for ``tie_break``."""
    return np.floor(get_benchmark("rastrigin2").cost(X) / 8.0)


def _with_nan(X: np.ndarray) -> np.ndarray:
    y = get_benchmark("himmelblau").cost(X)
    y[::7] = np.nan
    y[3::11] = np.inf
    return y


def _signed_zeros(X: np.ndarray) -> np.ndarray:
    """Plateaus of +0.0 and -0.0 (equal, but not the same bits) and a few other costs."""
    y = np.where(X[:, 0] > 0.0, -0.0, 0.0)
    return np.where(X[:, 1] > 2.0, X[:, 1] - 2.0, y)


def _signed_zeros_below(X: np.ndarray) -> np.ndarray:
    """Costs at most zero, whose largest values are +0.0 and -0.0."""
    return -_signed_zeros(-X)


def _zero_plateau(X: np.ndarray) -> np.ndarray:
    """Every cost zero, half of them -0.0: the bound's sign follows the extremes' signs."""
    return np.where(X[:, 0] > 0.0, -0.0, 0.0)


def _tour_cost(X: np.ndarray) -> np.ndarray:
    w = np.arange(X.shape[1], dtype=float) + 1.0
    return np.abs(np.diff(X, axis=1)).astype(float) @ w[1:] + 0.25 * X[:, 0]


def _problems() -> dict[str, tuple[Callable[[np.ndarray], np.ndarray], Any]]:
    r2, r10, lv = (get_benchmark(n) for n in ("rastrigin2", "rastrigin10", "levi13"))
    return {
        "rastrigin2": (r2.cost, r2.space),
        "rastrigin10": (r10.cost, r10.space),
        "levi13_rect": (lv.cost, Box([-10.0, -3.0], [10.0, 4.5])),
        "plateau": (_plateau, r2.space),
        "signed_zeros": (_signed_zeros, r2.space),
        "nan": (_with_nan, get_benchmark("himmelblau").space),
        "finite": (lambda X: (X[:, 0] - 3.0) ** 2 + 0.5 * X[:, 1],
                   Finite(np.stack(np.meshgrid(np.arange(9.0), np.arange(4.0)), -1)
                          .reshape(-1, 2))),
        "tours": (_tour_cost, Permutations(7, fixed_first=0)),
    }


def _cases() -> dict[str, Callable[[], dict[str, Any]]]:
    p = _problems()
    cases: dict[str, Callable[[], dict[str, Any]]] = {}

    def add(name: str, fn: Callable[[], dict[str, Any]]) -> None:
        cases[name] = fn

    for seed in (0, 1, 12345):
        for rule in ("best", "random", "all"):
            for prob in ("rastrigin2", "levi13_rect", "finite", "tours", "signed_zeros"):
                cost, space = p[prob]

                def cm(cost=cost, space=space, seed=seed, rule=rule) -> dict[str, Any]:
                    r, c = certified_minimize(cost, space, 300, 300, subset_rule=rule, rng=seed)
                    return {"result": _percentile(r), "cert": _gap(c)}

                add(f"certified_minimize/{prob}/{rule}/{seed}", cm)

                def pb(cost=cost, space=space, seed=seed, rule=rule) -> dict[str, Any]:
                    g = np.random.default_rng(seed)
                    r = percentile_minimize(cost, space, 120, rng=g)
                    c = bound_gap(cost, space, r, 90, subset=0.2, subset_rule=rule,
                                  epsilon=0.05, rng=g)
                    return {"result": _percentile(r), "cert": _gap(c)}

                add(f"percentile+bound_gap/{prob}/{rule}/{seed}", pb)

                def bb(cost=cost, space=space, seed=seed, rule=rule) -> dict[str, Any]:
                    g = np.random.default_rng(seed)
                    b = percentile_minimize_batch(cost, space, 60, 25, rng=g)
                    gb = bound_gap_batch(cost, space, b, 45, subset=0.1, subset_rule=rule,
                                         epsilon=0.02, rng=g)
                    return {"batch": _batch(b), "gaps": _gap_batch(gb),
                            "subset_costs": _array(subset_costs(b.costs, 0.1, rule, 7))}

                add(f"batch/{prob}/{rule}/{seed}", bb)

        def r10(seed=seed) -> dict[str, Any]:
            cost, space = p["rastrigin10"]
            r, c = certified_minimize(cost, space, 300, 300, subset=0.05, epsilon=0.003,
                                      rng=seed)
            return {"result": _percentile(r), "cert": _gap(c)}

        add(f"certified_minimize/rastrigin10/{seed}", r10)

        def tie(seed=seed) -> dict[str, Any]:
            cost, space = p["plateau"]
            tb = lambda X: np.hypot(X[:, 0] - 0.3, X[:, 1] + 0.2)  # noqa: E731
            r, c = certified_minimize(cost, space, 200, 150, rng=seed, tie_break=tb)
            r2 = percentile_minimize(cost, space, 200, rng=seed, tie_break=tb)
            return {"result": _percentile(r), "cert": _gap(c), "single": _percentile(r2)}

        add(f"tie_break/{seed}", tie)

        def nan(seed=seed) -> dict[str, Any]:
            cost, space = p["nan"]
            out: dict[str, Any] = {}
            for rule in ("best", "random", "all"):
                r, c = certified_minimize(cost, space, 100, 80, subset_rule=rule, rng=seed,
                                          nan_policy="worst")
                out[rule] = {"result": _percentile(r), "cert": _gap(c)}
                g = np.random.default_rng(seed)
                b = percentile_minimize_batch(cost, space, 30, 10, rng=g, nan_policy="worst")
                gb = bound_gap_batch(cost, space, b, 20, subset_rule=rule, rng=g,
                                     nan_policy="worst")
                out[rule + "/batch"] = {"batch": _batch(b), "gaps": _gap_batch(gb)}
            return out

        add(f"nan_worst/{seed}", nan)

        def fair(seed=seed) -> dict[str, Any]:
            f = get_benchmark("rastrigin2")
            g = np.random.default_rng(seed)
            r = percentile_minimize(f.cost, f.space, 300, rng=g)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                c = bound_gap(f.cost, f.space, r, 300, rng=g, reference_value=0.0)
                c2 = bound_gap(f.cost, f.space, r, 200, rng=g, subset_rule="random",
                               reference_value=f.minimum, fairness_samples=500,
                               fairness_confidence=0.9)
            return {"cert": _gap(c), "cert_random": _gap(c2)}

        add(f"fairness/{seed}", fair)

        def small(seed=seed) -> dict[str, Any]:
            cost, space = p["rastrigin2"]
            out = {}
            for n_p, n_v, sub in ((1, 1, 0.1), (2, 3, 1.0), (10, 1, 0.5), (7, 7, 0.999)):
                r, c = certified_minimize(cost, space, n_p, n_v, subset=sub, epsilon=1.0,
                                          rng=seed)
                out[f"{n_p}/{n_v}/{sub}"] = {"result": _percentile(r), "cert": _gap(c)}
            return out

        add(f"small/{seed}", small)

    for seed in (0, 1, 2):
        def sizes(seed=seed) -> dict[str, Any]:
            """Verification sizes on both sides of every size-dependent shortcut."""
            out = {}
            for name, cost in (("rastrigin2", p["rastrigin2"][0]), ("zeros", _signed_zeros),
                               ("zeros_below", _signed_zeros_below),
                               ("zero_plateau", _zero_plateau)):
                for n_v in (399, 400, 401, 1000):
                    r, c = certified_minimize(cost, p["rastrigin2"][1], 150, n_v, rng=seed)
                    out[f"{name}/{n_v}"] = {"result": _percentile(r), "cert": _gap(c)}
            return out

        add(f"sizes/{seed}", sizes)

    def one_generator() -> dict[str, Any]:
        """Several calls sharing one Generator: the stream each consumes is unchanged."""
        cost, space = p["rastrigin2"]
        g = np.random.default_rng(99)
        out = {}
        for i in range(5):
            r, c = certified_minimize(cost, space, 300, 300, rng=g)
            out[str(i)] = {"result": _percentile(r), "cert": _gap(c)}
        out["next"] = _array(g.random(4))
        return out

    add("one_generator", one_generator)
    return cases


def _compute() -> dict[str, Any]:
    # round-trip through JSON so computed and stored values compare alike
    return json.loads(json.dumps({name: fn() for name, fn in _cases().items()}))


def _is_array(v: Any) -> bool:
    return isinstance(v, dict) and "array" in v


def _near_tie(got: int, want: int, costs: dict[str, Any], row: int | None = None) -> bool:
    """The recorded costs at ``got`` and ``want`` differ, by no more than the tolerance."""
    c = np.asarray(costs["data"], dtype=float).reshape(costs["shape"])
    a, b = (c[got], c[want]) if row is None else (c[row, got], c[row, want])
    return bool(a != b) and scalar_close(float(a), float(b), rtol=RTOL, atol=ATOL)


def compare(got: Any, want: Any, path: str = "") -> tuple[list[str], list[str]]:
    """``(differences, near_ties)`` between a computed and a recorded case (see the module's
    docstring for the rules)."""
    diffs: list[str] = []
    ties: list[str] = []
    if _is_array(want):
        if not _is_array(got) or (got["array"], got["shape"]) != (want["array"], want["shape"]):
            return [f"{path}: {_head(got)} != recorded {_head(want)}"], ties
        g, w = np.asarray(got["data"]), np.asarray(want["data"])
        if want["array"].startswith("float"):
            ok = close_mask(g, w, rtol=RTOL, atol=ATOL)
        else:
            ok = g == w
        if not np.all(ok):
            k = int(np.flatnonzero(~ok)[0])
            diffs.append(f"{path}: {int((~ok).sum())} of {w.size} differ, first [{k}] "
                         f"{g[k]!r} != recorded {w[k]!r}")
        return diffs, ties
    if isinstance(want, dict):
        if not isinstance(got, dict) or sorted(got) != sorted(want):
            return [f"{path}: keys {_head(got)} != recorded {_head(want)}"], ties
        keys = list(want)
        if {"index", "costs", "x"} <= set(want) and got["index"] != want["index"]:
            keys = [k for k in keys if k not in ("index", "x", "cost")]
            if _is_array(want["index"]):  # a batch: one index per trial
                gi, wi = got["index"]["data"], want["index"]["data"]
                for t, (a, b) in enumerate(zip(gi, wi, strict=True)):
                    if a != b:
                        (ties if _near_tie(a, b, want["costs"], t) else diffs).append(
                            f"{path}/index[{t}]: {a} != recorded {b}")
            else:
                a, b = got["index"][1], want["index"][1]
                (ties if _near_tie(a, b, want["costs"]) else diffs).append(
                    f"{path}/index: {a} != recorded {b}")
        for k in keys:
            d, t = compare(got[k], want[k], f"{path}/{k}")
            diffs += d
            ties += t
        return diffs, ties
    if isinstance(want, list) and len(want) == 2 and want[0] in ("float", "float64"):
        if not (isinstance(got, list) and got[0] == want[0]
                and scalar_close(float(got[1]), float(want[1]), rtol=RTOL, atol=ATOL)):
            diffs.append(f"{path}: {got!r} != recorded {want!r}")
        return diffs, ties
    if isinstance(want, float):  # in to_dict()
        if not (isinstance(got, float) and scalar_close(got, want, rtol=RTOL, atol=ATOL)):
            diffs.append(f"{path}: {got!r} != recorded {want!r}")
        return diffs, ties
    if got != want or type(got) is not type(want):
        diffs.append(f"{path}: {got!r} != recorded {want!r}")
    return diffs, ties


def _head(v: Any) -> str:
    if _is_array(v):
        return f"{v['array']}{v['shape']}"
    return repr(sorted(v))[:120] if isinstance(v, dict) else repr(v)[:120]


@pytest.fixture(scope="module")
def stored() -> dict[str, Any]:
    return json.loads(gzip.decompress(DATA.read_bytes()))


def test_fixture_covers_every_case(stored):
    assert sorted(stored) == sorted(_cases())


@pytest.mark.parametrize("name", sorted(_cases()))
def test_results_unchanged(stored, name):
    got = json.loads(json.dumps(_cases()[name]()))
    diffs, ties = compare(got, stored[name])
    assert not diffs, f"{len(diffs)} fields differ: " + "; ".join(diffs[:5])
    assert len(ties) <= MAX_NEAR_TIES, f"{len(ties)} near ties flipped: {ties}"


def test_the_comparison_catches_changes(stored):
    """A change beyond the tolerance, of an index, a type or a shape is caught; a sign of zero
    and a change within the tolerance are not."""
    want = stored["certified_minimize/rastrigin2/best/0"]
    assert compare(want, want) == ([], [])

    def edited(path: list[str], fn) -> Any:
        got = json.loads(json.dumps(want))
        node = got
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = fn(node[path[-1]])
        return got

    def scale(arr: dict, f: float) -> dict:
        return {**arr, "data": [v * f for v in arr["data"]]}

    assert compare(edited(["cert", "values"], lambda a: scale(a, 1 + 1e-9)), want)[0]
    assert not compare(edited(["cert", "values"], lambda a: scale(a, 1 + 1e-14)), want)[0]
    assert compare(edited(["cert", "bound"], lambda v: [v[0], v[1] * (1 + 1e-9)]), want)[0]
    assert compare(edited(["cert", "to_dict", "bound"], lambda v: v + 1e-6), want)[0]
    assert compare(edited(["result", "index"], lambda v: [v[0], v[1] + 1]), want)[0]
    assert compare(edited(["result", "n_samples"], lambda v: ["float", float(v[1])]), want)[0]
    assert compare(edited(["cert", "values"], lambda a: {**a, "shape": [a["shape"][0], 1]}),
                   want)[0]
    zeros = {"array": "float64", "shape": [2], "data": [0.0, -0.0]}
    assert compare({**zeros, "data": [-0.0, 0.0]}, zeros) == ([], [])


if __name__ == "__main__":  # regenerate the fixture (only for an intended change of results)
    DATA.parent.mkdir(exist_ok=True)
    cases = _compute()
    text = "{\n" + ",\n".join(f"{json.dumps(k)}: {json.dumps(cases[k], sort_keys=True)}"
                               for k in sorted(cases)) + "\n}\n"
    DATA.write_bytes(gzip.compress(text.encode(), compresslevel=9, mtime=0))
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)", file=sys.stderr)
