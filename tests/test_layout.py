"""The house rules of the package layout (ARCHITECTURE.md), read from the source with ``ast``.

- ``nmpc_gap.certify`` imports nothing of the package outside itself, and only numpy, scipy and
  the standard library from outside;
- no import cycle between the package's modules (imports inside functions count too);
- arrows point down only: commands / experiments / bench -> calibration, mujoco -> envs ->
  arena -> mpc -> certify (a module may import its own layer or a lower one; ``mujoco``, the
  optional MuJoCo robot, sits beside calibration because its family's reference implements
  calibration's reference protocol);
- no module over 600 lines.
"""

from __future__ import annotations

import ast
import pathlib
import sys

import pytest
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components

REPO = pathlib.Path(__file__).resolve().parents[1]
ROOTS = {"nmpc_gap": REPO / "nmpc_gap", "nmpc_gap.envs": REPO / "envs",
         "nmpc_gap.calibration": REPO / "calibration"}

# lower number = lower layer; a module may import only modules of its own layer or below
LAYERS = {
    "nmpc_gap.certify": 0, "nmpc_gap._version": 0, "nmpc_gap.reporting": 0,
    "nmpc_gap.mpc": 1,
    "nmpc_gap.arena": 2, "nmpc_gap.families": 2,
    "nmpc_gap.envs": 3,
    "nmpc_gap.calibration": 4, "nmpc_gap.mujoco": 4,
    "nmpc_gap.experiments": 5, "nmpc_gap.bench": 5, "nmpc_gap.commands": 5,
    "nmpc_gap.__main__": 5,
}


def _modules() -> dict[str, pathlib.Path]:
    mods = {}
    for pkg, root in ROOTS.items():
        for f in sorted(root.rglob("*.py")):
            parts = [p for p in f.relative_to(root).with_suffix("").parts if p != "__init__"]
            mods[".".join([pkg, *parts])] = f
    return mods


MODULES = _modules()


def _imports(name: str, path: pathlib.Path) -> set[str]:
    """Every module name ``path`` imports (absolute form), at any depth of the file."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1])
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module or ""
            found.add(module)
            found.update(f"{module}.{a.name}" for a in node.names)
    return found


def _package_edges() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (a package name counts as its __init__)."""
    edges = {}
    for name, path in MODULES.items():
        targets = {t for t in _imports(name, path) if t in MODULES}
        # ``from pkg import sub`` names both pkg and pkg.sub: keep the submodule only
        edges[name] = {t for t in targets
                       if t != name and not any(u.startswith(t + ".") for u in targets)}
    return edges


def _layer(name: str) -> int | None:
    best = None
    for prefix, layer in LAYERS.items():
        if (name == prefix or name.startswith(prefix + ".")) and (
                best is None or len(prefix) > len(best[0])):
            best = (prefix, layer)
    return None if best is None else best[1]


def test_certify_imports_only_itself_numpy_scipy_and_the_standard_library():
    allowed_outside = {"numpy", "scipy"}
    bad = []
    for name, path in MODULES.items():
        if not name.startswith("nmpc_gap.certify"):
            continue
        for target in _imports(name, path):
            top = target.split(".")[0]
            if top == "nmpc_gap":
                if not (target == "nmpc_gap.certify" or target.startswith("nmpc_gap.certify.")):
                    bad.append((name, target))
            elif top not in allowed_outside and top not in sys.stdlib_module_names \
                    and top != "__future__":
                bad.append((name, target))
    assert not bad, f"nmpc_gap.certify reaches outside itself: {bad}"


def test_no_import_cycle():
    names = sorted(MODULES)
    index = {n: i for i, n in enumerate(names)}
    edges = _package_edges()
    rows = [index[a] for a in names for b in edges[a]]
    cols = [index[b] for a in names for b in edges[a]]
    graph = csr_array(([1] * len(rows), (rows, cols)), shape=(len(names), len(names)))
    _, labels = connected_components(graph, directed=True, connection="strong")
    groups: dict[int, list[str]] = {}
    for n, lab in zip(names, labels, strict=True):
        groups.setdefault(lab, []).append(n)
    cycles = [g for g in groups.values() if len(g) > 1]
    # a package's __init__ re-exporting its own submodules is not a cycle of jobs
    cycles = [g for g in cycles if not _only_init_reexports(g, edges)]
    assert not cycles, f"import cycles: {cycles}"


def _only_init_reexports(group: list[str], edges: dict[str, set[str]]) -> bool:
    """True when every edge closing the cycle runs from a submodule to its parent package."""
    for a in group:
        for b in edges[a] & set(group):
            if not (a.startswith(b + ".") or b.startswith(a + ".")):
                return False
    return True


