"""Certificate records: schema-versioned JSON derived from the dataclass fields.

A certificate is a frozen dataclass that mixes in :class:`SerializableCertificate`. Its JSON
schema (:meth:`SerializableCertificate.schema`) is read off the dataclass fields and their type
hints: every field is serialised, in field order, unless it is declared with
``field(metadata=NOT_SERIALISED)`` (arrays kept for diagnostics). A hint maps to a JSON type
tag: ``float``, ``int``, ``str``, ``bool``, ``list`` (``list`` or ``tuple``), ``dict``, with a
trailing ``?`` for ``X | None``. The dict form carries ``"kind"`` and ``"schema_version"``;
``from_dict`` refuses a wrong kind or version, a missing field and a field of the wrong type,
each with an error naming the field.

Non-finite numbers have one JSON form, :func:`to_jsonable`, used by the certificates and by the
experiments' reports alike: ``+inf`` / ``-inf`` become the strings ``"inf"`` / ``"-inf"`` and
NaN becomes ``null``. Strings rather than ``null`` for the infinities because an infinite value
is a result (an unbounded gap, a ratio over a zero gap) and its sign matters, while ``null``
already means "not computed" in the optional fields (``p_hat``, ``gap_summary`` entries), and
because certificates written by nmpc-gap 0.1 carry these strings and must keep loading. NaN
has no meaningful sign or size, so it is "no value".
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import numbers
import os
import pathlib
import types
import typing
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import numpy as np

__all__ = [
    "SerializableCertificate",
    "CertificateError",
    "NOT_SERIALISED",
    "to_jsonable",
    "json_source_path",
    "read_json_file",
]

C = TypeVar("C", bound="SerializableCertificate")


class CertificateError(ValueError):
    """A certificate's file or dict is malformed, of another kind or another schema version."""


NOT_SERIALISED: Mapping[str, Any] = types.MappingProxyType({"serialise": False})
"""Field metadata that keeps a field out of the JSON form (``field(metadata=NOT_SERIALISED)``)."""

# JSON-level type tags of a schema and the Python types each accepts on load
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
    "bool?": (bool, type(None)),
    "list?": (list, tuple, type(None)),
    "dict?": (dict, type(None)),
}

_HINT_TAGS: dict[type, str] = {
    float: "float", int: "int", str: "str", bool: "bool", list: "list", tuple: "list",
    dict: "dict",
}


def _json_float(v: float) -> float | str | None:
    if math.isfinite(v):
        return v
    return None if math.isnan(v) else ("inf" if v > 0 else "-inf")


def to_jsonable(obj: Any) -> Any:
    """``obj`` with numpy values, tuples and paths made JSON-able, recursively.

    Arrays become nested lists, numpy scalars Python scalars, tuples lists, paths strings,
    dict keys strings; ``inf`` / ``-inf`` become ``"inf"`` / ``"-inf"`` and NaN ``None`` (see
    the module docstring).
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _json_float(float(obj))
    if isinstance(obj, pathlib.PurePath):
        return str(obj)
    return obj


def _hint_tag(cls: type, name: str, hint: Any) -> str:
    """The JSON type tag of a field's type hint (``X | None`` -> ``"X?"``)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1 and len(args) == 2:
            return _hint_tag(cls, name, rest[0]) + "?"
    tag = _HINT_TAGS.get(origin if origin is not None else hint)
    if tag is None:
        raise TypeError(
            f"{cls.__name__}.{name}: type {hint!r} has no JSON form; declare the field with "
            "field(metadata=NOT_SERIALISED) or give it a JSON type"
        )
    return tag


@functools.cache
def _schema(cls: type) -> Mapping[str, str]:
    hints = typing.get_type_hints(cls)
    return types.MappingProxyType({
        f.name: _hint_tag(cls, f.name, hints[f.name])
        for f in dataclasses.fields(cls)
        if f.metadata.get("serialise", True)
    })


