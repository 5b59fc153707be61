"""msgspec on the hot path keeps the wire byte for byte (issue 15): bus.codec's fast packer and unpacker
against msgpack-python's at every format boundary, every message type encoded both ways, today's bytes
decoded to equal messages, and the places where msgspec would differ kept off its path."""

import dataclasses
import enum
import math
import typing
from typing import Any

import msgpack
import numpy as np
import pytest

import bus.messages as m
from bus import codec
from bus.errors import BadMessage
from bus.fastcheck import plain_wire
from tests.bus.examples import equal, example


class _Str(str):
    pass


class _Int(int):
    pass


class _Float(float):
    pass


class _Colour(str, enum.Enum):
    RED = "red"


class _Level(enum.IntEnum):
    HIGH = 2


def _boundaries() -> list[Any]:
    """A value on each side of every msgpack format boundary, and the values a message may hold."""
    ints = [0, 1, 127, 128, 255, 256, 65535, 65536, 2**32 - 1, 2**32, 2**63 - 1, 2**63, 2**64 - 1,
            -1, -32, -33, -128, -129, -32768, -32769, -2**31, -2**31 - 1, -2**63 + 1, -2**63]
    floats = [0.0, -0.0, 1.5, -2.25, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf, 0.1]
    texts = ["", "a", "a" * 31, "a" * 32, "a" * 255, "a" * 256, "a" * 65535, "a" * 65536, "é", "漢字", "\x00"]
    blobs = [b"", b"\x00", b"x" * 255, b"x" * 256, b"x" * 65535, b"x" * 65536, bytearray(b"ab"), memoryview(b"cd")]
    lists = [[], [1] * 15, [1] * 16, [1] * 65535, [1] * 65536, (1, "a"), [[[]]], [None, True, False]]
    maps = [{}, {str(i): i for i in range(15)}, {str(i): i for i in range(16)},
            {str(i): i for i in range(65536)}, {"a": {"b": [1, {"c": None}]}}, {b"k": 1}]
    arrays = [np.arange(12.0).reshape(3, 4), np.zeros((0, 3), np.uint8), np.array(7, np.int32),
              np.array([True, False]), np.arange(6, dtype=">i2").reshape(2, 3), (np.arange(4) + 1j).astype(np.complex64),
              np.arange(24.0).reshape(2, 3, 4)[:, ::2, 1], np.zeros(1), np.zeros(2), np.zeros(3, np.uint8),
              np.zeros(16, np.uint8), np.zeros(14, np.uint8), np.zeros(300, np.float32), np.zeros(70000, np.uint8),
              np.array([np.nan, np.inf])]
    scalars = [None, True, False, np.float64(1.5), np.float32(0.25), np.int64(-3), np.uint8(7), np.bool_(True),
               _Str("s"), _Int(5), _Float(2.5), _Colour.RED, _Level.HIGH]
    return ints + floats + texts + blobs + lists + maps + arrays + scalars


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray):  # NaN included: the same dtype, shape and bytes
        return isinstance(b, np.ndarray) and (a.dtype, a.shape, a.tobytes()) == (b.dtype, b.shape, b.tobytes())
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and _same(vars(a), vars(b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    if isinstance(a, (list, tuple)) and not isinstance(a, np.ndarray):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, dict):
        return type(b) is dict and list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    return equal(a, b)


@pytest.mark.parametrize("value", _boundaries(), ids=lambda v: f"{type(v).__name__}:{repr(v)[:24]}")
def test_the_fast_packer_gives_msgpack_pythons_bytes_and_unpack_fast_its_data(value):
    fast = codec.new_fast_packer()
    wire = codec.pack(value)
    assert fast(value) == wire
    assert fast({"v": 1, "x": value, "y": [value, {"z": value}]}) == codec.pack({"v": 1, "x": value, "y": [value, {"z": value}]})
    assert _same(codec.unpack_fast(wire), codec.unpack(wire))


@pytest.mark.parametrize("value", [2**64, -2**63 - 1, object(), 1 + 2j, np.complex128(1j), np.array([object()]),
                                   np.zeros(2, "M8[s]")], ids=repr)
def test_the_fast_packer_refuses_what_msgpack_python_refuses(value):
    with pytest.raises(BadMessage):
        codec.pack(value)
    with pytest.raises((BadMessage, *codec.FAST_PACK_ERRORS)):
        codec.new_fast_packer()(value)


def _edges_for(cls: type[m.Message], msg: m.Message) -> list[m.Message]:
    """`msg` with each field set in turn to each edge value its type accepts (construction decides)."""
    probes = [2**63 - 1, 2**63, 2**64 - 1, -2**63, -1, -33, 0, 0.0, -0.0, math.nan, math.inf, 1e308, 5e-324,
              "", "é" * 40, "x" * 300, b"", b"\x00" * 300, [], [1.5] * 20, [-2**63, 2**64 - 1], {}, None, True]
    out = [msg]
    for field in dataclasses.fields(cls):
        for probe in probes:
            try:
                out.append(dataclasses.replace(msg, **{field.name: probe}))
            except (BadMessage, TypeError, ValueError):
                pass
    return out


def _every_type() -> list[type[m.Message]]:
    out = []
    for cls in sorted(set(m.REGISTRY.values()), key=lambda c: c.__name__):
        try:
            example(cls)
        except Exception:  # noqa: BLE001 - a type the example builder cannot make (test-local types)
            continue
        out.append(cls)
    return out


def test_every_type_encodes_to_msgpack_pythons_bytes_and_decodes_them_to_an_equal_message():
    """For every registered type, its example and each field at its edge values: encode and the bus's
    encoder give the bytes msgpack-python packs from the same map (today's wire), and decoding those bytes
    (compiled decoder and general path) gives a message equal to the one sent."""
    own = m.encoder()
    checked = plain = 0
    for cls in _every_type():
        plain += m._schema(cls).plain
        for msg in _edges_for(cls, example(cls)):
            today = codec.pack({"v": msg.VERSION, **msg.__dict__}, default=m._default)
            if len(today) > cls.MAX_BYTES:  # an edge value beyond a small type's cap: the same refusal
                with pytest.raises(BadMessage, match="exceeds the cap") as a:
                    m.encode(msg)
                with pytest.raises(BadMessage, match="exceeds the cap") as b:
                    own(msg)
                assert str(a.value) == str(b.value)
                continue
            assert m.encode(msg) == today and own(msg) == today, cls.__name__
            for got in (m.decode(cls, today), m._decode_slow(cls, today)):
                assert type(got) is cls and _same(got, msg) and m.encode(got) == today, cls.__name__
            checked += 1
    assert plain >= 20 and checked > 500


def test_types_with_any_or_nested_messages_keep_msgpack_python():
    """What msgspec would encode differently (a nested dataclass without its "v", a set, a datetime) can
    only sit in an `Any` or a nested-message field: those types are not plain and keep msgpack-python."""
    hints = typing.get_type_hints(m.TrialEvent, include_extras=True)
    assert not plain_wire(hints["data"], m._is_message)
    assert not plain_wire(typing.get_type_hints(m.PlanRequest)["scene"], m._is_message)
    assert not plain_wire(typing.get_type_hints(m.Outcome, include_extras=True)["objects"], m._is_message)
    assert plain_wire(typing.get_type_hints(m.Scene, include_extras=True)["targets"], m._is_message)
    assert not m._schema(m.TrialEvent).plain and not m._schema(m.PlanReply).plain and m._schema(m.Ping).plain
    assert m.decoder(m.Ping).__globals__["_unpack"] is codec.unpack_fast  # the fast path is msgspec's
    assert m.decoder(m.TrialEvent).__globals__["_unpack"] is msgpack.unpackb
    event = m.TrialEvent(t=0.0, trial=0, experiment="x", phase="start", data={"s": {1, 2}})
    for enc in (m.encode, m.encoder()):
        with pytest.raises(BadMessage, match="set"):
            enc(event)
    nested = m.TrialEvent(t=0.0, trial=0, experiment="x", phase="start", data={"ping": m.Ping(t=1.0, seq=0, sent_ns=0)})
    assert codec.unpack(m.encode(nested))["data"]["ping"]["v"] == 1  # a nested message keeps its version


def test_arrays_from_the_fast_path_are_read_only_and_never_alias_a_mutable_buffer():
    info = example(m.CameraInfo)
    wire = m.encode(info)
    got = m.decode(m.CameraInfo, wire)
    assert not got.K.flags.writeable and equal(got, info)
    buffer = bytearray(wire)
    from_buffer = m.decode(m.CameraInfo, buffer)  # not bytes: msgpack-python's path, which copies
    buffer[:] = b"\x00" * len(buffer)
    assert equal(from_buffer, info)
    assert equal(m.decode(m.CameraInfo, memoryview(wire)), info)


@pytest.mark.parametrize("payload", [
    msgpack.packb({"v": 1, "t": 1.0, "seq": 0, "sent_ns": 0, 7: b""}, strict_types=False),  # an int key
    b"\x85\xa1v\x01\xa1t\xd6\xff\x00\x00\x00\x01\xa3seq\x00\xa7sent_ns\x00\xa3pad\xc4\x00",  # a timestamp
    b"\x85\xa1v\x01\xa1t\xcb" + b"\x3f\xf0" + b"\x00" * 6 + b"\xa3seq\x00\xa7sent_ns\x00\x91\x01\xc4\x00",  # list key
    b"\xdd\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff", b"\x91" * 5000 + b"\xc0",  # claimed lengths, depth
    m.encode(m.Ping(t=1.0, seq=0, sent_ns=0)) + b"\xc0",  # trailing data
    b"\x85\xa1v\x01\xa1t\xa3\xed\xa0\x80\xa3seq\x00\xa7sent_ns\x00\xa3pad\xc4\x00",  # a surrogate in UTF-8
], ids=["int-key", "timestamp", "list-key", "array32", "map32", "deep", "trailing", "surrogate"])
def test_what_msgspec_reads_differently_gives_msgpack_pythons_error(payload):
    with pytest.raises(BadMessage) as slow:
        m._decode_slow(m.Ping, payload)
    with pytest.raises(BadMessage) as fast:
        m.decode(m.Ping, payload)
    assert str(fast.value) == str(slow.value)
