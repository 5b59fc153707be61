"""msgpack codec with numpy arrays as an extension type; no pickle, no object arrays.

Array wire format (msgpack ext type 1): u8 len + dtype string (numpy `dtype.str`, e.g. "<f8"), u8 ndim,
ndim x u64 little-endian shape, then the raw C-order bytes. Allowed dtype kinds: bool, signed and
unsigned integers, floats, complex ("biufc"); object, string, void and datetime dtypes are rejected.
Decoded arrays are read-only views (no copy of the array's bytes); `.copy()` them to modify.

`pack(obj) -> bytes` and `unpack(payload) -> obj` raise BadMessage with what was wrong: msgpack-python,
for any data (tools, recordings, and message types with `Any` or nested message fields).

The hot path of typed messages (bus.messages, issue 15) runs on msgspec instead, with the same bytes on
the wire: `new_fast_packer()` and `unpack_fast` encode and decode plain data (maps, lists, scalars, bytes,
str, arrays) in C, at about half the instructions of msgpack-python for a 93-byte Ping (callgrind: pack
3.9k -> 1.9k, unpack 6.5k -> 3.0k). They are byte-for-byte msgpack-python's `use_bin_type=True` packing and
`raw=False` unpacking for every value a validated message of such a type holds (tests/bus/test_codec.py
pins each format boundary); where msgspec would differ they are not used:
  - msgspec encodes a dataclass (a nested Message: without its "v"), a set, a datetime, a plain Enum as
    values where msgpack-python calls `default` or refuses: a message type with an `Any` field (which
    may hold anything) or a nested message keeps msgpack-python (bus.fastcheck.plain_wire);
  - msgspec decodes map keys of any type (msgpack-python: str and bytes alone, strict_map_key) and the
    timestamp extension (-1) as a datetime: `unpack_fast` only feeds a compiled decoder whose fields check
    every key and value, and whatever it does not accept whole is decoded again by msgpack-python, which
    gives the error (bus.fastcheck.compile_decoder);
  - msgspec hands an extension's body to the hook as a memoryview on the payload (msgpack-python: a copied
    bytes): an array from `unpack_fast` is a read-only view on the payload, which must be `bytes` (the
    compiled decoders send any other buffer down the msgpack-python path, so a bytearray's later changes
    never show in a message);
  - limits: msgspec refuses a container whose length exceeds the bytes left before allocating it (as
    msgpack-python's max_*_len of the payload's size) and a nesting deeper than the interpreter's
    recursion limit (RecursionError; msgpack-python: StackError at 1024), both as errors the decoder falls
    back on.
"""

from __future__ import annotations

import functools
import struct
import threading
from collections.abc import Callable
from typing import Any

import msgpack
import msgspec
import numpy as np

from bus.errors import BadMessage

ARRAY_EXT = 1
ALLOWED_KINDS = "biufc"
_U64 = struct.Struct("<Q")


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return msgpack.ExtType(ARRAY_EXT, pack_array(obj))
    if isinstance(obj, np.generic):  # numpy scalars -> Python scalars
        if obj.dtype.kind in ALLOWED_KINDS and obj.dtype.kind != "c":
            return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise BadMessage(f"cannot encode a value of type {type(obj).__name__}")


def pack_array(arr: np.ndarray) -> bytes:
    """The ext-type body for one array (one copy of the data)."""
    if arr.dtype.kind not in ALLOWED_KINDS:
        raise BadMessage(f"array dtype {arr.dtype} is not allowed (kinds {ALLOWED_KINDS!r} only)")
    if arr.ndim > 32:
        raise BadMessage(f"array has {arr.ndim} dimensions (at most 32)")
    if not arr.flags.c_contiguous:
        arr = np.ascontiguousarray(arr)  # (keeps ndim >= 1; only reached for ndim >= 1)
    dtype = arr.dtype.str.encode("ascii")
    header = bytes((len(dtype),)) + dtype + bytes((arr.ndim,)) + b"".join(_U64.pack(n) for n in arr.shape)
    return b"".join((header, arr.reshape(-1).data.cast("B") if arr.size else b""))


def unpack_array(data: bytes | memoryview) -> np.ndarray:
    """Parse one ext-type body; BadMessage if the header or the byte count is inconsistent."""
    try:
        n = data[0]
        dtype = np.dtype(str(data[1:1 + n], "ascii"))  # bytes, or a memoryview (unpack_fast)
        ndim = data[1 + n]
        offset = 2 + n
        shape = tuple(_U64.unpack_from(data, offset + 8 * i)[0] for i in range(ndim))
        offset += 8 * ndim
    except (IndexError, TypeError, ValueError, UnicodeDecodeError, struct.error) as exc:
        raise BadMessage(f"malformed array header: {exc}") from exc
    if dtype.kind not in ALLOWED_KINDS:
        raise BadMessage(f"array dtype {dtype} is not allowed (kinds {ALLOWED_KINDS!r} only)")
    count = 1
    for dim in shape:
        count *= dim
    if count * dtype.itemsize != len(data) - offset:
        raise BadMessage(f"array of shape {shape} and dtype {dtype} needs {count * dtype.itemsize} bytes, "
                         f"got {len(data) - offset}")
    return np.frombuffer(data, dtype=dtype, count=count, offset=offset).reshape(shape)


