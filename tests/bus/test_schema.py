"""bus.schema: fields with units, JSON Schema per message type, and the JSON forms `topic pub` and `call` take."""

from __future__ import annotations

import dataclasses
import json
import typing

import numpy as np
import pytest

from bus import messages as m
from bus import registry
from bus.errors import BadMessage
from bus.schema import UNITS, fields, from_json, json_schema, to_json, type_text


def test_every_unit_names_a_field_of_its_type():
    for name, units in UNITS.items():
        assert name in m.REGISTRY, name
        assert set(units) <= {f.name for f in dataclasses.fields(m.REGISTRY[name])}, name


def test_fields_show_type_unit_and_default():
    by_name = {f.name: f for f in fields(m.Trajectory)}
    assert by_name["q"].type == "float64 array (*, 6)" and by_name["q"].unit == "rad" and by_name["q"].required
    assert by_name["close_s"].default == 0.8 and by_name["close_s"].type.startswith("float in [0.0, ")
    assert by_name["t"].unit == "s (sim time)" and not by_name["t"].required
    assert type_text(typing.get_type_hints(m.Decision, include_extras=True)["grip"]) == "'PG' | 'FG' | None"


@pytest.mark.parametrize("cls", sorted({t.message for t in registry.TOPICS} | {t.reply for t in registry.TOPICS
                                                                                if t.reply}, key=lambda c: c.__name__),
                         ids=lambda c: c.__name__)
def test_every_registered_type_has_a_json_schema(cls):
    schema = json.loads(json.dumps(json_schema(cls)))
    assert schema["title"] == cls.__name__ and schema["x-version"] == cls.VERSION
    required = {f.name for f in fields(cls) if f.required}
    assert set(schema["required"]) == {"v"} | required
    assert set(schema["properties"]) == {"v"} | {f.name for f in dataclasses.fields(cls)}


def test_nested_types_are_referenced_once():
    schema = json_schema(m.PlanReply)
    assert schema["properties"]["trajectory"]["anyOf"][0] == {"$ref": "#/$defs/Trajectory"}
    assert schema["$defs"]["Trajectory"]["properties"]["q"]["items"]["minItems"] == 6


def test_from_json_builds_arrays_bytes_and_nested_messages():
    traj = from_json(m.Trajectory, {"times": [0, 1], "q": [[0, 0.1, 0, 0, 0, 0], [0] * 6], "t": 2})
    assert traj.q.dtype == np.float64 and traj.q[0, 1] == 0.1 and traj.t == 2.0
    frame = from_json(m.Frame, {"t": 0, "camera": "l", "index": 1, "encoding": "png", "data": "aGk=", "width": 1,
                                "height": 1})
    assert frame.data == b"hi"
    reply = from_json(m.PlanReply, {"t": 0, "ok": True, "reason": "", "trajectory": {"times": [0, 1],
                                                                                   "q": [[0] * 6, [0] * 6]}})
    assert reply.trajectory.q.shape == (2, 6)


def test_to_json_round_trips():
    msg = m.CameraInfo(t=0.5, camera="left", width=4, height=3, K=np.eye(3), distortion=np.zeros(5), pose=np.eye(4))
    again = from_json(m.CameraInfo, json.loads(json.dumps(to_json(msg))))
    assert again.camera == "left" and np.array_equal(again.K, msg.K) and np.array_equal(again.pose, msg.pose)


@pytest.mark.parametrize("data, says", [
    ({"trial": 1}, "missing field(s) experiment"),
    ({"trial": 1, "experiment": "x", "weights": "some"}, "TrialStart.weights: expected one of"),
    ({"trial": -1, "experiment": "x"}, "TrialStart.trial: -1 is outside"),
    ({"trial": 1, "experiment": "x", "links": "naive"}, "unknown field(s) links"),
    ({"trial": 1, "experiment": "x", "v": 7}, "schema version 7"),
    ([1, 2], "expected a JSON object"),
], ids=["missing", "literal", "range", "unknown", "version", "not-an-object"])
def test_from_json_names_what_is_wrong(data, says):
    with pytest.raises(BadMessage, match=says.replace("(", r"\(").replace(")", r"\)")):
        from_json(m.TrialStart, data)


def test_from_json_rejects_a_ragged_array_and_bad_base64():
    with pytest.raises(BadMessage, match="Trajectory.q"):
        from_json(m.Trajectory, {"times": [0, 1], "q": [[0], [0, 1]], "t": 0})
    with pytest.raises(BadMessage, match="base64"):
        from_json(m.Frame, {"t": 0, "camera": "l", "index": 1, "encoding": "png", "data": "***", "width": 1,
                            "height": 1})
