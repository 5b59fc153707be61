"""What a message type looks like from outside Python: its fields with units, a JSON Schema, and JSON forms.

    fields(Frame)          -> (Field(name, type, unit, required, default), ...)   for `mirrorfield msg show`
    json_schema(Frame)     -> a JSON Schema (2020-12) dict: the schema MCAP recordings store per type
    from_json(Stage, obj)  -> a validated Stage from JSON data (`topic pub`, `call`); BadMessage names the field
    to_json(msg)           -> JSON data of a message (`topic echo --json`, `call --json`)

JSON forms: numpy arrays are nested lists (their dtype and shape come from the field's Array marker);
bytes are base64 text; nested messages are objects; the schema version "v" may be left out (it is the
type's own). Units live in UNITS (one table, next to nothing else: the messages module stays about
validation); `t` is simulation time in seconds for every type. A test checks every entry names a field.
"""

from __future__ import annotations

import base64
import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union

import numpy as np

from bus.errors import BadMessage
from bus.messages import Message
from bus.validate import AllowNaN, Array, KeyChunk, MaxLen, Range

# type name -> field -> unit. "1" marks a dimensionless fraction or confidence in [0, 1].
UNITS: dict[str, dict[str, str]] = {
    "Ping": {"sent_ns": "ns"},
    "Clock": {"dt": "s"},
    "PlayDemo": {"lead_in": "s"},
    "DemoDone": {"duration": "s"},
    "Trajectory": {"times": "s", "q": "rad", "t_close": "s", "t_open": "s", "close_s": "s", "open_s": "s"},
    "Progress": {"progress": "1"},
    "RobotState": {"q": "rad (A1..A6, hand)", "qd": "rad/s", "object_position": "m"},
    "Outcome": {"object_position": "m", "duration": "s", "max_tracking_error": "rad"},
    "Frame": {"width": "px", "height": "px"},
    "CameraInfo": {"width": "px", "height": "px", "K": "px", "pose": "m (world from camera)"},
    "Evidence": {"grip_confidence": "1", "transport_confidence": "1", "goal_confidence": "1",
                 "color_confidence": "1", "hand": "m", "object": "m"},
    "Scene": {"bridge_position": "m", "bar_height": "m", "bar_top": "m", "targets": "m (x, y, height)",
              "object_position": "m"},
    "Decision": {"t_goal": "s", "t_grip": "s", "t_transport": "s", "t_chain": "s"},
    "FieldSnapshot": {"u": "activation", "pfc_heights": "m"},
    "PlanRequest": {"start": "rad"},
    "PlanTelemetry": {"plan_ms": "ms", "path": "rad"},
    "Reinforcement": {"r": "1"},
    "CalibrateStereo": {"square": "m", "reference_corners": "m", "approx_left_position": "m"},
    "StereoCalibrated": {"rms_px": "px"},
}


@dataclass(frozen=True)
class Field:
    name: str
    type: str  # readable annotation, e.g. "float64 array (*, 6)", "'PG' | 'FG' | None"
    unit: str
    required: bool
    default: Any = None


def unit(cls: type[Message], name: str) -> str:
    return "s (sim time)" if name == "t" else UNITS.get(cls.__name__, {}).get(name, "")


