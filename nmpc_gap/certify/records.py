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

import contextlib
import dataclasses
import functools
import json
import math
import numbers
import os
import pathlib
import stat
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
    "read_regular_file",
    "check_regular_file",
    "parse_json",
    "check_json_values",
    "MAX_JSON_BYTES",
    "MAX_JSON_DEPTH",
    "MAX_INT_DIGITS",
]

MAX_JSON_BYTES = 64 * 2**20
"""Largest certificate / record file read (64 MiB; a 459-environment certificate is ~10 kB)."""
MAX_JSON_DEPTH = 64
"""Deepest nesting of lists and objects accepted in a record (certificates use about 5)."""
MAX_INT_DIGITS = 40
"""Most decimal digits of an integer in a record (a 64-bit seed has 20)."""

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
        check_json_values(data, cls.__name__)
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
            try:
                tmp.write_text(text + "\n")
                os.replace(tmp, p)
            except OSError as exc:  # e.g. a full disk: no half-written .tmp left, name the file
                with contextlib.suppress(OSError):
                    tmp.unlink()
                raise OSError(exc.errno, f"{exc.strerror or exc} (writing {p.name})",
                              str(p)) from None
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
        return cls.from_dict(parse_json(text, cls.__name__))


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


def read_regular_file(path: str | os.PathLike[str], what: str, max_bytes: int) -> bytes:
    """The bytes of ``path``, which must be a regular file of at most ``max_bytes``.

    Opened without blocking (a FIFO, a device or a socket is refused, never waited on) and read
    no further than ``max_bytes + 1``: ``/dev/zero`` or a huge file is refused by size, not read
    until memory runs out. Errors name ``what`` and the file.
    """
    p = pathlib.Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise FileNotFoundError(f"{what}: no such file: {p}") from None
    except IsADirectoryError:
        raise IsADirectoryError(f"{what}: {p} is a directory, not a file") from None
    except OSError as exc:
        raise OSError(exc.errno, f"{what}: cannot open {p} ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(f"{what}: {p} is a directory, not a file")
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{what}: {p} is not a regular file (a FIFO, device or socket); "
                             "refused without reading it")
        if st.st_size > max_bytes:
            raise ValueError(f"{what}: {p} is {st.st_size} bytes, more than the {max_bytes} "
                             "accepted")
        chunks, size = [], 0
        while size <= max_bytes:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    finally:
        os.close(fd)
    if size > max_bytes:
        raise ValueError(f"{what}: {p} holds more than {max_bytes} bytes (it grew while read)")
    return b"".join(chunks)


def check_regular_file(path: str | os.PathLike[str], what: str, max_bytes: int) -> None:
    """Raise unless ``path`` is a regular file of at most ``max_bytes`` (``stat`` only: a FIFO
    is refused without being opened)."""
    p = pathlib.Path(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        raise CertificateError(f"{what}: cannot read {p} ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise CertificateError(f"{what}: {p} is not a regular file (a FIFO, device, socket or "
                               "directory); refused without reading it")
    if st.st_size > max_bytes:
        raise CertificateError(f"{what}: {p} is {st.st_size} bytes, more than the {max_bytes} "
                               "accepted")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise CertificateError(f"duplicate key {k!r} in a JSON object (a reader keeping "
                                   "the first value would see another record than one keeping "
                                   "the last): refused")
        out[k] = v
    return out


def check_json_values(data: Any, what: str = "record") -> None:
    """Refuse nesting deeper than :data:`MAX_JSON_DEPTH` and integers of more than
    :data:`MAX_INT_DIGITS` digits, naming the field (iterative: no recursion limit)."""
    limit = 10 ** MAX_INT_DIGITS
    stack: list[tuple[Any, str, int]] = [(data, "", 0)]
    while stack:
        obj, where, depth = stack.pop()
        if depth > MAX_JSON_DEPTH:
            raise CertificateError(f"{what}: nested deeper than {MAX_JSON_DEPTH} levels at "
                                   f"{where or 'the top'}: refused")
        if isinstance(obj, dict):
            stack.extend((v, f"{where}.{k}" if where else str(k), depth + 1)
                         for k, v in obj.items())
        elif isinstance(obj, (list, tuple)):
            stack.extend((v, f"{where}[{i}]", depth + 1) for i, v in enumerate(obj))
        elif isinstance(obj, int) and not isinstance(obj, bool) and abs(obj) >= limit:
            raise CertificateError(f"{what}: field {where or '(top)'!r} is an integer of "
                                   f"{len(str(abs(obj)))} digits (at most {MAX_INT_DIGITS}): "
                                   "refused")


def parse_json(text: str, what: str = "record", source: Any = None) -> Any:
    """``json.loads`` that refuses duplicate keys, deep nesting and huge integers by name
    (``source``: the file, named in the messages)."""
    where = f"{what}: {source} is" if source is not None else f"{what}:"
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicates)
    except CertificateError as exc:
        raise CertificateError(f"{where} refused: {exc}") from None
    except RecursionError:
        raise CertificateError(f"{where} JSON nested too deeply (more than {MAX_JSON_DEPTH} "
                               "levels are accepted): refused") from None
    except ValueError as exc:  # JSONDecodeError, or an integer beyond Python's digit limit
        raise CertificateError(f"{where} not valid JSON ({exc})") from None
    try:
        check_json_values(data, what)
    except CertificateError as exc:
        raise CertificateError(str(exc) if source is None else f"{source}: {exc}") from None
    return data


def read_json_file(path: str | os.PathLike[str], what: str = "record") -> Any:
    """Parse the JSON file ``path``; every failure names the file (``what`` is the reader).

    The file must be a regular file of at most :data:`MAX_JSON_BYTES`; duplicate keys, deep
    nesting and huge integers are refused (:func:`parse_json`)."""
    p = pathlib.Path(path)
    if not p.exists():
        raise FileNotFoundError(f"certificate file not found: {p}")
    if p.is_dir():
        raise IsADirectoryError(f"{what}: {p} is a directory, not a JSON file")
    raw = read_regular_file(p, what, MAX_JSON_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CertificateError(f"{what}: {p} is not a JSON text file (not UTF-8: byte "
                               f"{raw[exc.start]:#04x} at offset {exc.start})") from None
    return parse_json(text, what, p)
