"""A valid example instance of any message type, built from its annotations (so new types are covered)."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Annotated, Any, Literal, Union

import numpy as np

from bus.messages import Message
from bus.validate import Array, Range


def example_value(annotation: Any, depth: int = 0) -> Any:
    markers: tuple = ()
    if typing.get_origin(annotation) is Annotated:
        annotation, *rest = typing.get_args(annotation)
        markers = tuple(rest)
    bounds = next((m for m in markers if isinstance(m, Range)), Range())
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is float:
        return float(bounds.lo) + 0.25 if bounds.lo is not None else 0.25
    if annotation is int:
        return int(bounds.lo) + 1 if bounds.lo is not None else 3
    if annotation is bool:
        return True
    if annotation is str:
        return "left"
    if annotation is bytes:
        return b"\x89PNG\x00\x01"
    if annotation is np.ndarray:
        spec = next((m for m in markers if isinstance(m, Array)), Array())
        shape = tuple(2 if s is None else s for s in (spec.shape or (2, 3)))
        return (np.arange(int(np.prod(shape))).reshape(shape) * 0.5).astype(spec.dtype or "float32")
    if annotation is Any:
        return {"any": [1, 2]}
    if origin is Literal:
        return args[-1]
    if origin in (Union, types.UnionType):
        return example_value(next(a for a in args if a is not type(None)), depth)
    if origin is list:
        return [example_value(args[0], depth), example_value(args[0], depth)]
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return (example_value(args[0], depth),) * 2
        return tuple(example_value(a, depth) for a in args)
    if origin is dict:
        return {"k": example_value(args[1], depth)}
    if isinstance(annotation, type) and issubclass(annotation, Message):
        return example(annotation, depth + 1)
    raise TypeError(f"no example for {annotation!r}")


def _overrides() -> dict[str, dict[str, Any]]:
    """Values for fields whose meaning a type's validate() checks (the generic example would not do)."""
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    return {"CameraInfo": {"K": K, "distortion": np.zeros(5), "pose": np.eye(4)},
            "ErrorReply": {"kind": "bad-request"},
            "Evidence": {"hand": [0.5, 0.1, 0.2], "object": [0.55, -0.25, 0.04]},
            "Scene": {"bridge_position": [0.55, 0.0], "object_position": [0.55, -0.25, 0.04],
                      "targets": {"high": [0.55, 0.22, 0.12], "low": [0.62, 0.22, 0.0]},
                      "pillars": {"left": [0.5, 0.18, 0.62, 0.22], "right": [0.5, -0.22, 0.62, -0.18]},
                      "target_sizes": {"high": [0.1, 0.1], "low": [0.1, 0.1]}, "object_size": [0.05, 0.05, 0.08],
                      "objects": {"red": [0.55, -0.25, 0.04]}, "object_sizes": {"red": [0.05, 0.05, 0.08]}},
            "FieldSnapshot": {"fields": ["PFC", "F5"]},
            "Frame": {"encoding": "rgb8", "width": 4, "height": 2, "data": bytes(range(24))}}


def example(cls: type[Message], depth: int = 0) -> Message:
    hints = typing.get_type_hints(cls, include_extras=True)
    values = {f.name: example_value(hints[f.name], depth) for f in dataclasses.fields(cls)}
    values.update({k: v for k, v in _overrides().get(cls.__name__, {}).items() if k in values})
    return cls(**values)


def equal(a: Any, b: Any) -> bool:
    """Deep equality that compares numpy arrays by dtype, shape and value."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and np.array_equal(a, b))
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(equal(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(map(equal, a, b))
    if isinstance(a, dict):
        return type(b) is dict and a.keys() == b.keys() and all(equal(a[k], b[k]) for k in a)
    return type(a) is type(b) and a == b
