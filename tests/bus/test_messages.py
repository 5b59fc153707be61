"""Typed messages: every type round-trips; every decode validates and names the bad field."""

import math
from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

import msgpack
import numpy as np
import pytest

import bus.messages as m
from bus.errors import BadMessage
from tests.bus.examples import equal, example


@dataclass(frozen=True, kw_only=True)
class _Inner(m.Message):
    x: float


@dataclass(frozen=True, kw_only=True)
class _Everything(m.Message):
    """A test type using every supported field kind."""

    VERSION: ClassVar[int] = 3
    MAX_BYTES: ClassVar[int] = 4096
    f: float
    nan_ok: Annotated[float, m.AllowNaN()]
    n: Annotated[int, m.Range(0, 10)]
    b: bool
    s: str
    raw: bytes
    mode: Literal["png", "jpeg"]
    maybe: int | None
    xs: list[float]
    pair: tuple[int, str]
    table: dict[str, int]
    arr: Annotated[np.ndarray, m.Array("float64", (None, 3))]
    inner: _Inner
    inners: list[_Inner]
    opt: str = "default"


def _wire(**fields):
    """A raw payload for _Everything built from a valid one with `fields` replaced or removed."""
    data = msgpack.unpackb(m.encode(example(_Everything)), raw=False)
    for key, value in fields.items():
        if value is _DROP:
            data.pop(key)
        else:
            data[key] = value
    return msgpack.packb(data, use_bin_type=True)


_DROP = object()


@pytest.mark.parametrize("cls", sorted(m.REGISTRY.values(), key=lambda c: c.__name__),
                         ids=lambda c: c.__name__)
def test_every_message_type_round_trips(cls):
    msg = example(cls)
    out = m.decode(cls, m.encode(msg))
    assert equal(out, msg)


def test_wire_form_is_a_map_with_version_and_time():
    data = msgpack.unpackb(m.encode(m.Clock(t=1.5, step=750, dt=0.002)))
    assert data == {"v": 1, "t": 1.5, "step": 750, "dt": 0.002}


def test_nested_messages_and_arrays_round_trip():
    msg = example(_Everything)
    out = m.decode(_Everything, m.encode(msg))
    assert isinstance(out.inner, _Inner) and isinstance(out.pair, tuple)
    assert out.arr.shape == (2, 3) and out.inners[1].x == msg.inners[1].x


def test_int_on_the_wire_is_accepted_for_a_float_field():
    out = m.decode(m.Clock, msgpack.packb({"v": 1, "t": 2, "step": 1, "dt": 0.5}))
    assert out.t == 2.0 and type(out.t) is float


def test_fields_with_defaults_may_be_left_out():
    assert m.decode(_Everything, _wire(opt=_DROP)).opt == "default"


@pytest.mark.parametrize("fields, expected", [
    ({"f": float("nan")}, "_Everything.f: expected a finite float, got nan"),
    ({"f": float("inf")}, "_Everything.f: expected a finite float"),
    ({"f": "1.0"}, "_Everything.f: expected a float, got str"),
    ({"f": True}, "_Everything.f: expected a float, got bool"),
    ({"n": 11}, "_Everything.n: 11 is outside"),
    ({"n": 1.0}, "_Everything.n: expected an int, got float"),
    ({"b": 1}, "_Everything.b: expected a bool"),
    ({"s": b"x"}, "_Everything.s: expected a str"),
    ({"raw": "x"}, "_Everything.raw: expected bytes"),
    ({"mode": "gif"}, "_Everything.mode: expected one of 'png', 'jpeg'"),
    ({"maybe": "x"}, "_Everything.maybe: expected an int"),
    ({"xs": [1.0, "a"]}, r"_Everything.xs\[1\]: expected a float"),
    ({"pair": [1]}, "_Everything.pair: expected a list of 2 items"),
    ({"table": {"a": "b"}}, r"_Everything.table\['a'\]: expected an int"),
    ({"arr": [1, 2, 3]}, "_Everything.arr: expected a numpy array, got list"),
    ({"inner": {"v": 1, "t": 0.0, "x": "no"}}, "_Everything.inner: _Inner.x: expected a float"),
    ({"inner": {"v": 1, "t": 0.0}}, "_Everything.inner: missing field.*x"),
    ({"inners": [{"v": 1, "t": 0.0, "x": math.nan}]}, r"_Everything.inners\[0\]: _Inner.x: expected a finite"),
    ({"v": 2}, "schema version 2 is not 3"),
    ({"v": _DROP}, "schema version None is not 3"),
    ({"s": _DROP}, "missing field.* s "),
    ({"t": _DROP}, "missing field.* t "),
    ({"extra": 1}, "unknown field.* extra"),
], ids=lambda v: v if isinstance(v, str) and len(v) < 30 else None)
def test_bad_fields_are_named(fields, expected):
    with pytest.raises(BadMessage, match=expected):
        m.decode(_Everything, _wire(**fields))


