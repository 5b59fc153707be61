"""Field validators compiled once per message type from its annotations (used by bus.messages).

Each annotation becomes a function `check(value, path) -> value` that returns the value (converted where
the wire form differs: int -> float for float fields, list -> tuple, map -> nested message) or raises
BadMessage naming the field path and what was wrong. Markers refine a field through `typing.Annotated`:

    Annotated[float, AllowNaN()]                   NaN and +-inf accepted (floats are finite otherwise)
    Annotated[int, Range(1, 16384)]                inclusive bounds for int or float
    Annotated[np.ndarray, Array("float64", (3, 3))]  dtype and shape (None = any length on that axis)
    Annotated[str, KeyChunk()]                     a name that becomes a key chunk (bus.keys: letters, digits,
                                                   '_', '-', '.'; at most 64 characters): camera names, consumers
    Annotated[str, MaxLen(65536)]                  at most n items (characters, bytes, list items, map entries)

Every value is compared type-first (`type(v) is ...` before any `==`, `<` or `in`: an array's comparison
is elementwise and a peer chooses the types), and every error text is built from `describe`, a bounded
repr (reprlib: depth, length and size limited), so no value a peer sends can make the error itself fail.
`Any` fields accept plain msgpack data nested at most MAX_DEPTH deep.
"""

from __future__ import annotations

import math
import reprlib
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union

import numpy as np

from bus.errors import BadMessage
from bus.keys import CHUNK_RE

Check = Callable[[Any, str], Any]
MAX_DEPTH = 32  # nesting of an `Any` field: ExperimentReport and TrialEvent data are 3-4 deep in practice
KEY_CHUNK_MAX = 64  # characters of a KeyChunk field (camera names are "left", "right")


@dataclass(frozen=True)
class AllowNaN:
    """Marker: this float field may be NaN or infinite."""


@dataclass(frozen=True)
class Range:
    """Marker: inclusive bounds for an int or float field (None = unbounded)."""

    lo: float | None = None
    hi: float | None = None


@dataclass(frozen=True)
class Array:
    """Marker for np.ndarray fields: required dtype (None = any numeric), shape (None entries = any)."""

    dtype: str | None = None
    shape: tuple[int | None, ...] | None = None
    finite: bool = True  # float arrays must be free of NaN/inf unless finite=False


@dataclass(frozen=True)
class KeyChunk:
    """Marker for str fields that become a key chunk (or a name in one): bus.keys' alphabet, bounded length."""

    max_len: int = KEY_CHUNK_MAX


@dataclass(frozen=True)
class MaxLen:
    """Marker: at most `n` characters (str), bytes, list items or map entries."""

    n: int


class _BoundedRepr(reprlib.Repr):
    """reprlib with limits for everything a payload can hold: bytes and arrays are summarised, never
    formatted whole (repr of 8 MiB of bytes would be 32 MiB of text), nesting is cut at 3 levels."""

    def __init__(self) -> None:
        super().__init__()
        self.maxlevel, self.maxstring, self.maxother, self.maxlong = 3, 40, 40, 40
        self.maxlist = self.maxtuple = self.maxdict = self.maxset = 4

    def repr_bytes(self, value: bytes, level: int) -> str:
        return repr(value[:24]) + (f"... ({len(value)} B)" if len(value) > 24 else "")

    repr_bytearray = repr_bytes

    def repr_memoryview(self, value: memoryview, level: int) -> str:
        return f"memoryview ({value.nbytes} B)"

    def repr_ndarray(self, value: np.ndarray, level: int) -> str:
        return f"array(shape={value.shape}, dtype={value.dtype})"

    def repr_instance(self, value: Any, level: int) -> str:
        try:
            return super().repr_instance(value, level)
        except Exception:  # a repr that fails (or recurses) is described by its type alone
            return f"<{type(value).__name__}>"


_REPR = _BoundedRepr()


def bounded_repr(value: Any) -> str:
    """A repr of at most a few dozen characters of any value, never raising."""
    try:
        return _REPR.repr(value)
    except Exception:  # RecursionError included: the text only names the value's type then
        return f"<{type(value).__name__}>"


