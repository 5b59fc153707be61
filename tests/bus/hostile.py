"""Hypothesis strategies for hostile payloads of a message type (tests/bus/test_hostile.py in process,
tests/hardening/test_fuzz.py against the real services).

A payload is one of: random bytes; a valid message's bytes cut short; a valid message's map with one
entry ("v", "t" or a field) replaced by a hostile value, an entry left out or an unknown one added.
Hostile values: numpy arrays (any allowed dtype, NaN-filled floats) where scalars go, maps and lists
nested up to 1200 deep (beyond msgpack's own stack limit of 1024), strings and bytes up to 1 MiB,
NaN / +-inf, integers at the edges of 64 bits, wrong types of every kind, wrong versions.
"""

from __future__ import annotations

import dataclasses
import math

import msgpack
import numpy as np
from hypothesis import strategies as st

from bus import codec, messages
from bus.messages import Message, _to_map, encode
from tests.bus.examples import example


def fuzz_examples(default: int) -> int:
    """Hypothesis examples per case: MF_FUZZ_EXAMPLES for longer runs, else `default` (CI's budget)."""
    import os

    return int(os.environ.get("MF_FUZZ_EXAMPLES", default))

_DEEP = "\x00deep-placeholder\x00"  # replaced by raw nested msgpack (msgpack's packer stops at 511 levels)
_DTYPES = ["<f8", "<f4", "<f2", "<i8", "<i4", "|u1", "|b1", "<c16", ">f8"]

scalars = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-2**63, max_value=2**64 - 1),
    st.sampled_from([math.nan, math.inf, -math.inf, -0.0, 1e308, -1e-308]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20), st.binary(max_size=20),
    st.sampled_from(["a/b", "*", "**", "left\n", "", "$*", "../../etc", "x" * 300]),
)


@st.composite
def arrays(draw) -> np.ndarray:
    dtype = np.dtype(draw(st.sampled_from(_DTYPES)))
    shape = tuple(draw(st.lists(st.integers(0, 4), min_size=0, max_size=3)))
    arr = np.zeros(shape, dtype)
    if dtype.kind in "fc" and arr.size and draw(st.booleans()):
        arr.flat[draw(st.integers(0, arr.size - 1))] = math.nan
    return arr


big = st.one_of(st.integers(0, 1 << 20).map(lambda n: "x" * n), st.integers(0, 1 << 20).map(lambda n: b"\0" * n),
                st.integers(0, 20_000).map(lambda n: [0] * n), st.integers(0, 2_000).map(lambda n: {str(i): i for i in range(n)}))
deep = st.just(_DEEP)
# values that escaped decoding as ValueError / RecursionError before issue 10 (an array's truth value, the
# repr of a deep value in an error text), and the well-typed values that broke receivers
KNOWN = [np.zeros(2), np.array([1, 1]), _DEEP, "a/b", "x" * 5000, math.nan, [math.nan] * 3, {"v": np.zeros(2)}]
hostile = st.recursive(st.one_of(scalars, arrays(), big, deep),
                       lambda inner: st.one_of(st.lists(inner, max_size=4),
                                               st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                       max_leaves=6)


def _deep_bytes(depth: int, as_map: bool) -> bytes:
    if as_map:  # {"a": {"a": ... 0}}
        return b"\x81\xa1a" * depth + b"\x00"
    return b"\x91" * depth + b"\x00"


def pack_with_deep(obj, depth: int, as_map: bool) -> bytes:
    """msgpack of `obj` with every _DEEP placeholder replaced by a value nested `depth` levels."""
    payload = codec.pack(obj, default=messages._default)
    return payload.replace(msgpack.packb(_DEEP), _deep_bytes(depth, as_map))


def known_payloads(cls: type[Message]) -> list[bytes]:
    """Every KNOWN value in every entry ("v", "t" and each field) of a valid `cls`, the deep ones 1000
    levels deep: the adversarial cases sent exhaustively before hypothesis explores."""
    names = ["v", "t"] + [f.name for f in dataclasses.fields(cls) if f.name != "t"]
    out = []
    for name in names:
        for value in KNOWN:
            data = _to_map(example(cls))
            data[name] = value
            out.append(pack_with_deep(data, 1000, False))
    return out


@st.composite
def payloads(draw, cls: type[Message]) -> bytes:
    """One hostile payload for `cls`."""
    valid = example(cls)
    how = draw(st.sampled_from(["random", "truncated", "replace", "replace", "replace", "drop", "extra",
                                "version", "not-a-map", "known", "known"]))
    if how == "random":
        return draw(st.binary(max_size=256))
    if how == "truncated":
        raw = encode(valid)
        return raw[:draw(st.integers(0, max(0, len(raw) - 1)))]
    data = _to_map(valid)
    names = ["v", "t"] + [f.name for f in dataclasses.fields(cls) if f.name != "t"]
    if how == "replace":
        data[draw(st.sampled_from(names))] = draw(hostile)
    elif how == "drop":
        data.pop(draw(st.sampled_from(names)))
    elif how == "extra":
        data[draw(st.sampled_from(["extra", "", "v2", "x" * 100]))] = draw(hostile)
    elif how == "known":  # the payloads that used to kill services (issue 10), on any entry
        data[draw(st.sampled_from(names))] = draw(st.sampled_from(KNOWN))
    elif how == "version":
        data["v"] = draw(st.one_of(scalars, arrays(), st.just([1, 1]), st.just({"v": 1})))
    else:
        data = draw(st.one_of(scalars, arrays(), st.lists(scalars, max_size=3)))
    depth = draw(st.sampled_from([40, 600, 1000, 1023, 1200]))
    try:
        return pack_with_deep(data, depth, draw(st.booleans()))
    except Exception:  # noqa: BLE001 - a value msgpack cannot pack (e.g. an int beyond 64 bits): random bytes
        return draw(st.binary(min_size=1, max_size=64))