def fields(cls: type[Message]) -> tuple[Field, ...]:
    """Each field of `cls` with its type, unit and default (required fields have none)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    out = []
    for f in dataclasses.fields(cls):
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        default = None if required else (f.default if f.default_factory is dataclasses.MISSING else f.default_factory())
        out.append(Field(f.name, type_text(hints[f.name]), unit(cls, f.name), required,
                         to_json(default) if not required else None))
    return tuple(out)


# ------------------------------------------------------------------------------------------ annotations

def _split(annotation: Any) -> tuple[Any, tuple, Any, tuple]:
    """(bare annotation, markers, origin, args)."""
    markers: tuple = ()
    if typing.get_origin(annotation) is Annotated:
        annotation, *extra = typing.get_args(annotation)
        markers = tuple(extra)
    return annotation, markers, typing.get_origin(annotation), typing.get_args(annotation)


def _is_message(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, Message)


def type_text(annotation: Any) -> str:
    """A short readable form of a field annotation."""
    bare, markers, origin, args = _split(annotation)
    rng = next((m for m in markers if isinstance(m, Range)), None)
    bounds = f" in [{'-inf' if rng.lo is None else rng.lo}, {'inf' if rng.hi is None else rng.hi}]" if rng else ""
    if bare is np.ndarray:
        spec = next((m for m in markers if isinstance(m, Array)), Array())
        shape = "" if spec.shape is None else " (" + ", ".join("*" if s is None else str(s) for s in spec.shape) + ")"
        return f"{spec.dtype or 'numeric'} array{shape}"
    if bare in (float, int, bool, str, bytes):
        nan = " (NaN allowed)" if any(isinstance(m, AllowNaN) for m in markers) else ""
        return bare.__name__ + bounds + nan + _limit_text(markers)
    if bare is Any:
        return "any"
    if origin is Literal:
        return " | ".join(repr(a) for a in args)
    if origin in (Union, types.UnionType):
        return " | ".join("None" if a is type(None) else type_text(a) for a in args)
    if origin is list:
        return f"list[{type_text(args[0])}]" + _limit_text(markers)
    if origin is tuple:
        return f"tuple[{type_text(args[0])}, ...]" if len(args) == 2 and args[1] is Ellipsis else \
            "tuple[" + ", ".join(type_text(a) for a in args) + "]"
    if origin is dict:
        return f"dict[{type_text(args[0])}, {type_text(args[1])}]" + _limit_text(markers)
    if _is_message(bare):
        return bare.__name__
    return str(bare)


def _limit_text(markers: tuple) -> str:
    limit = next((m for m in markers if isinstance(m, MaxLen)), None)
    chunk = next((m for m in markers if isinstance(m, KeyChunk)), None)
    return (f" (at most {limit.n})" if limit else "") + (f" (a key chunk, at most {chunk.max_len} chars)"
                                                         if chunk else "")


def _schema_of(annotation: Any, defs: dict[str, Any]) -> dict[str, Any]:
    out = _bare_schema(annotation, defs)
    _, markers, _, _ = _split(annotation)
    for m in markers:
        if isinstance(m, MaxLen):
            word = {"string": "maxLength", "array": "maxItems", "object": "maxProperties"}.get(out.get("type"))
            if word:
                out[word] = m.n
        elif isinstance(m, KeyChunk):
            out.update(maxLength=m.max_len, pattern="^[A-Za-z0-9_.-]+$")
    return out


def _bare_schema(annotation: Any, defs: dict[str, Any]) -> dict[str, Any]:
    bare, markers, origin, args = _split(annotation)
    rng = next((m for m in markers if isinstance(m, Range)), None)
    if bare in (float, int):
        out: dict[str, Any] = {"type": "number" if bare is float else "integer"}
        if rng is not None and rng.lo is not None:
            out["minimum"] = rng.lo
        if rng is not None and rng.hi is not None:
            out["maximum"] = rng.hi
        return out
    if bare is bool:
        return {"type": "boolean"}
    if bare is str:
        return {"type": "string"}
    if bare is bytes:
        return {"type": "string", "contentEncoding": "base64"}
    if bare is np.ndarray:
        spec = next((m for m in markers if isinstance(m, Array)), Array())
        item: dict[str, Any] = {"type": "number"}
        for size in reversed(spec.shape or (None,)):
            item = {"type": "array", "items": item, **({} if size is None else {"minItems": size, "maxItems": size})}
        item["description"] = f"numpy array, dtype {spec.dtype or 'numeric'} (msgpack extension type 1 on the wire)"
        return item
    if bare is Any:
        return {}
    if origin is Literal:
        return {"enum": list(args)}
    if origin in (Union, types.UnionType):
        return {"anyOf": [{"type": "null"} if a is type(None) else _schema_of(a, defs) for a in args]}
    if origin is list or (origin is tuple and len(args) == 2 and args[1] is Ellipsis):
        return {"type": "array", "items": _schema_of(args[0], defs)}
    if origin is tuple:
        return {"type": "array", "prefixItems": [_schema_of(a, defs) for a in args], "items": False}
    if origin is dict:
        return {"type": "object", "additionalProperties": _schema_of(args[1], defs)}
    if _is_message(bare):
        if bare.__name__ not in defs:
            defs[bare.__name__] = {}  # placeholder first: a type that nests itself terminates
            defs[bare.__name__] = _object_schema(bare, defs)
        return {"$ref": f"#/$defs/{bare.__name__}"}
    raise TypeError(f"no JSON Schema for {annotation!r}")


def _object_schema(cls: type[Message], defs: dict[str, Any]) -> dict[str, Any]:
    hints = typing.get_type_hints(cls, include_extras=True)
    props: dict[str, Any] = {"v": {"const": cls.VERSION, "description": "schema version"}}
    for f in fields(cls):
        prop = _schema_of(hints[f.name], defs)
        text = f.unit and f"unit: {f.unit}"
        if text:
            prop["description"] = (prop.get("description", "") + "; " + text).lstrip("; ")
        if not f.required:
            prop["default"] = f.default
        props[f.name] = prop
    return {"type": "object", "title": cls.__name__, "description": (cls.__doc__ or "").strip(),
            "properties": props, "required": ["v"] + [f.name for f in fields(cls) if f.required],
            "additionalProperties": False}


def json_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON Schema of `cls`'s wire map (nested message types under $defs)."""
    defs: dict[str, Any] = {}
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": f"mirrorfield:{cls.__name__}",
              **_object_schema(cls, defs), "x-version": cls.VERSION}
    if defs:
        schema["$defs"] = defs
    return schema


