"""The serialized FMU state of the project's FMUs: a format of ours, parsed, never executed.

``dumps(state, guid, model, roots)`` / ``loads(blob, roots)`` replace pickle for
fmi2SerializeFMUstate / fmi2DeSerializeFMUstate: a state file is data a user may get
from someone else, and unpickling it could run any code. Layout (little-endian)::

    b"FMUSTATE"  u16 version  u16 n + GUID (UTF-8)  u16 n + model (UTF-8)
    u64 payload size  u32 CRC-32 of the payload  payload

The payload is one tagged value: None, bool, int, float, complex, str, bytes, list, tuple,
dict, set, frozenset, numpy arrays and scalars of numeric dtypes, enums, named tuples and
objects (dataclasses, plain or ``__slots__`` classes). A class is named by module and
qualified name and only resolved among modules *already imported* whose top-level package
is in ``roots`` (the FMU's own packages); objects are rebuilt with ``object.__new__`` and
their attributes set, no ``__init__``/``__setstate__``/``__reduce__`` is called. Objects
seen twice are written once and referenced (shared arrays stay shared).

Every inconsistency -- magic, version, sizes, CRC, an unknown tag, a class outside
``roots``, trailing bytes -- raises :class:`StateFormatError` (a ValueError) naming it.
"""
from __future__ import annotations

import dataclasses
import enum
import re
import struct
import sys
import zlib
from typing import Any, Iterable

import numpy as np

MAGIC = b"FMUSTATE"
VERSION = 1
MAX_DEPTH = 200
_HEAD = struct.Struct("<8sH")
_U16, _U32, _U64, _I64, _F64 = (struct.Struct(f) for f in ("<H", "<I", "<Q", "<q", "<d"))
_DTYPE = re.compile(r"^[<>|=]?[biufc][0-9]{1,2}$")


class StateFormatError(ValueError):
    """The bytes are not a serialized state this FMU can read."""


# ---------------------------------------------------------------------- writing
class _Writer:
    def __init__(self, roots: frozenset):
        self.roots, self.out, self.memo = roots, [], {}

    def str_(self, s: str) -> None:
        b = s.encode("utf-8")
        self.out += [_U32.pack(len(b)), b]

    def value(self, v: Any, depth: int = 0) -> None:
        if depth > MAX_DEPTH:
            raise StateFormatError(f"state nested deeper than {MAX_DEPTH} levels")
        out = self.out
        if v is None:
            out.append(b"N")
        elif v is True or v is False:
            out.append(b"T" if v else b"F")
        elif isinstance(v, np.generic):
            self._dtype(b"g", v.dtype)
            b = v.tobytes()
            out += [_U32.pack(len(b)), b]
        elif isinstance(v, enum.Enum):
            out.append(b"e")
            self._class(type(v))
            self.str_(v.name)
        elif type(v) is int:
            if -(1 << 63) <= v < (1 << 63):
                out += [b"i", _I64.pack(v)]
            else:
                out.append(b"I")
                self.str_(str(v))
        elif type(v) is float:
            out += [b"f", _F64.pack(v)]
        elif type(v) is complex:
            out += [b"c", _F64.pack(v.real), _F64.pack(v.imag)]
        elif type(v) is str:
            out.append(b"s")
            self.str_(v)
        elif type(v) is bytes:
            out += [b"y", _U32.pack(len(v)), v]
        elif id(v) in self.memo and self.memo[id(v)][1] is v:
            out += [b"r", _U32.pack(self.memo[id(v)][0])]
        elif type(v) in (tuple, frozenset):
            items = list(v)
            out += [b"t" if type(v) is tuple else b"Z", _U32.pack(len(items))]
            for item in items:
                self.value(item, depth + 1)
            self._remember(v)  # (immutable: known once its items are)
        elif type(v) in (list, set):
            self._remember(v)
            out += [b"l" if type(v) is list else b"S", _U32.pack(len(v))]
            for item in v:
                self.value(item, depth + 1)
        elif type(v) is dict:
            self._remember(v)
            out += [b"d", _U32.pack(len(v))]
            for key, item in v.items():
                self.value(key, depth + 1)
                self.value(item, depth + 1)
        elif type(v) is np.ndarray:
            self._remember(v)
            self._dtype(b"a", v.dtype)
            out += [bytes([v.ndim])] + [_U64.pack(n) for n in v.shape]
            b = np.ascontiguousarray(v).tobytes()
            out += [_U64.pack(len(b)), b]
        elif isinstance(v, tuple) and hasattr(type(v), "_fields"):  # a named tuple
            out.append(b"n")
            self._class(type(v))
            self.value(tuple(v), depth + 1)
        else:
            self._object(v, depth)

    def _remember(self, v) -> None:
        self.memo[id(v)] = (len(self.memo), v)

    def _dtype(self, tag: bytes, dtype: np.dtype) -> None:
        if dtype.kind not in "biufc":
            raise StateFormatError(f"numpy dtype {dtype} cannot be serialized")
        self.out.append(tag)
        self.str_(dtype.str)

    def _class(self, cls: type) -> None:
        _check_class(cls, self.roots)
        self.str_(cls.__module__)
        self.str_(cls.__qualname__)

    def _object(self, v: Any, depth: int) -> None:
        cls = type(v)
        if dataclasses.is_dataclass(v) or hasattr(v, "__dict__") or hasattr(cls, "__slots__"):
            self._remember(v)
            self.out.append(b"o")
            self._class(cls)
            attrs = dict(getattr(v, "__dict__", {}))
            for slot in _slots(cls):
                if hasattr(v, slot):
                    attrs[slot] = getattr(v, slot)
            self.out.append(_U32.pack(len(attrs)))
            for key, item in attrs.items():
                self.str_(key)
                self.value(item, depth + 1)
        else:
            raise StateFormatError(f"a {cls.__module__}.{cls.__qualname__} cannot be serialized")


