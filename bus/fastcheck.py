"""One straight-line field checker per message type, compiled once from its annotations (bus.messages).

The checkers of bus.validate are the single source of truth: each field's value is passed to its checker,
which converts it or raises BadMessage naming the field. Calling one checker per field costs a Python call
each (about 0.15 us, more with cold caches between messages), which for small messages is most of the
validation time. So where a plain test proves that the checker would return the value unchanged, that
test is written inline and the call is skipped:

    float            type(v) is float and isfinite(v)   (isfinite dropped with AllowNaN)
    int              type(v) is int
    Range(lo, hi)    ... and lo <= v and v <= hi        (added to the float or int test)
    bool, str, bytes type(v) is T                       (without KeyChunk / MaxLen markers)
    Literal[str...]  type(v) is str and v in {choices}
    X | None         v is None or (test of X)

Every other annotation (arrays, lists, maps, nested messages, unions, Any: its depth is checked) always goes through its checker; so
does every value that fails its inline test (the checker then converts it or names what is wrong). The
inline tests only ever accept, never reject: behaviour is exactly that of calling every checker.

`compile_decoder` goes one step further for a top-level message (bus.messages.decode, and every typed
subscription through bus.messages.decoder): unpacking, the version, the exact field set, the same inline
tests and the construction in one generated function; anything it does not accept whole is decoded again
by the general path, which gives the result or the error. Measured with callgrind (93-byte Ping): decode
18.6k -> 15.8k instructions, 14.4k with unpackb called with the codec's options written out (no partial), of
which msgpack's unpackb is 6.8k and building the frozen instance about 3.5k. A type whose fields are
`plain_wire` unpacks with msgspec instead (bus.codec.unpack_fast, issue 15): unpack 6.5k -> 3.0k, and
the unpacked map becomes the instance's __dict__ (no second dict): decode 14.0k -> 9.8k in all. The
general path, and with it every error text, stays msgpack-python's.
"""

from __future__ import annotations

import functools
import math
import types
import typing
from collections.abc import Callable
from typing import Annotated, Any, Literal, Union

from bus.validate import AllowNaN, Check, KeyChunk, MaxLen, Range

FieldsCheck = Callable[[dict], None]  # checks (and converts in place) every field of a message's map


