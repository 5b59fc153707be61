"""The compiled field checker (bus.fastcheck) behaves exactly like calling every field's checker in turn:
same accepted values, same conversions, same error for the same bad value."""

import math
from typing import Annotated, Any, Literal

import numpy as np
import pytest

import bus.messages as m
from bus.errors import BadMessage
from bus.fastcheck import accept_test, compile_fields
from bus.validate import AllowNaN, Range, compile_check

# values a field may meet on the wire or from a constructor, good and bad for every kind of field
_PROBES = [0, 1, -1, 7, 2**70, 0.0, -0.5, 0.5, 3.0, 1e300, math.nan, math.inf, -math.inf, True, False,
           np.int64(3), np.float32(0.25), np.bool_(True), None, "", "png", "high", "PG", "x" * 50, b"",
           b"ab", bytearray(b"ab"), [], [1.0, 2.0], (1, "a"), {}, {"a": 1}, np.zeros(3)]

_ANNOTATIONS = [float, int, bool, str, bytes, Any, Annotated[float, AllowNaN()], Annotated[int, Range(0, 10)],
                Annotated[float, Range(0.0, 1.0)], Annotated[float, AllowNaN(), Range(0.0, None)],
                Annotated[int, Range(None, 5)], Literal["png", "jpeg"], Literal[1, 2], Literal["PG", "FG"] | None,
                float | None, Annotated[int, Range(1, None)] | None, list[float], int | str]


def _by_checker(check, value):
    try:
        return "ok", check(value, "T.f")
    except BadMessage as exc:
        return "bad", str(exc)


@pytest.mark.parametrize("annotation", _ANNOTATIONS, ids=str)
def test_compiled_check_matches_the_checker_for_every_probe(annotation):
    check = compile_check(annotation, m._from_map, m._is_message)
    fields = compile_fields([("f", "T.f", annotation, check)])
    for value in _PROBES:
        expected = _by_checker(check, value)
        data = {"f": value}
        try:
            fields(data)
            got = ("ok", data["f"])
        except BadMessage as exc:
            got = ("bad", str(exc))
        assert got[0] == expected[0], (annotation, value)
        if got[0] == "bad":
            assert got[1] == expected[1]
        elif isinstance(value, float) and math.isnan(value):
            assert math.isnan(got[1])
        elif isinstance(value, np.ndarray):
            assert got[1] is value
        else:
            assert got[1] == expected[1] and type(got[1]) is type(expected[1]), (annotation, value)


def test_inline_tests_exist_for_plain_scalars_and_not_for_containers():
    consts: dict = {}
    assert accept_test(Annotated[int, Range(0, 10)], consts, "_a") == "type(v) is int and _alo0 <= v and v <= _ahi0"
    assert "_isfinite" in accept_test(float, consts, "_b")
    assert "_isfinite" not in accept_test(Annotated[float, AllowNaN()], consts, "_c")
    assert accept_test(Any, consts, "_d") is None  # Any is checked for its depth
    assert accept_test(list[float], consts, "_e") is None
    assert accept_test(Literal[1, 2], consts, "_f") is None


def test_message_construction_and_decode_still_convert_and_reject():
    assert type(m.Ping(t=1, seq=0, sent_ns=0).t) is float  # int -> float through the checker
    with pytest.raises(BadMessage, match=r"Ping.seq: -1 is outside \[0, None\]"):
        m.Ping(t=0.0, seq=-1, sent_ns=0)
    with pytest.raises(BadMessage, match="Ping.t: expected a finite float, got nan"):
        m.Ping(t=math.nan, seq=0, sent_ns=0)
    with pytest.raises(BadMessage, match="Ping.sent_ns: expected an int, got bool True"):
        m.Ping(t=0.0, seq=0, sent_ns=True)


def test_a_field_name_that_is_not_an_identifier_is_refused():
    with pytest.raises(TypeError, match="not an identifier"):
        compile_fields([("a-b", "T.a-b", int, compile_check(int, m._from_map, m._is_message))])


