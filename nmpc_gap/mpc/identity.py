"""Fingerprints of what defines a step problem, for certificates (Theorem 3's "same problem").

A certificate holds for the problem it was calibrated on; a family's ``identity()`` is what its
author remembered to list, and the README's leaves out its obstacle ranges and control bounds.
These fingerprints hash what the code *is*:

* a callable: its bytecode (``co_code``), constants (recursively into nested code objects),
  names, defaults, closure cell values, and the values of the globals it reads (numbers,
  strings, arrays, containers, and user functions recursively); functions of the standard
  library and of installed packages (numpy, scipy, ...) by qualified name only, so an
  upgrade of numpy does not change a fingerprint but an edit of your model does;
* a decision space: its type and arrays (a :class:`~nmpc_gap.Box`'s ``low``/``high``), or the
  callable ``space(x)``;
* a family: its name, ``identity()``, its class's code (``sample``, ``scenario``,
  ``controller``, ... and dataclass fields) and the step model of one probe instance.

Nothing depends on ``id()`` or memory addresses, so the hashes agree across processes (same
Python minor version: bytecode is version-specific, and the version is part of the result).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import sys
import sysconfig
import types
from typing import Any

import numpy as np

from nmpc_gap.mpc.callables import UserFunction

__all__ = ["PROBE_SEED", "STEP_PARTS", "certified_fingerprint", "step_differences",
           "fingerprint_value", "callable_fingerprint", "space_fingerprint", "step_fingerprint",
           "controller_fingerprint", "family_fingerprint", "FINGERPRINT_VERSION"]

FINGERPRINT_VERSION = 1

_LIBRARY_ROOTS = tuple(sorted({os.path.realpath(p) for key in ("stdlib", "platstdlib",
                                                                 "purelib", "platlib")
                               if (p := sysconfig.get_paths().get(key))}))
_MAX_DEPTH = 12


_PACKAGE, _USER_PARTS = "nmpc_gap", ("nmpc_gap.families",)


def _is_library(code: types.CodeType, module: str | None = None) -> bool:
    """Code hashed by name only: the standard library's, an installed package's, and this
    package's own machinery (covered by its version; its shipped families are hashed)."""
    if module and (module == _PACKAGE or module.startswith(_PACKAGE + ".")) and not any(
            module == u or module.startswith(u + ".") for u in _USER_PARTS):
        return True
    path = os.path.realpath(code.co_filename)
    return any(path.startswith(root + os.sep) for root in _LIBRARY_ROOTS)


def _qualname(obj: Any) -> str:
    mod = getattr(obj, "__module__", None) or type(obj).__module__
    return f"{mod}.{getattr(obj, '__qualname__', getattr(obj, '__name__', type(obj).__name__))}"