def accept_test(annotation: Any, consts: dict[str, Any], tag: str) -> str | None:
    """A Python expression over `v`, true only for values the field's checker returns unchanged;
    "True" when there is nothing to check; None when there is no such test (always call the checker).
    Constants the expression needs are added to `consts` under names starting with `tag`."""
    markers: tuple = ()
    if typing.get_origin(annotation) is Annotated:
        annotation, *extra = typing.get_args(annotation)
        markers = tuple(extra)
    if annotation in (bool, str, bytes):
        if any(isinstance(m, (KeyChunk, MaxLen)) for m in markers):
            return None
        consts[f"{tag}T"] = annotation
        return f"type(v) is {tag}T"
    if annotation is float or annotation is int:
        parts = ["type(v) is float" if annotation is float else "type(v) is int"]
        if annotation is float and not any(isinstance(m, AllowNaN) for m in markers):
            parts.append("_isfinite(v)")
        for i, bound in enumerate(m for m in markers if isinstance(m, Range)):
            if bound.lo is not None:
                consts[f"{tag}lo{i}"] = bound.lo
                parts.append(f"{tag}lo{i} <= v")
            if bound.hi is not None:
                consts[f"{tag}hi{i}"] = bound.hi
                parts.append(f"v <= {tag}hi{i}")
        return " and ".join(parts)
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is Literal and args and all(type(a) is str for a in args):
        consts[f"{tag}L"] = frozenset(args)
        return f"(type(v) is str and v in {tag}L)"
    if origin in (Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        inner = accept_test(rest[0], consts, f"{tag}o") if len(rest) == 1 else None
        return None if inner is None else f"(v is None or ({inner}))"
    return None


def compile_fields(fields: list[tuple[str, str, Any, Check]]) -> FieldsCheck:
    """One function checking a map's fields in order: (name, path for errors, annotation, checker) each."""
    consts: dict[str, Any] = {"_isfinite": math.isfinite}
    lines = ["def check_fields(data):"]
    for i, (name, path, annotation, check) in enumerate(fields):
        if not name.isidentifier():
            raise TypeError(f"field name {name!r} is not an identifier")
        consts[f"_k{i}"], consts[f"_p{i}"] = check, path
        test = accept_test(annotation, consts, f"_c{i}")
        if test == "True":
            continue
        lines.append(f"    v = data[{name!r}]")
        body = [f"w = _k{i}(v, _p{i})", "if w is not v:", f"    data[{name!r}] = w"]
        if test is None:
            lines += [f"    {line}" for line in body]
        else:
            lines.append(f"    if not ({test}):")
            lines += [f"        {line}" for line in body]
    lines.append("    return None")
    namespace = dict(consts)
    exec(compile("\n".join(lines), "<bus.fastcheck>", "exec"), namespace)  # noqa: S102 (our own source)
    return namespace["check_fields"]



PayloadDecoder = Callable[[Any], Any]  # wire bytes -> the message (or the slow path's BadMessage)


def plain_wire(annotation: Any, is_message: Callable[[Any], bool]) -> bool:
    """Whether a field of this annotation holds plain data only, in every value its checker returns: no
    `Any` (which holds whatever it was given) and no nested message (a dataclass), at any depth. Such
    fields are what msgspec encodes to msgpack-python's very bytes and what its decoding may feed a
    compiled decoder (bus.codec's docstring)."""
    if annotation is Any or is_message(annotation):
        return False
    if typing.get_origin(annotation) is Annotated:
        return plain_wire(typing.get_args(annotation)[0], is_message)
    if typing.get_origin(annotation) is Literal:
        return True
    return all(plain_wire(arg, is_message) for arg in typing.get_args(annotation) if arg is not Ellipsis)


def compile_decoder(cls: type, fields: list[tuple[str, str, Any, Check]], validates: bool,
                    unpack: Callable[[Any], Any], slow: Callable[[Any], Any]) -> PayloadDecoder:
    """One function decoding a top-level `cls` message from its wire bytes, compiled from its fields.

    Its fast path is what every encoder sends: at most cls.MAX_BYTES, a map of exactly "v" and every
    field, the version cls.VERSION and each value passing its inline test (or its checker, in field order,
    as compile_fields does); the unpacked map, less "v" and with the checkers' conversions, is then the
    message's __dict__ (in the order sent, as the general path's). Anything else (a field
    missing or unknown, a default to fill in, another version, not a map, not msgpack, a checker that
    raises) is decoded again by `slow(payload)` (bus.messages' general decode), which accepts or raises
    the BadMessage naming what was wrong: results and error texts are exactly the slow path's, and bad
    input costs a second decode. The fast path only skips the calls, the set operations and the map's
    mutation between them. `unpack(payload)` is msgpack.unpackb with the codec's options
    (bus.codec.unpack_raw), or for a type of `plain_wire` fields msgspec's (bus.codec.unpack_fast, whose
    arrays are views on the payload: only a `bytes` payload takes the fast path); `validates`: the type's
    validate() runs after the fields."""
    name = cls.__name__
    consts: dict[str, Any] = {"_isfinite": math.isfinite, "_cls": cls, "_slow": slow, "_unpack": unpack,
                              "_version": cls.VERSION, "_max": cls.MAX_BYTES, "_new": object.__new__,
                              "_dict": dict, "_bytes": bytes, "_setattr": object.__setattr__}
    call = "_unpack(payload)"
    if isinstance(unpack, functools.partial) and not unpack.args and all(k.isidentifier() for k in unpack.keywords):
        # the partial's function called with its keywords written out: a partial with keywords merges
        # them into a fresh dict per call (measured 8.4k -> 6.8k instructions for a 93-byte Ping)
        consts["_unpack"] = unpack.func
        for i, value in enumerate(unpack.keywords.values()):
            consts[f"_uo{i}"] = value
        call = "_unpack(payload, " + ", ".join(f"{name}=_uo{i}" for i, name in enumerate(unpack.keywords)) + ")"
    lines = ["def decode_payload(payload):",
             "    if type(payload) is not _bytes or len(payload) > _max:",
             "        return _slow(payload)",
             "    try:",
             f"        data = {call}",
             f"        if type(data) is not _dict or len(data) != {len(fields) + 1}:",
             "            return _slow(payload)",
             "        _ver = data['v']",
             "        if type(_ver) is not int or _ver != _version:",  # type first: an array's != is elementwise
             "            return _slow(payload)"]
    for i, (field, path, annotation, check) in enumerate(fields):
        if not field.isidentifier():
            raise TypeError(f"field name {field!r} is not an identifier")
        consts[f"_k{i}"], consts[f"_p{i}"] = check, path
        test = accept_test(annotation, consts, f"_c{i}")
        if test == "True":
            lines.append(f"        data[{field!r}]")  # present (with the length: exactly "v" and the fields)
        elif test is None:
            lines.append(f"        data[{field!r}] = _k{i}(data[{field!r}], _p{i})")
        else:
            lines += [f"        v = data[{field!r}]", f"        if not ({test}):", f"            data[{field!r}] = _k{i}(v, _p{i})"]
    # the unpacked map, less "v", is the instance's __dict__ (as the general path's, in the order sent)
    lines += ["        del data['v']", "        msg = _new(_cls)", "        _setattr(msg, '__dict__', data)"]
    if validates:
        lines.append("        msg.validate()")
    lines += ["        return msg",
              "    except Exception:  # the general decode says what was wrong (BadMessage), or accepts",
              "        return _slow(payload)"]
    namespace = dict(consts)
    exec(compile("\n".join(lines), f"<bus.fastcheck decoder {name}>", "exec"), namespace)  # noqa: S102
    return namespace["decode_payload"]
