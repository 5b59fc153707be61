"""msgpack codec with numpy arrays as an extension type; no pickle, no object arrays.

Array wire format (msgpack ext type 1): u8 len + dtype string (numpy `dtype.str`, e.g. "<f8"), u8 ndim,
ndim x u64 little-endian shape, then the raw C-order bytes. Allowed dtype kinds: bool, signed and
unsigned integers, floats, complex ("biufc"); object, string, void and datetime dtypes are rejected.
Decoded arrays are read-only views on the received payload (no copy); `.copy()` them to modify.

`pack(obj) -> bytes` and `unpack(payload) -> obj` raise BadMessage with what was wrong.
"""

from __future__ import annotations

import functools
import struct
import threading
from typing import Any

import msgpack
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


def unpack_array(data: bytes) -> np.ndarray:
    """Parse one ext-type body; BadMessage if the header or the byte count is inconsistent."""
    try:
        n = data[0]
        dtype = np.dtype(data[1:1 + n].decode("ascii"))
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