def test_arrows_point_down():
    edges = _package_edges()
    upward = []
    for a, targets in edges.items():
        la = _layer(a)
        if la is None:  # the top-level facade nmpc_gap/__init__ may re-export any layer
            continue
        for b in targets:
            lb = _layer(b)
            if lb is not None and lb > la:
                upward.append(f"{a} -> {b}")
    assert not upward, "imports against the layer order:\n" + "\n".join(sorted(upward))


def test_every_module_has_a_layer():
    assert [n for n in MODULES if n != "nmpc_gap" and _layer(n) is None] == []


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_module_over_600_lines(name):
    n = len(MODULES[name].read_text().splitlines())
    assert n <= 600, f"{MODULES[name]} has {n} lines"


# the public names of 0.1 (its three ``__all__`` lists); they keep importing from the same place
PUBLIC_0_1 = {
    "nmpc_gap": [
        "__version__", "confidence", "samples_needed", "epsilon_for", "Space", "Box", "Annulus",
        "Permutations", "Finite", "PercentileResult", "PercentileBatch", "percentile_minimize",
        "percentile_minimize_batch", "GapCertificate", "GapBatch", "bound_gap",
        "certified_minimize", "bound_gap_batch", "RepeatedGapCertificate", "CertificateError",
        "Scene", "SceneDistribution", "sample_scene", "barrier", "DistanceField",
        "distance_field", "unicycle_step", "lyapunov_control", "MPCConfig", "WaypointProblem",
        "MPCSolution", "PercentileMPC", "CalibrationCertificate", "CertificateMismatchError",
        "certify_solution", "SolutionCertificate", "estimate_p", "FairnessEstimate",
        "FairnessWarning", "evt_bound_gap", "minimum_interval", "ExtremeValueGapCertificate",
        "MinimumInterval", "mean_gap_bound", "MeanGapCertificate",
    ],
    "nmpc_gap.calibration": [
        "bounds_data", "CalibrationRun", "Checkpoint", "CheckpointError", "ClosedLoopSettings",
        "DenseCheck", "DenseCheckSettings", "IpoptSettings", "ReferenceResult",
        "ReferenceSettings", "ValidationResult", "calibrate", "clopper_pearson", "dense_check",
        "plot_calibration", "plot_gap_distribution", "plot_validation", "reference_optimum",
        "run_calibration", "save_validation", "validate",
    ],
    "nmpc_gap.envs": ["UNICYCLE_GRID_ID", "UnicycleGridEnv", "draw_arena", "render_arena",
                      "ArenaRenderer"],
}


@pytest.mark.parametrize("package", sorted(PUBLIC_0_1))
def test_public_names_of_0_1_still_import(package):
    import importlib

    module = importlib.import_module(package)
    missing = [n for n in PUBLIC_0_1[package] if not hasattr(module, n)]
    assert missing == []
    assert set(PUBLIC_0_1[package]) <= set(module.__all__)


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _private_crossings(path: pathlib.Path) -> list[str]:
    """Private names ``path`` takes from another module: ``from m import _x`` of a package
    module, and ``obj._x`` where nothing in this file defines ``_x``."""
    tree = ast.parse(path.read_text())
    defined: set[str] = set()
    outside: set[str] = set()  # names bound to other libraries (argparse._SubParsersAction)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            outside.update((a.asname or a.name).split(".")[0] for a in node.names
                           if not a.name.startswith("nmpc_gap"))
        elif isinstance(node, ast.ImportFrom) and not (node.module or "").startswith("nmpc_gap") \
                and not node.level:
            outside.update(a.asname or a.name for a in node.names)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defined.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            defined.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, (ast.Store, ast.Del)):
            defined.add(node.attr)
        elif isinstance(node, ast.arg):
            defined.add(node.arg)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and node.value.isidentifier():
            defined.add(node.value)  # setattr(obj, "_x", ...) / __slots__ / getattr by name
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("nmpc_gap"):
            bad += [f"from {node.module} import {a.name}" for a in node.names if _private(a.name)]
        elif isinstance(node, ast.Attribute) and _private(node.attr) \
                and node.attr not in defined and not (
                    isinstance(node.value, ast.Name) and node.value.id in outside):
            bad.append(f"{ast.unparse(node)} (line {node.lineno})")
    return bad


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_crosses_a_module(name):
    """ARCHITECTURE.md: no private name (leading underscore) is used across modules."""
    assert _private_crossings(MODULES[name]) == []
