"""Typed PostgreSQL array parameters, encoded in the binary array format in a few C-level calls.

psycopg adapts a Python list by first scanning it for its element type and then dumping element
by element in Python; for the worker's bulk statements (tens of arrays per batch) that was a
fifth of the worker's CPU. Here the type is named by the wrapper (``F8(values)``, ``I4``, ``I8``,
``Bool``, ``Text``, ``Ts``) and the array is built at once: numpy for the fixed-width types,
``bytes.join`` for text. ``None`` elements become NULLs.

Binary array format (PostgreSQL ``array_recv``): int4 ndim, int4 has-nulls flag, oid element
type, per dimension int4 length and int4 lower bound (1); then per element int4 byte length
(-1 for NULL) and the element's binary form (big-endian integers and IEEE floats, timestamptz
as int8 microseconds since 2000-01-01 UTC).
"""
from __future__ import annotations

import struct
import weakref
from datetime import UTC, datetime, timedelta

import numpy as np
from psycopg.adapt import Dumper
from psycopg.pq import Format

__all__ = ["F8", "I4", "I8", "Bool", "Text", "Ts", "register"]

_NULL = struct.pack(">i", -1)
_HEAD = struct.Struct(">iiIii")
_PG_EPOCH = datetime(2000, 1, 1, tzinfo=UTC)
_US = timedelta(microseconds=1)


class _Array:
    __slots__ = ("values",)
    elem_oid = 0
    array_oid = 0

    def __init__(self, values) -> None:
        self.values = values if isinstance(values, list) else list(values)

    def encode(self) -> bytes:
        v = self.values
        if not v:
            return struct.pack(">iiI", 0, 0, self.elem_oid)
        nulls = None in v
        return _HEAD.pack(1, 1 if nulls else 0, self.elem_oid, len(v), 1) + self._body(v, nulls)

    def _body(self, v: list, nulls: bool) -> bytes:
        raise NotImplementedError


class _Fixed(_Array):
    __slots__ = ()
    dtype: np.dtype = np.dtype(">f8")
    width = 8

    def _convert(self, v: list) -> list:
        return v

    def _body(self, v: list, nulls: bool) -> bytes:
        v = self._convert(v)
        if not nulls:
            a = np.empty(len(v), np.dtype([("n", ">i4"), ("v", self.dtype)]))
            a["n"] = self.width
            a["v"] = v
            return a.tobytes()
        head = struct.pack(">i", self.width)
        return b"".join(_NULL if x is None else head + np.array(x, self.dtype).tobytes() for x in v)


class F8(_Fixed):
    __slots__ = ()
    elem_oid, array_oid, dtype, width = 701, 1022, np.dtype(">f8"), 8


class I8(_Fixed):
    __slots__ = ()
    elem_oid, array_oid, dtype, width = 20, 1016, np.dtype(">i8"), 8


class I4(_Fixed):
    __slots__ = ()
    elem_oid, array_oid, dtype, width = 23, 1007, np.dtype(">i4"), 4


class Bool(_Fixed):
    __slots__ = ()
    elem_oid, array_oid, dtype, width = 16, 1000, np.dtype("u1"), 1


class Ts(_Fixed):
    """timestamptz from aware datetimes (naive ones are refused: PoleWatch stores UTC only)."""

    __slots__ = ()
    elem_oid, array_oid, dtype, width = 1184, 1185, np.dtype(">i8"), 8

    def _convert(self, v: list) -> list:
        out = []
        for t in v:
            if t is not None and t.tzinfo is None:
                raise ValueError(f"naive datetime {t!r}: PoleWatch stores UTC-aware times only")
            out.append(None if t is None else (t - _PG_EPOCH) // _US)
        return out


class Text(_Array):
    __slots__ = ()
    elem_oid, array_oid = 25, 1009

    def _body(self, v: list, nulls: bool) -> bytes:
        parts = []
        for s in v:
            if s is None:
                parts.append(_NULL)
            else:
                b = s.encode()
                parts.append(struct.pack(">i", len(b)) + b)
        return b"".join(parts)


def _dumper(cls: type[_Array]) -> type[Dumper]:
    class _D(Dumper):
        format = Format.BINARY
        oid = cls.array_oid

        def dump(self, obj: _Array) -> bytes:
            return obj.encode()

    _D.__name__ = f"{cls.__name__}Dumper"
    return _D


_DUMPERS = {cls: _dumper(cls) for cls in (F8, I8, I4, Bool, Ts, Text)}
_registered: weakref.WeakSet = weakref.WeakSet()


def register(conn) -> None:
    """Teach a psycopg connection the wrappers (once per connection)."""
    if conn in _registered:
        return
    for cls, d in _DUMPERS.items():
        conn.adapters.register_dumper(cls, d)
    _registered.add(conn)