def _outcome(fn, payload):
    try:
        return "ok", fn(payload)
    except BadMessage as exc:
        return "bad", str(exc)


def _variants(msg: m.Message) -> list[bytes]:
    """The encoded message and what a peer may send instead: each field missing, of another type or out
    of range, an unknown field, another version, not a map, truncated, not msgpack, over the size cap;
    and what msgspec (the fast path of plain types) reads otherwise than msgpack-python: map keys that
    are not str (top level and nested), the timestamp extension, trailing bytes, a length claimed beyond
    the payload."""
    import msgpack

    from bus import codec

    base = {"v": msg.VERSION, **msg.__dict__}
    out = [m.encode(msg), codec.pack([1, 2]), codec.pack(None), m.encode(msg)[:-1], b"\xc1", b"",
           b"\x00" * (msg.MAX_BYTES + 1), m.encode(msg) + b"\xc0", m.encode(msg)[:1] + b"\xdd\xff\xff\xff\xff"]
    maps = [{**base, "v": msg.VERSION + 1}, {**base, "v": "1"}, {**base, "extra": 1}, {k: v for k, v in base.items() if k != "v"},
            {**{k: v for k, v in base.items() if k != "v"}, 1: msg.VERSION}]
    for name in msg.__dict__:
        maps.append({k: v for k, v in base.items() if k != name})
        for probe in (None, -1, 2**70, math.nan, "x" * 70, b"ab", [1.0], {"a": 1}, 1, 0.5, True,
                      msgpack.Timestamp(1, 0), {1: [1.0]}, {None: "a"}):
            maps.append({**base, name: probe})
    for data in maps:
        try:
            out.append(codec.pack(data, default=m._default))
        except BadMessage:
            pass
    return out


def test_compiled_decoder_matches_the_general_decode_for_every_type():
    """decode (the compiled decoder) and the general path agree on every message type, for the encoded
    message and for each way a peer can get it wrong: the same message or the same error text."""
    from tests.bus.examples import example

    checked = 0
    for cls in sorted(set(m.REGISTRY.values()), key=lambda c: c.__name__):
        try:
            msg = example(cls)
        except Exception:  # noqa: BLE001 - a type the example builder cannot make (test-local types)
            continue
        fast = m.decoder(cls)
        for payload in _variants(msg):
            got, want = _outcome(fast, payload), _outcome(lambda p, cls=cls: m._decode_slow(cls, p), payload)
            assert got[0] == want[0], (cls.__name__, payload[:80])
            if got[0] == "bad":
                assert got[1] == want[1]
            else:
                assert type(got[1]) is cls and m.encode(got[1]) == m.encode(want[1])  # NaN and arrays too
            checked += 1
        assert m.encode(fast(m.encode(msg))) == m.encode(msg)
    assert checked > 1000


def test_the_compiled_decoder_builds_from_the_map_it_was_sent():
    """The fast path: a message of every field converts like the constructor (an int for a float field
    becomes a float) and is equal and hashable like one built by hand."""
    from bus import codec

    ping = m.Ping(t=1.0, seq=4, sent_ns=7, pad=b"x")
    assert m.decode(m.Ping, codec.pack({"v": 1, "t": 2, "seq": 4, "sent_ns": 7, "pad": b"x"})).t == 2.0
    assert type(m.decode(m.Ping, codec.pack({"v": 1, "t": 2, "seq": 4, "sent_ns": 7, "pad": b"x"})).t) is float
    got = m.decoder(m.Ping)(m.encode(ping))
    assert got == ping and hash(got) == hash(ping) and vars(got) == vars(ping)
    with pytest.raises(BadMessage, match="Ping.seq"):
        m.decode(m.Ping, codec.pack({"v": 1, "t": 2.0, "seq": -1, "sent_ns": 7, "pad": b"x"}))