def describe(value: Any) -> str:
    """`<type> <bounded repr>` for error texts."""
    return f"{type(value).__name__} {bounded_repr(value)}"


_describe = describe


def _fail(path: str, expected: str, value: Any) -> BadMessage:
    return BadMessage(f"{path}: expected {expected}, got {_describe(value)}")


def _check_float(markers: tuple) -> Check:
    allow_nan = any(isinstance(m, AllowNaN) for m in markers)
    bounds = [m for m in markers if isinstance(m, Range)]

    def check(value: Any, path: str) -> Any:
        if type(value) is not float:
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise _fail(path, "a float", value)
            value = float(value)
        if not allow_nan and not math.isfinite(value):
            raise BadMessage(f"{path}: expected a finite float, got {value}")
        for b in bounds:
            if (b.lo is not None and value < b.lo) or (b.hi is not None and value > b.hi):
                raise BadMessage(f"{path}: {value} is outside [{b.lo}, {b.hi}]")
        return value

    return check


def _check_int(markers: tuple) -> Check:
    bounds = [m for m in markers if isinstance(m, Range)]

    def check(value: Any, path: str) -> Any:
        if type(value) is not int:
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                raise _fail(path, "an int", value)
            value = int(value)
        for b in bounds:
            if (b.lo is not None and value < b.lo) or (b.hi is not None and value > b.hi):
                raise BadMessage(f"{path}: {value} is outside [{b.lo}, {b.hi}]")
        return value

    return check


def _check_exact(kind: type, name: str, markers: tuple = ()) -> Check:
    chunk = next((m for m in markers if isinstance(m, KeyChunk)), None)
    limit = next((m.n for m in markers if isinstance(m, MaxLen)), None)
    if chunk is not None and kind is not str:
        raise TypeError("KeyChunk() marks str fields only")

    def convert(value: Any, path: str) -> Any:
        if type(value) is kind:
            return value
        if kind is bool and isinstance(value, np.bool_):
            return bool(value)
        if kind is bytes and isinstance(value, (bytearray, memoryview)):
            return bytes(value)
        raise _fail(path, name, value)

    if chunk is None and limit is None:
        return convert

    def check(value: Any, path: str) -> Any:
        value = convert(value, path)
        if limit is not None and len(value) > limit:
            raise BadMessage(f"{path}: {len(value)} {'characters' if kind is str else 'bytes'} exceed the cap "
                             f"of {limit}")
        if chunk is not None and (len(value) > chunk.max_len or not CHUNK_RE.fullmatch(value)):
            raise BadMessage(f"{path}: {bounded_repr(value)} is not a name that can form a key (1 to "
                             f"{chunk.max_len} letters, digits, '_', '-', '.')")
        return value

    return check


def _check_any(value: Any, path: str) -> Any:
    """Plain msgpack data (the codec only yields maps, lists, scalars, bytes and arrays), at most MAX_DEPTH
    deep: walked without recursion, so depth costs no Python stack."""
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if type(item) is dict or type(item) is list:
            if depth > MAX_DEPTH:
                raise BadMessage(f"{path}: nested deeper than {MAX_DEPTH} levels")
            stack.extend((v, depth + 1) for v in (item.values() if type(item) is dict else item))
    return value


def _check_array(spec: Array) -> Check:
    dtype = np.dtype(spec.dtype) if spec.dtype else None

    def check(value: Any, path: str) -> Any:
        if not isinstance(value, np.ndarray):
            raise _fail(path, "a numpy array", value)
        if dtype is not None and value.dtype != dtype:
            raise BadMessage(f"{path}: expected dtype {dtype}, got {value.dtype}")
        if value.dtype.kind not in "biufc":
            raise BadMessage(f"{path}: dtype {value.dtype} is not numeric")
        if spec.shape is not None:
            if value.ndim != len(spec.shape) or any(
                    want is not None and want != got for want, got in zip(spec.shape, value.shape)):
                raise BadMessage(f"{path}: expected shape {_shape_text(spec.shape)}, got {value.shape}")
        if spec.finite and value.dtype.kind in "fc" and not np.isfinite(value).all():
            raise BadMessage(f"{path}: array holds NaN or infinite values")
        return value

    return check