class _Hasher:
    """Feeds a canonical byte encoding of a value into SHA-256 (cycle-safe, depth-limited)."""

    def __init__(self) -> None:
        self.h = hashlib.sha256()
        self._active: set[int] = set()  # ids only to break cycles within this process

    def put(self, tag: str, data: bytes = b"") -> None:
        self.h.update(tag.encode() + b"\x00" + len(data).to_bytes(8, "little") + data)

    def value(self, v: Any, depth: int = 0) -> None:
        if depth > _MAX_DEPTH:
            self.put("deep", type(v).__qualname__.encode())
            return
        if v is None or isinstance(v, (bool, int, float, complex, str, bytes)):
            self.put(type(v).__name__, repr(v).encode() if not isinstance(v, bytes) else v)
            return
        if isinstance(v, np.generic):
            self.put("npscalar", str(v.dtype).encode() + repr(v.item()).encode())
            return
        if isinstance(v, np.ndarray):
            a = np.ascontiguousarray(v)
            if a.dtype.hasobject:
                self.put("objarray", repr(a.shape).encode())
                for item in a.ravel():
                    self.value(item, depth + 1)
            else:
                self.put("array", f"{a.dtype.str}{a.shape}".encode() + a.tobytes())
            return
        key = id(v)
        if key in self._active:
            self.put("cycle")
            return
        self._active.add(key)
        try:
            self._compound(v, depth)
        finally:
            self._active.discard(key)

    def _compound(self, v: Any, depth: int) -> None:
        d = depth + 1
        if isinstance(v, (list, tuple)):
            self.put(type(v).__name__, str(len(v)).encode())
            for item in v:
                self.value(item, d)
        elif isinstance(v, (set, frozenset)):
            self.put("set", str(len(v)).encode())
            for item in sorted(v, key=repr):
                self.value(item, d)
        elif isinstance(v, dict):
            self.put("dict", str(len(v)).encode())
            for k in sorted(v, key=repr):
                self.value(k, d)
                self.value(v[k], d)
        elif isinstance(v, types.CodeType):
            self.code(v, d)
        elif isinstance(v, types.FunctionType):
            self.function(v, d)
        elif isinstance(v, types.MethodType):
            self.put("method")
            self.value(v.__func__, d)
            self.value(v.__self__, d)
        elif isinstance(v, functools.partial):
            self.put("partial")
            self.value(v.func, d)
            self.value(v.args, d)
            self.value(v.keywords, d)
        elif isinstance(v, types.ModuleType):
            self.put("module", v.__name__.encode())
        elif isinstance(v, (types.BuiltinFunctionType, np.ufunc)):
            self.put("builtin", _qualname(v).encode())
        elif isinstance(v, type):
            self.cls(v, d)
        elif dataclasses.is_dataclass(v):
            self.put("dataclass", _qualname(type(v)).encode())
            self.cls(type(v), d)
            for f in dataclasses.fields(v):
                self.value(f.name, d)
                self.value(getattr(v, f.name), d)
        else:
            self.obj(v, d)

    def code(self, c: types.CodeType, depth: int, doc: str | None = None) -> None:
        self.put("code", c.co_code)
        self.value(c.co_names, depth)
        self.value(c.co_varnames, depth)
        self.value(c.co_freevars, depth)
        self.put("nargs", f"{c.co_argcount},{c.co_kwonlyargcount}".encode())
        consts = c.co_consts
        if doc is not None and consts and consts[0] == doc:
            consts = consts[1:]  # the docstring: editing it changes nothing
        for const in consts:  # nested functions, lambdas, comprehensions: recursively
            self.value(const, depth)

    def function(self, fn: types.FunctionType, depth: int) -> None:
        code = fn.__code__
        if _is_library(code, fn.__module__):
            self.put("libfunction", _qualname(fn).encode())
            return
        self.put("function")  # not its name: renaming changes no model
        self.code(code, depth, fn.__doc__)
        self.value(fn.__defaults__, depth)
        self.value(fn.__kwdefaults__, depth)
        for cell in fn.__closure__ or ():
            try:
                contents = cell.cell_contents
            except ValueError:  # an empty cell
                self.put("emptycell")
                continue
            self.value(contents, depth)
        names = set()
        stack = [code]
        while stack:  # every global name read by the function or its nested code
            c = stack.pop()
            names.update(c.co_names)
            stack.extend(k for k in c.co_consts if isinstance(k, types.CodeType))
        g = fn.__globals__
        for name in sorted(names):
            if name in g:
                self.value(name, depth)
                self.value(g[name], depth)

    def cls(self, t: type, depth: int) -> None:
        self.put("class", _qualname(t).encode())
        if not any(isinstance(v, types.FunctionType) and not _is_library(v.__code__, v.__module__)
                   for k in t.__mro__ for v in vars(k).values()):
            return  # a library class: by name
        for klass in t.__mro__:
            if klass is object or any(isinstance(v, types.FunctionType) and _is_library(
                    v.__code__, v.__module__) for v in vars(klass).values()):
                continue  # a library base: by name (the class's own name covers it)
            for name in sorted(vars(klass)):
                attr = vars(klass)[name]
                if isinstance(attr, (staticmethod, classmethod)):
                    attr = attr.__func__
                if isinstance(attr, property):
                    attr = attr.fget
                if isinstance(attr, types.FunctionType) or (
                        not name.startswith("__") and not callable(attr)):
                    self.value(name, depth)
                    self.value(attr, depth)

    def obj(self, v: Any, depth: int) -> None:
        t = type(v)
        self.put("object", _qualname(t).encode())
        state = getattr(v, "__dict__", None)
        slots = [s for k in t.__mro__ for s in getattr(k, "__slots__", ())]
        if state is None and slots:
            state = {s: getattr(v, s) for s in slots if hasattr(v, s)}
        if state:
            self.value(dict(state), depth)
        self.cls(t, depth)

    def hexdigest(self) -> str:
        return self.h.hexdigest()


def fingerprint_value(v: Any) -> str:
    """SHA-256 (hex) of the canonical encoding of any value (module docstring)."""
    h = _Hasher()
    h.put("python", f"{sys.version_info[0]}.{sys.version_info[1]}".encode())
    h.value(v)
    return h.hexdigest()


def callable_fingerprint(fn: Any) -> str | None:
    """Fingerprint of a callable (a ``UserFunction``'s ``fn``), None for None."""
    if fn is None:
        return None
    return fingerprint_value(fn.fn if isinstance(fn, UserFunction) else fn)


def space_fingerprint(space: Any) -> str:
    """Fingerprint of a decision space (its type and arrays) or of a callable ``space(x)``."""
    return fingerprint_value(space)


PROBE_SEED = 2**32 + 13
"""Seed of a family's probe instance (never a calibration stream: those are
``SeedSequence(seed, spawn_key=(i, ...))``)."""

STEP_PARTS = ("dynamics", "cost", "constraints", "policy", "tie_break", "space", "horizon",
              "infeasible_cost")
"""The parts of a step fingerprint a certificate records and ``attach`` compares."""


def _short(value: Any) -> Any:
    if isinstance(value, str) and len(value) == 64:
        return value[:16]
    if isinstance(value, list):
        return [_short(v) for v in value]
    return value