def ext_hook(code: int, data: bytes) -> Any:
    """msgpack's ext_hook for the bus's extension types (arrays); unpack's, and bus.messages.decode's."""
    if code == ARRAY_EXT:
        return unpack_array(data)
    raise BadMessage(f"unknown msgpack extension type {code}")


class _Packers(threading.local):
    """One reusable msgpack.Packer per thread and `default` hook: reusing one saves about half the cost
    of packing a small message (measured 4.0 -> 1.7 us for a 93-byte Ping); a Packer resets itself when
    packing fails, and is never shared between threads."""

    def __init__(self) -> None:
        self.by_default: dict[Any, msgpack.Packer] = {}

    def get(self, default: Any) -> msgpack.Packer:
        packer = self.by_default.get(default)
        if packer is None:
            packer = self.by_default[default] = new_packer(default)
        return packer


def new_packer(default: Any = None) -> msgpack.Packer:
    """A msgpack Packer with the codec's options (`pack` holds one per thread; one used by a single thread
    may be kept by its user, as a bus does for its loop: bus.messages.encoder). Raises msgpack's own
    errors: TypeError, ValueError, OverflowError (`pack` turns them into BadMessage)."""
    return msgpack.Packer(default=default or _default, use_bin_type=True)


_PACKERS = _Packers()


def pack(obj: Any, default: Any = None) -> bytes:
    """Encode maps, lists, scalars, bytes, str and numpy arrays (`default` handles further types)."""
    try:
        packer = _PACKERS.by_default.get(default or _default)  # this thread's, without a call when cached
        return (packer or _PACKERS.get(default or _default)).pack(obj)
    except BadMessage:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise BadMessage(f"cannot encode: {exc}") from exc


# msgpack.unpackb with the codec's options, raising msgpack's own errors (`unpack` turns them into
# BadMessage; bus.fastcheck's compiled decoders call this directly and fall back on any error)
unpack_raw = functools.partial(msgpack.unpackb, ext_hook=ext_hook, raw=False, strict_map_key=True, use_list=True)


def unpack(payload: bytes | bytearray | memoryview) -> Any:
    """Decode one msgpack object; BadMessage if it is not exactly one valid object."""
    try:
        return unpack_raw(payload)
    except BadMessage:
        raise
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, TypeError) as exc:
        raise BadMessage(f"payload is not valid msgpack: {type(exc).__name__}: {exc}") from exc
    except Exception as exc:  # msgpack raises a few odd ones (e.g. OutOfData is a ValueError subclass)
        raise BadMessage(f"payload is not valid msgpack: {type(exc).__name__}: {exc}") from exc


# ---------------------------------------------------------------------------------------------------
# the hot path of typed messages: msgspec, the same bytes (module docstring)

def _fast_default(obj: Any) -> Any:
    """msgspec's enc_hook: what msgpack-python packs through `_default` or natively as its base type."""
    if isinstance(obj, np.ndarray):
        return msgspec.msgpack.Ext(ARRAY_EXT, pack_array(obj))
    if isinstance(obj, np.generic):  # numpy scalars -> Python scalars
        if obj.dtype.kind in ALLOWED_KINDS and obj.dtype.kind != "c":
            return obj.item()
    # subclasses msgpack-python packs as their base (msgspec calls this hook for them): bool cannot be
    # subclassed, and str and int Enums msgspec encodes itself, by value, as msgpack-python does
    for base in (str, int, float):
        if isinstance(obj, base):
            return base(obj)
    raise BadMessage(f"cannot encode a value of type {type(obj).__name__}")


FAST_PACK_ERRORS = (TypeError, ValueError, OverflowError, RecursionError)  # what msgspec's encode raises


def new_fast_packer() -> Callable[[Any], bytes]:
    """msgspec's encode with the bus's arrays: msgpack-python's bytes for plain data (module docstring).
    Raises BadMessage (from the hook) or FAST_PACK_ERRORS (its user turns them into BadMessage); safe to
    share between threads (msgspec keeps no state between calls)."""
    return msgspec.msgpack.Encoder(enc_hook=_fast_default).encode


def _fast_ext_hook(code: int, data: memoryview) -> Any:
    if code == ARRAY_EXT:
        return unpack_array(data)
    raise BadMessage(f"unknown msgpack extension type {code}")


# msgspec's decode to plain data, raising its own errors (DecodeError, ValidationError, RecursionError,
# BadMessage from the extension hook): for compiled decoders only, which fall back on msgpack-python
unpack_fast = msgspec.msgpack.Decoder(ext_hook=_fast_ext_hook).decode