def test_nan_is_accepted_where_the_field_allows_it():
    assert math.isnan(m.decode(_Everything, _wire(nan_ok=float("nan"))).nan_ok)


@pytest.mark.parametrize("arr, expected", [
    (np.zeros((2, 4)), r"expected shape \(\*, 3\), got \(2, 4\)"),
    (np.zeros((2, 3), np.float32), "expected dtype float64, got float32"),
    (np.full((1, 3), np.nan), "NaN or infinite"),
], ids=["shape", "dtype", "nan"])
def test_array_constraints(arr, expected):
    with pytest.raises(BadMessage, match=expected):
        m.decode(_Everything, _wire(arr=msgpack.ExtType(1, __import__("bus.codec").codec.pack_array(arr))))


def test_payload_over_the_cap_is_refused_before_parsing():
    with pytest.raises(BadMessage, match="exceeds the cap of 4096 B"):
        m.decode(_Everything, b"\x00" * 5000)


def test_encode_refuses_a_message_over_its_cap():
    big = example(_Everything).__class__(**{**example(_Everything).__dict__, "raw": b"x" * 5000})
    with pytest.raises(BadMessage, match="exceeds the cap"):
        m.encode(big)


def test_construction_validates_too():
    with pytest.raises(BadMessage, match="Frame.encoding"):
        m.Frame(t=0.0, camera="left", index=0, encoding="bmp", data=b"", width=1, height=1)


def test_a_raw_frame_round_trips_and_one_of_the_wrong_length_is_refused_naming_both():
    rgb = np.random.default_rng(2).integers(0, 256, (3, 5, 3), dtype=np.uint8)
    frame = m.Frame(t=0.0, camera="left", index=7, encoding="rgb8", data=rgb.tobytes(), width=5, height=3)
    back = m.decode(m.Frame, m.encode(frame))
    assert back == frame and np.array_equal(np.frombuffer(back.data, np.uint8).reshape(3, 5, 3), rgb)
    for data, w, h in [(rgb.tobytes()[:-1], 5, 3), (rgb.tobytes() + b"\0", 5, 3), (rgb.tobytes(), 3, 5 + 1),
                       (b"", 5, 3), (rgb[..., :2].tobytes(), 5, 3)]:  # short, long, other dims, empty, 2 channels
        with pytest.raises(BadMessage, match=f"rgb8 frame of {w} x {h} pixels has {w * h * 3} bytes .*got {len(data)}"):
            m.Frame(t=0.0, camera="left", index=7, encoding="rgb8", data=data, width=w, height=h)
        payload = msgpack.packb({"v": 1, "t": 0.0, "camera": "left", "index": 7, "encoding": "rgb8", "data": data,
                                 "width": w, "height": h}, use_bin_type=True)
        with pytest.raises(BadMessage, match="Frame.data: an rgb8 frame"):
            m.decode(m.Frame, payload)


def test_not_a_map_is_refused():
    with pytest.raises(BadMessage, match="expected a map, got list"):
        m.decode(m.Clock, msgpack.packb([1, 2]))


def test_random_bytes_are_bad_messages_never_other_errors():
    rng = np.random.default_rng(0)
    for _ in range(300):
        payload = rng.bytes(int(rng.integers(0, 64)))
        try:
            m.decode(m.Frame, payload)
        except BadMessage:
            pass


def test_an_array_where_a_literal_is_expected_is_a_bad_message_not_a_crash():
    """An array's == is elementwise: the Literal check must compare types first (was a ValueError that
    escaped the subscriber's bad-input handling)."""
    payload = msgpack.packb({"v": 1, "t": 0.0, "camera": "left", "index": 0, "encoding": [1, 2],
                             "data": b"", "width": 1, "height": 1}, use_bin_type=True)
    with pytest.raises(BadMessage, match="Frame.encoding: expected one of 'png', 'jpeg', 'rgb8'"):
        m.decode(m.Frame, payload)
    array_payload = m.codec.pack({"v": 1, "t": 0.0, "camera": "left", "index": 0, "encoding": np.zeros(3),
                                  "data": b"", "width": 1, "height": 1})
    with pytest.raises(BadMessage, match="Frame.encoding: expected one of 'png', 'jpeg', 'rgb8'"):
        m.decode(m.Frame, array_payload)
