"""Schema-versioned JSON (de)serialisation shared by every certificate.

A certificate is a frozen dataclass that mixes in :class:`SerializableCertificate`. Its dict form
carries ``"kind"`` and ``"schema_version"``; ``from_dict`` refuses a wrong kind or version, a
missing field and a field of the wrong type, each with an error naming the field.
"""

from __future__ import annotations

import json
import math
import numbers
import os
from dataclasses import fields
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np

__all__ = ["SerializableCertificate", "CertificateError"]

C = TypeVar("C", bound="SerializableCertificate")


class CertificateError(ValueError):
    """A certificate's file or dict is malformed, of another kind or another schema version."""


# JSON-level type tags used in ``_SCHEMA``
_JSON_TYPES: dict[str, tuple[type, ...]] = {
    "float": (numbers.Real,),
    "int": (numbers.Integral,),
    "str": (str,),
    "bool": (bool,),
    "list": (list, tuple),
    "dict": (dict,),
    "float?": (numbers.Real, type(None)),
    "int?": (numbers.Integral, type(None)),
    "str?": (str, type(None)),
    "list?": (list, tuple, type(None)),
    "dict?": (dict, type(None)),
}


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


class SerializableCertificate:
    """Mixin: ``to_dict``/``from_dict``/``to_json``/``from_json`` with schema validation.

    Subclasses set ``KIND``, ``SCHEMA_VERSION`` and ``_SCHEMA`` (field name -> JSON type tag,
    e.g. ``"float"``, ``"int?"``); fields missing from ``_SCHEMA`` are not serialised.
    Array fields are stored as nested lists and restored with ``_ARRAY_FIELDS``.
    """

    KIND: ClassVar[str] = ""
    SCHEMA_VERSION: ClassVar[int] = 1
    _SCHEMA: ClassVar[dict[str, str]] = {}
    _ARRAY_FIELDS: ClassVar[dict[str, str]] = {}  # name -> numpy dtype

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dict with ``kind`` and ``schema_version``."""
        out: dict[str, Any] = {"kind": self.KIND, "schema_version": self.SCHEMA_VERSION}
        for name in self._SCHEMA:
            out[name] = _jsonable(getattr(self, name))
        return out

    @classmethod
    def validate_dict(cls, data: Any) -> None:
        """Raise :class:`CertificateError` unless ``data`` is a valid dict of this kind."""
        if not isinstance(data, dict):
            raise CertificateError(f"{cls.__name__}: expected a dict, got {type(data).__name__}")
        kind = data.get("kind")
        if kind != cls.KIND:
            raise CertificateError(f"{cls.__name__}: kind must be {cls.KIND!r}, got {kind!r}")
        ver = data.get("schema_version")
        if ver != cls.SCHEMA_VERSION:
            raise CertificateError(
                f"{cls.__name__}: schema_version must be {cls.SCHEMA_VERSION}, got {ver!r}"
            )
        missing = [k for k in cls._SCHEMA if k not in data]
        if missing:
            raise CertificateError(f"{cls.__name__}: missing field(s) {missing}")
        for name, tag in cls._SCHEMA.items():
            value = data[name]
            allowed = _JSON_TYPES[tag]
            if tag.startswith("float") and value in ("inf", "-inf"):
                continue
            if isinstance(value, bool) and tag.rstrip("?") in ("float", "int"):
                raise CertificateError(
                    f"{cls.__name__}: field {name!r} must be {tag}, got {value!r}"
                )
            if not isinstance(value, allowed):
                raise CertificateError(
                    f"{cls.__name__}: field {name!r} must be {tag}, got {type(value).__name__} "
                    f"{value!r:.60}"
                )

    @classmethod
    def from_dict(cls: type[C], data: dict[str, Any]) -> C:
        """Inverse of :meth:`to_dict`, after :meth:`validate_dict`."""
        cls.validate_dict(data)
        kwargs: dict[str, Any] = {}
        names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        for name, tag in cls._SCHEMA.items():
            if name not in names:
                continue
            value = data[name]
            if tag.startswith("float") and isinstance(value, str):
                value = math.inf if value == "inf" else -math.inf
            if name in cls._ARRAY_FIELDS and value is not None:
                value = np.asarray(value, dtype=cls._ARRAY_FIELDS[name])
            elif tag.startswith("float") and value is not None:
                value = float(value)
            elif tag.startswith("int") and value is not None:
                value = int(value)
            kwargs[name] = value
        return cls(**kwargs)

    def to_json(self, path: str | os.PathLike[str] | None = None, *, indent: int = 2) -> str:
        """JSON text; if ``path`` is given, also written there atomically."""
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False)
        if path is not None:
            p = Path(path)
            tmp = p.with_name(p.name + ".tmp")
            tmp.write_text(text + "\n")
            os.replace(tmp, p)
        return text

    @classmethod
    def from_json(cls: type[C], source: str | os.PathLike[str]) -> C:
        """Load from a JSON file path or a JSON string."""
        text = str(source)
        if not text.lstrip().startswith("{"):
            p = Path(source)
            if not p.exists():
                raise FileNotFoundError(f"certificate file not found: {p}")
            text = p.read_text()
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CertificateError(f"{cls.__name__}: not valid JSON ({exc})") from exc
        return cls.from_dict(data)