class SerializableCertificate:
    """Mixin: ``to_dict``/``from_dict``/``to_json``/``from_json`` with schema validation.

    Subclasses are dataclasses and set ``KIND`` and ``SCHEMA_VERSION``; the schema is derived
    from their fields (:meth:`schema`).
    """

    KIND: ClassVar[str] = ""
    SCHEMA_VERSION: ClassVar[int] = 1

    @classmethod
    def schema(cls) -> Mapping[str, str]:
        """Serialised field name -> JSON type tag, in field order (derived once per class)."""
        return _schema(cls)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dict with ``kind`` and ``schema_version``."""
        out: dict[str, Any] = {"kind": self.KIND, "schema_version": self.SCHEMA_VERSION}
        for name in self.schema():
            out[name] = to_jsonable(getattr(self, name))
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
        schema = cls.schema()
        missing = [k for k in schema if k not in data]
        if missing:
            raise CertificateError(f"{cls.__name__}: missing field(s) {missing}")
        for name, tag in schema.items():
            value = data[name]
            if tag.startswith("float") and value in ("inf", "-inf"):
                continue
            if isinstance(value, bool) and tag.rstrip("?") in ("float", "int"):
                raise CertificateError(
                    f"{cls.__name__}: field {name!r} must be {tag}, got {value!r}"
                )
            if not isinstance(value, _JSON_TYPES[tag]):
                raise CertificateError(
                    f"{cls.__name__}: field {name!r} must be {tag}, got {type(value).__name__} "
                    f"{value!r:.60}"
                )

    @classmethod
    def from_dict(cls: type[C], data: dict[str, Any]) -> C:
        """Inverse of :meth:`to_dict`, after :meth:`validate_dict` (other keys are ignored)."""
        cls.validate_dict(data)
        kwargs: dict[str, Any] = {}
        for name, tag in cls.schema().items():
            value = data[name]
            if tag.startswith("float") and isinstance(value, str):
                value = math.inf if value == "inf" else -math.inf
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
            p = pathlib.Path(path)
            tmp = p.with_name(p.name + ".tmp")
            tmp.write_text(text + "\n")
            os.replace(tmp, p)
        return text

    @classmethod
    def from_json(cls: type[C], source: str | os.PathLike[str]) -> C:
        """Load from a JSON file.

        ``source`` is a path; a ``str`` that names no file and starts with ``{`` is read as
        JSON text, as :meth:`from_json_text` does (see :func:`json_source_path`). Errors name
        the file: missing, a directory, not UTF-8 text, not JSON.
        """
        path = json_source_path(source)
        if path is None:
            return cls.from_json_text(str(source))
        return cls.from_dict(read_json_file(path, cls.__name__))

    @classmethod
    def from_json_text(cls: type[C], text: str) -> C:
        """Load from JSON text (what :meth:`to_json` returns)."""
        if not isinstance(text, str):
            raise TypeError(f"text must be a str, got {type(text).__name__}")
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CertificateError(f"{cls.__name__}: not valid JSON ({exc})") from exc
        return cls.from_dict(data)


def json_source_path(source: str | os.PathLike[str]) -> pathlib.Path | None:
    """The file a ``from_json`` source names, or None when it is JSON text.

    A path object is always a path. A ``str`` is a path when it names an existing file or does
    not start with ``{`` (after white space); otherwise it is JSON text. So a file called
    ``{run}.json`` is read as a file, and a mistyped path is reported as a missing file.
    """
    if isinstance(source, os.PathLike):
        return pathlib.Path(source)
    if not isinstance(source, str):
        raise TypeError(f"source must be a path or a str, got {type(source).__name__}")
    if not source.lstrip().startswith("{"):
        return pathlib.Path(source)
    try:
        return pathlib.Path(source) if os.path.isfile(source) else None
    except (OSError, ValueError):  # JSON text too long or with NUL for a file name
        return None


def read_json_file(path: str | os.PathLike[str], what: str = "record") -> Any:
    """Parse the JSON file ``path``; every failure names the file (``what`` is the reader)."""
    p = pathlib.Path(path)
    if not p.exists():
        raise FileNotFoundError(f"certificate file not found: {p}")
    if p.is_dir():
        raise IsADirectoryError(f"{what}: {p} is a directory, not a JSON file")
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CertificateError(f"{what}: {p} is not a JSON text file (not UTF-8: byte "
                               f"{raw[exc.start]:#04x} at offset {exc.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CertificateError(f"{what}: {p} is not valid JSON ({exc})") from None