def _slots(cls: type) -> list:
    names = []
    for klass in cls.__mro__:
        slots = klass.__dict__.get("__slots__", ())
        names += [slots] if isinstance(slots, str) else [s for s in slots if s not in ("__dict__", "__weakref__")]
    return names


def _check_class(cls: type, roots: frozenset) -> None:
    if cls.__module__.split(".")[0] not in roots or "<" in cls.__qualname__:
        raise StateFormatError(f"class {cls.__module__}.{cls.__qualname__} is not one of this FMU's "
                               f"packages ({', '.join(sorted(roots))})")


def dumps(state: Any, guid: str, model: str, roots: Iterable[str]) -> bytes:
    """The bytes of ``state`` for the FMU ``model`` of GUID ``guid`` (classes from ``roots``)."""
    w = _Writer(frozenset(roots))
    w.value(state)
    payload = b"".join(w.out)
    g, m = guid.encode("utf-8"), model.encode("utf-8")
    return b"".join([_HEAD.pack(MAGIC, VERSION), _U16.pack(len(g)), g, _U16.pack(len(m)), m,
                     _U64.pack(len(payload)), _U32.pack(zlib.crc32(payload)), payload])


# ---------------------------------------------------------------------- reading
class _Reader:
    def __init__(self, data: memoryview, pos: int, roots: frozenset):
        self.data, self.pos, self.roots, self.memo = data, pos, roots, []

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > len(self.data):
            raise StateFormatError(f"truncated: {n} bytes wanted at offset {self.pos} of {len(self.data)}")
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk

    def unpack(self, s: struct.Struct):
        return s.unpack(self.take(s.size))[0]

    def count(self) -> int:
        n = self.unpack(_U32)
        if n > len(self.data) - self.pos:  # every item takes at least one byte
            raise StateFormatError(f"a count of {n} items at offset {self.pos} exceeds the data")
        return n

    def str_(self) -> str:
        try:
            return str(self.take(self.unpack(_U32)), "utf-8")
        except UnicodeDecodeError:
            raise StateFormatError(f"a string before offset {self.pos} is not UTF-8") from None

    def dtype(self) -> np.dtype:
        text = self.str_()
        if not _DTYPE.match(text):
            raise StateFormatError(f"numpy dtype {text!r} is not allowed")
        try:
            return np.dtype(text)
        except TypeError:
            raise StateFormatError(f"numpy dtype {text!r} is not valid") from None

    def klass(self) -> type:
        module, qualname = self.str_(), self.str_()
        if module.split(".")[0] not in self.roots or "<" in qualname:
            raise StateFormatError(f"class {module}.{qualname} is not one of this FMU's packages")
        obj = sys.modules.get(module)  # never imported here
        for part in qualname.split("."):
            obj = getattr(obj, part, None) if obj is not None and not part.startswith("__") else None
        if not isinstance(obj, type) or obj.__module__ != module:
            raise StateFormatError(f"class {module}.{qualname} is not loaded in this process")
        return obj

    def value(self, depth: int = 0) -> Any:
        if depth > MAX_DEPTH:
            raise StateFormatError(f"state nested deeper than {MAX_DEPTH} levels")
        tag = bytes(self.take(1))
        if tag == b"N":
            return None
        if tag in (b"T", b"F"):
            return tag == b"T"
        if tag == b"i":
            return self.unpack(_I64)
        if tag == b"I":
            text = self.str_()
            if not re.fullmatch(r"-?[0-9]{1,4000}", text):
                raise StateFormatError("a malformed integer")
            return int(text)
        if tag == b"f":
            return self.unpack(_F64)
        if tag == b"c":
            return complex(self.unpack(_F64), self.unpack(_F64))
        if tag == b"s":
            return self.str_()
        if tag == b"y":
            return bytes(self.take(self.unpack(_U32)))
        if tag == b"g":
            dt = self.dtype()
            raw = self.take(self.unpack(_U32))
            if len(raw) != dt.itemsize:
                raise StateFormatError(f"a {dt} scalar of {len(raw)} bytes")
            return np.frombuffer(raw, dt)[0]
        if tag == b"r":
            k = self.unpack(_U32)
            if k >= len(self.memo):
                raise StateFormatError(f"a reference to object {k} of {len(self.memo)}")
            return self.memo[k]
        if tag in (b"t", b"Z"):
            items = [self.value(depth + 1) for _ in range(self.count())]
            v = tuple(items) if tag == b"t" else frozenset(self._hashable(items))
            self.memo.append(v)
            return v
        if tag in (b"l", b"S"):
            v = [] if tag == b"l" else set()
            self.memo.append(v)
            n = self.count()
            if tag == b"l":
                v.extend(self.value(depth + 1) for _ in range(n))
            else:
                v.update(self._hashable([self.value(depth + 1) for _ in range(n)]))
            return v
        if tag == b"d":
            v = {}
            self.memo.append(v)
            for _ in range(self.count()):
                key = self.value(depth + 1)
                self._hashable([key])
                v[key] = self.value(depth + 1)
            return v
        if tag == b"a":
            return self._array()
        if tag == b"e":
            cls = self.klass()
            name = self.str_()
            if not issubclass(cls, enum.Enum) or name not in cls.__members__:
                raise StateFormatError(f"{cls.__qualname__}.{name} is not an enum member")
            return cls.__members__[name]
        if tag == b"n":
            cls = self.klass()
            items = self.value(depth + 1)
            if not (issubclass(cls, tuple) and hasattr(cls, "_fields")) or type(items) is not tuple \
                    or len(items) != len(cls._fields):
                raise StateFormatError(f"{cls.__qualname__} is not a named tuple of {len(items)} fields")
            return tuple.__new__(cls, items)
        if tag == b"o":
            return self._object(depth)
        raise StateFormatError(f"unknown tag {tag!r} at offset {self.pos - 1}")

    @staticmethod
    def _hashable(items):
        try:
            for item in items:
                hash(item)
        except TypeError:
            raise StateFormatError("an unhashable set item or dict key") from None
        return items

    def _array(self) -> np.ndarray:
        dt = self.dtype()
        ndim = self.take(1)[0]
        if ndim > 32:
            raise StateFormatError(f"an array of {ndim} dimensions")
        shape = tuple(self.unpack(_U64) for _ in range(ndim))
        nbytes = self.unpack(_U64)
        size = 1
        for n in shape:
            size *= n
        if nbytes != size * dt.itemsize:
            raise StateFormatError(f"an array of shape {shape} and dtype {dt} with {nbytes} bytes")
        v = np.frombuffer(self.take(nbytes), dt).reshape(shape).copy()
        self.memo.append(v)
        return v

    def _object(self, depth: int) -> Any:
        cls = self.klass()
        if issubclass(cls, (tuple, enum.Enum, type)) or cls.__new__ is not object.__new__:
            raise StateFormatError(f"{cls.__qualname__} objects are not rebuilt from a state")
        obj = object.__new__(cls)
        self.memo.append(obj)
        slots = set(_slots(cls))
        has_dict = hasattr(obj, "__dict__")
        for _ in range(self.count()):
            key, item = self.str_(), self.value(depth + 1)
            if key in slots:
                object.__setattr__(obj, key, item)
            elif has_dict and key.isidentifier():
                obj.__dict__[key] = item
            else:
                raise StateFormatError(f"{cls.__qualname__} has no attribute {key!r}")
        return obj