def _shape_text(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("*" if s is None else str(s) for s in shape) + (",)" if len(shape) == 1 else ")")


def _check_literal(choices: tuple) -> Check:
    def check(value: Any, path: str) -> Any:
        for choice in choices:
            if type(value) is type(choice) and value == choice:  # type first: an array's == is elementwise
                return choice
        raise _fail(path, "one of " + ", ".join(repr(c) for c in choices), value)

    return check


def _check_optional(inner: Check) -> Check:
    def check(value: Any, path: str) -> Any:
        return None if value is None else inner(value, path)

    return check


def _check_union(options: list[Check], text: str) -> Check:
    def check(value: Any, path: str) -> Any:
        for option in options:
            try:
                return option(value, path)
            except BadMessage:
                pass
        raise _fail(path, text, value)

    return check


def _check_sequence(item: Check, as_tuple: bool, limit: int | None = None) -> Check:
    def check(value: Any, path: str) -> Any:
        if not isinstance(value, (list, tuple)):
            raise _fail(path, "a list", value)
        if limit is not None and len(value) > limit:
            raise BadMessage(f"{path}: {len(value)} items exceed the cap of {limit}")
        out = [item(v, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if as_tuple else out

    return check


def _check_fixed_tuple(items: list[Check]) -> Check:
    def check(value: Any, path: str) -> Any:
        if not isinstance(value, (list, tuple)) or len(value) != len(items):
            raise _fail(path, f"a list of {len(items)} items", value)
        return tuple(c(v, f"{path}[{i}]") for i, (c, v) in enumerate(zip(items, value)))

    return check


def _check_dict(key: Check, val: Check, limit: int | None = None) -> Check:
    def check(value: Any, path: str) -> Any:
        if not isinstance(value, dict):
            raise _fail(path, "a map", value)
        if limit is not None and len(value) > limit:
            raise BadMessage(f"{path}: {len(value)} entries exceed the cap of {limit}")
        return {key(k, f"{path} key"): val(v, f"{path}[{bounded_repr(k)}]") for k, v in value.items()}

    return check


def _check_nested(cls: type, from_map: Callable[[type, Any, str], Any]) -> Check:
    def check(value: Any, path: str) -> Any:
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            return from_map(cls, value, path)
        raise _fail(path, f"a {cls.__name__}", value)

    return check


def compile_check(annotation: Any, from_map: Callable[[type, Any, str], Any],
                  is_message: Callable[[Any], bool]) -> Check:
    """One checker for one annotation; TypeError for an annotation the bus cannot carry."""
    markers: tuple = ()
    if typing.get_origin(annotation) is Annotated:
        annotation, *extra = typing.get_args(annotation)
        markers = tuple(extra)
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is float:
        return _check_float(markers)
    if annotation is int:
        return _check_int(markers)
    if annotation in (bool, str, bytes):
        return _check_exact(annotation, {bool: "a bool", str: "a str", bytes: "bytes"}[annotation], markers)
    if annotation is np.ndarray:
        spec = next((m for m in markers if isinstance(m, Array)), Array())
        return _check_array(spec)
    if annotation is Any:
        return _check_any
    if origin is Literal:
        return _check_literal(args)
    if origin in (Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        inner = (compile_check(rest[0], from_map, is_message) if len(rest) == 1 else
                 _check_union([compile_check(a, from_map, is_message) for a in rest],
                              " or ".join(getattr(a, "__name__", str(a)) for a in rest)))
        return _check_optional(inner) if len(rest) < len(args) else inner
    limit = next((m.n for m in markers if isinstance(m, MaxLen)), None)
    if origin is list:
        return _check_sequence(compile_check(args[0], from_map, is_message), as_tuple=False, limit=limit)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _check_sequence(compile_check(args[0], from_map, is_message), as_tuple=True, limit=limit)
        return _check_fixed_tuple([compile_check(a, from_map, is_message) for a in args])
    if origin is dict:
        return _check_dict(compile_check(args[0], from_map, is_message),
                           compile_check(args[1], from_map, is_message), limit)
    if is_message(annotation):
        return _check_nested(annotation, from_map)
    raise TypeError(f"the bus cannot carry fields annotated {annotation!r}")