# ------------------------------------------------------------------------------------------ JSON forms

def _from_json(annotation: Any, value: Any, path: str) -> Any:
    """Turn JSON data into what the field's validator accepts (arrays, bytes, nested messages)."""
    bare, markers, origin, args = _split(annotation)
    if value is None:
        return None
    if bare is np.ndarray:
        spec = next((m for m in markers if isinstance(m, Array)), Array())
        try:
            return np.asarray(value, dtype=spec.dtype or None)
        except (TypeError, ValueError) as exc:
            raise BadMessage(f"{path}: not an array of {spec.dtype or 'numbers'}: {exc}") from None
    if bare is bytes and isinstance(value, str):
        try:
            return base64.b64decode(value, validate=True)
        except ValueError as exc:
            raise BadMessage(f"{path}: bytes are given as base64 text: {exc}") from None
    if _is_message(bare) and isinstance(value, dict):
        return from_json(bare, value, path)
    if origin in (Union, types.UnionType):
        for option in (a for a in args if a is not type(None)):
            try:
                return _from_json(option, value, path)
            except BadMessage:
                continue
        return value
    if origin in (list, tuple) and isinstance(value, list):
        items = args[:1] * len(value) if (origin is list or (len(args) == 2 and args[1] is Ellipsis)) else args
        return [_from_json(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(items, value))] + value[len(items):]
    if origin is dict and isinstance(value, dict):
        return {k: _from_json(args[1], v, f"{path}[{k!r}]") for k, v in value.items()}
    return value


def from_json(cls: type[Message], data: Any, path: str | None = None) -> Message:
    """A validated `cls` from JSON data; BadMessage naming the field (unknown, missing, wrong type)."""
    path = path or cls.__name__
    if not isinstance(data, dict):
        raise BadMessage(f"{path}: expected a JSON object, got {type(data).__name__}")
    data = dict(data)
    version = data.pop("v", cls.VERSION)
    if version != cls.VERSION:
        raise BadMessage(f"{path}: schema version {version!r} is not {cls.VERSION} ({cls.__name__})")
    hints = typing.get_type_hints(cls, include_extras=True)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise BadMessage(f"{path}: unknown field(s) {', '.join(unknown)} for {cls.__name__} "
                         f"(fields: {', '.join(sorted(known))})")
    missing = sorted(f.name for f in fields(cls) if f.required and f.name not in data)
    if missing:
        raise BadMessage(f"{path}: missing field(s) {', '.join(missing)} of {cls.__name__}")
    kwargs = {k: _from_json(hints[k], v, f"{path}.{k}") for k, v in data.items()}
    return cls(**kwargs)  # the constructor validates every field (BadMessage names it)


def to_json(value: Any) -> Any:
    """JSON data of a message or field value (arrays as lists, bytes as base64, NaN as null)."""
    if isinstance(value, Message):
        return {"v": value.VERSION, **{k: to_json(v) for k, v in value.__dict__.items()}}
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(value)).decode("ascii")
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, np.generic):
        return to_json(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
