"""Building frozen result dataclasses on hot paths."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")


def field_defaults(cls: type) -> dict[str, Any]:
    """Every field of dataclass ``cls`` with its default (None where it has none)."""
    return {f.name: (None if f.default is dataclasses.MISSING else f.default)
            for f in dataclasses.fields(cls)}


def trusted(cls: type[T], defaults: dict[str, Any], **fields: Any) -> T:
    """An instance of frozen dataclass ``cls`` from already validated fields, without ``__init__``.

    A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__`` (about
    3 us for :class:`~nmpc_gap.certify.gap.GapCertificate`, 5 % of a benchmark-table trial); this
    fills
    ``__dict__`` at once. ``defaults`` (from :func:`field_defaults`) completes the fields the
    caller leaves out, so the instance is the one ``cls(**fields)`` would give.
    """
    obj = object.__new__(cls)
    d = obj.__dict__
    d.update(defaults)
    d.update(fields)
    return obj
