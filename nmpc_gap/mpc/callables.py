"""The user's callables of a :class:`~nmpc_gap.mpc.sampling.SamplingMPC`, bound once.

Each callable is inspected once, when the controller is built: it receives the step's ``params``
(keyword) if its signature has a parameter named ``params`` or a ``**kwargs``. Every output is
checked on every call, which is O(1): it must be a numpy array (or have ``__array__``) of a real
dtype and of exactly the expected shape, else a ``TypeError`` / ``ValueError`` names the
callable, the expected and the received shape. Nothing is broadcast silently.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["UserFunction", "accepts_params", "check_output", "is_output", "label", "shape_text"]

_REAL_KINDS = "fiu"


def accepts_params(fn: Callable[..., Any]) -> bool:
    """Whether ``fn`` takes a ``params`` keyword (a parameter of that name, or ``**kwargs``)."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):  # builtins and ufuncs without a signature
        return False
    for p in sig.parameters.values():
        if p.kind is inspect.Parameter.VAR_KEYWORD:
            return True
        if p.name == "params" and p.kind is not inspect.Parameter.POSITIONAL_ONLY:
            return True
    return False


def label(role: str, fn: Any) -> str:
    """``"dynamics 'bicycle'"``: the role of a callable and its name, for error messages."""
    name = getattr(fn, "__name__", None) or type(fn).__name__
    return role if name == "<lambda>" else f"{role} {name!r}"


def shape_text(shape: tuple[Any, ...]) -> str:
    """``(300, nu)``: a shape whose entries may be names."""
    return "(" + ", ".join(map(str, shape)) + ("," if len(shape) == 1 else "") + ")"


def is_output(value: Any, shape: tuple[int, ...]) -> bool:
    """Whether ``value`` is already a real ndarray of exactly ``shape`` (the hot-path test, so
    that callers build an error's wording only when it is needed)."""
    return type(value) is np.ndarray and value.shape == shape and value.dtype.kind in _REAL_KINDS


def check_output(
    value: Any, shape: tuple[Any, ...], name: str, context: str = "", expected: str | None = None
) -> np.ndarray:
    """``value`` as a real ndarray of exactly ``shape``; else an error naming ``name``.

    An entry of ``shape`` that is a string (``"nu"``) stands for a size not known yet: it never
    matches, so such a shape only words the error. ``expected`` words the wanted shape instead
    of ``shape`` (``"(300,) or (300, 5)"``).
    """
    if type(value) is np.ndarray and value.shape == shape and value.dtype.kind in _REAL_KINDS:
        return value  # the hot path: one type, one shape and one dtype comparison
    want = shape_text(shape) if expected is None else expected
    if type(value) is not np.ndarray:
        if isinstance(value, np.ndarray) or (value is not None and hasattr(value, "__array__")):
            value = np.asarray(value)
        else:
            raise TypeError(
                f"{name} must return a numpy array of shape {want}{context}, "
                f"got {type(value).__name__}"
            )
    if value.shape != shape:
        raise ValueError(
            f"{name} must return an array of shape {want}{context}, "
            f"got shape {value.shape}"
        )
    if value.dtype.kind not in _REAL_KINDS:
        raise TypeError(
            f"{name} must return a real array, got dtype {value.dtype}"
            + ("; return a margin (>= 0 feasible), e.g. np.where(ok, 0.0, -1.0)"
               if value.dtype.kind == "b" else "")
        )
    return value


class UserFunction:
    """A user callable with its role, its name for errors and whether it takes ``params``."""

    __slots__ = ("fn", "name", "takes_params")

    def __init__(self, role: str, fn: Any) -> None:
        if not callable(fn):
            raise TypeError(f"{role} must be callable, got {type(fn).__name__}")
        self.fn = fn
        self.name = label(role, fn)
        self.takes_params = accepts_params(fn)

    def __call__(self, params: Any, *args: Any) -> Any:
        """``fn(*args, params=params)`` if it takes params, else ``fn(*args)``."""
        if self.takes_params:
            return self.fn(*args, params=params)
        return self.fn(*args)

    def __repr__(self) -> str:
        return f"UserFunction({self.name}, takes_params={self.takes_params})"