def read_header(blob: bytes) -> tuple[int, str, str, int]:
    """(version, guid, model, offset of the payload) of a serialized state; checks magic,
    sizes and CRC (not the version: :func:`loads` does)."""
    data = memoryview(bytes(blob))
    r = _Reader(data, 0, frozenset())
    try:
        magic, version = _HEAD.unpack(r.take(_HEAD.size))
    except StateFormatError:
        raise StateFormatError(f"{len(data)} bytes are not an FMU state (too short)") from None
    if magic != MAGIC:
        raise StateFormatError("not an FMU state of this project (no FMUSTATE header)")
    try:
        guid = str(r.take(r.unpack(_U16)), "utf-8")
        model = str(r.take(r.unpack(_U16)), "utf-8")
    except UnicodeDecodeError:
        raise StateFormatError("the state's header is corrupt") from None
    size, crc = r.unpack(_U64), r.unpack(_U32)
    if size != len(data) - r.pos:
        raise StateFormatError(f"the state's payload is {len(data) - r.pos} bytes, its header says "
                               f"{size} (truncated or padded)")
    if zlib.crc32(data[r.pos:]) != crc:
        raise StateFormatError("the state's payload does not match its checksum (corrupt)")
    return version, guid, model, r.pos


def loads(blob: bytes, roots: Iterable[str]) -> tuple[str, str, Any]:
    """(guid, model, state) of a serialized state; classes only from ``roots``."""
    version, guid, model, pos = read_header(blob)
    if version != VERSION:
        raise StateFormatError(f"state format version {version}, this FMU reads version {VERSION}")
    r = _Reader(memoryview(bytes(blob)), pos, frozenset(roots))
    try:
        state = r.value()
    except RecursionError:
        raise StateFormatError("the state is nested too deeply") from None
    if r.pos != len(r.data):
        raise StateFormatError(f"{len(r.data) - r.pos} bytes after the state")
    return guid, model, state
