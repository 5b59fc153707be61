"""The msgpack codec: numpy arrays as an extension type, no pickle, clear errors."""

import msgpack
import numpy as np
import pytest

from bus import codec
from bus.errors import BadMessage


@pytest.mark.parametrize("arr", [
    np.arange(12.0).reshape(3, 4),
    np.zeros((0, 3), np.uint8),
    np.array(7, np.int32),
    np.array([True, False]),
    np.arange(6, dtype=">i2").reshape(2, 3),
    (np.arange(4) + 1j).astype(np.complex64),
    np.arange(24.0).reshape(2, 3, 4)[:, ::2, 1],  # not contiguous
], ids=["float64-2d", "empty", "0d", "bool", "big-endian", "complex", "strided"])
def test_array_round_trip_keeps_dtype_shape_and_values(arr):
    out = codec.unpack(codec.pack({"a": arr}))["a"]
    assert out.dtype == arr.dtype and out.shape == arr.shape
    np.testing.assert_array_equal(out, arr)


def test_decoded_arrays_are_read_only_views():
    out = codec.unpack(codec.pack(np.ones(3)))
    assert not out.flags.writeable


@pytest.mark.parametrize("arr", [np.array([object()]), np.array(["a"]), np.zeros(2, "M8[s]"),
                                 np.zeros(2, [("x", "f4")])], ids=["object", "str", "datetime", "struct"])
def test_non_numeric_arrays_are_refused(arr):
    with pytest.raises(BadMessage, match="not allowed"):
        codec.pack(arr)


def test_object_dtype_in_an_incoming_payload_is_refused():
    body = bytearray(codec.pack_array(np.zeros(1)))
    body[1:4] = b"|O8"  # forge the dtype string
    payload = msgpack.packb(msgpack.ExtType(codec.ARRAY_EXT, bytes(body)))
    with pytest.raises(BadMessage, match="array"):
        codec.unpack(payload)


def test_array_with_wrong_byte_count_is_refused():
    body = codec.pack_array(np.zeros(4))[:-8]
    with pytest.raises(BadMessage, match="needs 32 bytes, got 24"):
        codec.unpack_array(body)


@pytest.mark.parametrize("payload", [b"", b"\xc1", b"\x92\x01", b"\x01\x02"], ids=["empty", "reserved-byte",
                                                                             "truncated", "extra-data"])
def test_invalid_msgpack_is_bad_message(payload):
    with pytest.raises(BadMessage, match="not valid msgpack"):
        codec.unpack(payload)


def test_unknown_extension_type_is_refused():
    with pytest.raises(BadMessage, match="extension type 9"):
        codec.unpack(msgpack.packb(msgpack.ExtType(9, b"x")))


def test_numpy_scalars_travel_as_python_scalars():
    assert codec.unpack(codec.pack([np.float32(1.5), np.int64(3), np.bool_(True)])) == [1.5, 3, True]


def test_unencodable_values_name_their_type():
    with pytest.raises(BadMessage, match="set"):
        codec.pack({"x": {1, 2}})