def certified_fingerprint(family: Any) -> dict[str, Any]:
    """What a family's certificate records of its code (``config["family"]["fingerprint"]``):
    the first 16 hex digits of each :data:`STEP_PARTS` hash of a probe instance's step (or of
    its ``cost`` and ``space``), of the family's class and state, and the Python version the
    bytecode belongs to."""
    fp = None
    for j in range(3):  # a probe that raises is an environment's failure, not the family's
        try:
            fp = family_fingerprint(family, probe_seed=PROBE_SEED + j)
            break
        except Exception:  # noqa: BLE001 - recorded as "no probe"; the calibration fails it
            continue
    if fp is None:
        return {"family": _short(fingerprint_value(family)), "probe": None,
                "python": f"{sys.version_info[0]}.{sys.version_info[1]}"}
    step = fp.get("step")
    out: dict[str, Any] = {"family": _short(fp["family"])}
    if step is not None:
        out.update({k: _short(step[k]) for k in STEP_PARTS})
        out["python"] = step["python"]
    else:
        out.update({k: _short(v) for k, v in fp["problem"].items()})
        out["python"] = f"{sys.version_info[0]}.{sys.version_info[1]}"
    return out


def step_differences(recorded: dict[str, Any], model: Any) -> list[str]:
    """The :data:`STEP_PARTS` where a controller's step model differs from a certificate's
    recorded fingerprint (empty: the same step)."""
    mine = step_fingerprint(model)
    if recorded.get("python") not in (None, mine["python"]):
        return [f"python (certificate {recorded['python']}, here {mine['python']}: bytecode "
                "fingerprints are Python-version specific)"]
    return [k for k in STEP_PARTS if k in recorded and recorded[k] != _short(mine[k])]


def _digest(parts: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, separators=(",", ":")).encode()
                          ).hexdigest()


def step_fingerprint(model: Any) -> dict[str, Any]:
    """What defines the step of a :class:`~nmpc_gap.mpc.problem.StepModel`: hashes of the
    dynamics, cost, each constraint, policy, tie-break and space, with the horizon,
    ``infeasible_cost``, sizes and ``nan_policy``; ``"digest"`` hashes them all."""
    parts: dict[str, Any] = {
        "version": FINGERPRINT_VERSION,
        "python": f"{sys.version_info[0]}.{sys.version_info[1]}",
        "dynamics": callable_fingerprint(model.dynamics),
        "cost": callable_fingerprint(model.cost),
        "constraints": [callable_fingerprint(h) for h in model.constraints],
        "policy": callable_fingerprint(model.policy),
        "tie_break": callable_fingerprint(model.tie_break),
        "space": space_fingerprint(model.space if model.space_fn is None
                                   else model.space_fn.fn),
        "horizon": int(model.horizon),
        "infeasible_cost": float(model.infeasible_cost),
        "nx": model.nx, "nu": model.nu, "nan_policy": model.nan_policy,
    }
    parts["digest"] = _digest(parts)
    return parts


def controller_fingerprint(mpc: Any) -> dict[str, Any]:
    """What defines a :class:`~nmpc_gap.SamplingMPC`'s certified step: :func:`step_fingerprint`
    of its model (``"step"``), the hash of its default ``params`` and of its fallback, and its
    ``n_samples``; ``"digest"`` hashes them all."""
    fb = mpc.fallback
    parts: dict[str, Any] = {
        "step": step_fingerprint(mpc.model),
        "params": fingerprint_value(mpc.params),
        "fallback": None if fb is None else fingerprint_value(getattr(fb, "fn", fb)),
        "n_samples": int(mpc.n_samples),
    }
    parts["digest"] = _digest(parts)
    return parts


def family_fingerprint(family: Any, probe_seed: int | None = None) -> dict[str, Any]:
    """What defines a family: its ``name``, the hash of ``identity()``, of its class (methods
    and fields: the scenario distribution's code) and of the family object's state, and the
    :func:`step_fingerprint` of one probe instance's model (``family.sample`` at
    ``probe_seed``, default :data:`PROBE_SEED`) when the instance is a
    step problem (else the hash of its ``cost`` and ``space``); ``"digest"`` hashes them."""
    ident = getattr(family, "identity", None)
    parts: dict[str, Any] = {
        "name": getattr(family, "name", None),
        "identity": fingerprint_value(ident() if callable(ident) else None),
        "family": fingerprint_value(family),
    }
    seed = PROBE_SEED if probe_seed is None else probe_seed
    probe = family.sample(np.random.default_rng(seed))
    model = getattr(probe, "model", None)
    if model is not None and hasattr(model, "constraints") and hasattr(model, "dynamics"):
        parts["step"] = step_fingerprint(model)
    else:
        parts["problem"] = {"cost": fingerprint_value(getattr(probe, "cost", None)),
                            "space": space_fingerprint(getattr(probe, "space", None))}
    parts["digest"] = _digest(parts)
    return parts
