"""Hostile payloads against every registered message type, in process: decoding yields the message or
raises BadMessage with a bounded text, never anything else (issue 10: a 2-element array as "v" or a "v"
nested 1000 deep used to escape as ValueError / RecursionError and end the service)."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from bus import codec
from bus.errors import BadMessage
from bus.messages import REGISTRY, CameraInfo, Clock, Evidence, Frame, Scene, Stage, Trajectory, decode
from tests.bus.hostile import fuzz_examples, known_payloads, pack_with_deep, payloads

TYPES = sorted((name, cls) for name, cls in REGISTRY.items() if cls.__module__ == "bus.messages")


def _decode_or_bad(cls, payload: bytes):
    try:
        msg = decode(cls, payload)
    except BadMessage as exc:
        assert len(str(exc)) < 3000, "error texts are bounded"
        return exc
    assert isinstance(msg, cls)
    return msg


@pytest.mark.parametrize("name, cls", TYPES, ids=[n for n, _ in TYPES])
@settings(max_examples=fuzz_examples(10), deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=__import__("hypothesis").strategies.data())
def test_any_payload_decodes_or_is_a_bad_message(name, cls, data):
    _decode_or_bad(cls, data.draw(payloads(cls)))


@pytest.mark.parametrize("name, cls", TYPES, ids=[n for n, _ in TYPES])
def test_the_known_attacks_on_every_entry_are_bad_messages(name, cls):
    for payload in known_payloads(cls):  # a known value may be valid where it goes ("x" * 5000 as a str)
        _decode_or_bad(cls, payload)


@pytest.mark.parametrize("payload, match", [
    (codec.pack({"v": np.zeros(2), "t": 0.0, "step": 1, "dt": 0.1}), "schema version array"),
    (codec.pack({"v": True, "t": 0.0, "step": 1, "dt": 0.1}), "schema version True"),
    (codec.pack({"v": 1.0, "t": 0.0, "step": 1, "dt": 0.1}), "schema version 1.0"),
    (codec.pack({"v": [1], "t": 0.0, "step": 1, "dt": 0.1}), "schema version"),
    (pack_with_deep({"v": "\x00deep-placeholder\x00", "t": 0.0, "step": 1, "dt": 0.1}, 1000, False),
     "schema version"),
    (pack_with_deep({"v": 1, "t": "\x00deep-placeholder\x00", "step": 1, "dt": 0.1}, 1000, True), "Clock.t"),
    (codec.pack({"v": 1, "t": 0.0, "step": np.arange(3), "dt": 0.1}), "Clock.step: expected an int"),
    (codec.pack({"v": 1, "t": 0.0, "step": 1, "dt": 0.1, b"raw": 1}), "unknown field"),
    (codec.pack({"v": 1, "t": "x" * 1_000_000, "step": 1, "dt": 0.1}), "Clock.t: expected a float"),
], ids=["v-array", "v-bool", "v-float", "v-list", "v-deep", "t-deep-map", "array-for-int", "bytes-key",
        "huge-str"])
def test_hostile_clock_payloads_are_bad_messages_with_bounded_texts(payload, match):
    with pytest.raises(BadMessage, match=match) as info:
        decode(Clock, payload)
    assert len(str(info.value)) < 300


def test_any_fields_refuse_nesting_beyond_the_depth_limit():
    from bus.messages import ExperimentReport
    ok = {"v": 1, "t": 0.0, "report": {"a": [[{"b": 1}]]}}
    assert decode(ExperimentReport, msgpack.packb(ok)).report == {"a": [[{"b": 1}]]}
    deep = pack_with_deep({"v": 1, "t": 0.0, "report": {"a": "\x00deep-placeholder\x00"}}, 100, False)
    with pytest.raises(BadMessage, match=r"ExperimentReport.report\[.a.\]: nested deeper than 32"):
        decode(ExperimentReport, deep)


K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])


@pytest.mark.parametrize("fields, match", [
    ({"camera": "a/b"}, "CameraInfo.camera: 'a/b' is not a name that can form a key"),
    ({"camera": "left\n"}, "not a name that can form a key"),
    ({"camera": "x" * 65}, "not a name that can form a key"),
    ({"distortion": np.zeros(3)}, "CameraInfo.distortion: expected 4, 5, 8, 12, 14 coefficients"),
    ({"K": np.zeros((3, 3))}, "CameraInfo.K: not a camera matrix"),
    ({"K": np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 2]])}, "CameraInfo.K"),
    ({"pose": np.diag([1.0, 1, -1, 1])}, "CameraInfo.pose: the rotation block is not a rotation"),
    ({"pose": np.full((4, 4), 0.5)}, "CameraInfo.pose: the bottom row"),
], ids=["slash", "newline", "long", "3-coefficients", "zero-K", "K22", "reflection", "bottom-row"])
def test_camera_infos_that_would_break_a_receiver_are_refused(fields, match):
    good = dict(t=0.0, camera="left", width=640, height=480, K=K, distortion=np.zeros(5), pose=np.eye(4))
    CameraInfo(**good)
    with pytest.raises(BadMessage, match=match):
        CameraInfo(**{**good, **fields})
    raw = codec.pack({"v": 1, **good, **fields})
    with pytest.raises(BadMessage, match=match):
        decode(CameraInfo, raw)


def test_a_frame_camera_name_must_form_a_key_and_its_pixels_are_capped():
    with pytest.raises(BadMessage, match="Frame.camera"):
        Frame(t=0.0, camera="a/b", index=0, encoding="png", data=b"", width=4, height=4)
    with pytest.raises(BadMessage, match="pixels exceed the cap"):
        Frame(t=0.0, camera="left", index=0, encoding="png", data=b"", width=16384, height=16384)


def test_trajectory_duration_and_sample_count_are_capped_by_the_type():
    times = np.linspace(0.0, 5.0, 20)
    Trajectory(times=times, q=np.zeros((20, 6)))
    with pytest.raises(BadMessage, match=r"Trajectory.times: 1e\+06 s exceeds the cap of 60.0 s"):
        Trajectory(times=np.array([0.0, 1e6]), q=np.zeros((2, 6)))
    n = Trajectory.MAX_SAMPLES + 1
    with pytest.raises(BadMessage, match="samples exceed the cap of 2048"):
        Trajectory(times=np.linspace(0, 10, n), q=np.zeros((n, 6)))
    with pytest.raises(BadMessage, match="t_open"):
        Trajectory(times=times, q=np.zeros((20, 6)), grip="PG", t_close=1.0, t_open=1e9)


def test_scenario_text_and_scene_shapes_are_capped():
    with pytest.raises(BadMessage, match="Stage.scenario: 65537 characters exceed the cap of 65536"):
        Stage(scenario="#" * 65537)
    targets = {"high": [0.55, 0.22, 0.12], "low": [0.62, 0.22, 0.0]}
    scene = dict(t=0.0, bridge_position=[0.55, 0.0], bar_height=0.16, bar_top=0.18, targets=targets,
                 object_position=None, object_color="red", markers_seen=4)
    Scene(**scene)
    with pytest.raises(BadMessage, match=r"Scene.targets\['low'\]: expected \[x, y, height\]"):
        Scene(**{**scene, "targets": {**targets, "low": [0.6]}})
    with pytest.raises(BadMessage, match="Scene.targets: 9 entries exceed the cap of 8"):
        Scene(**{**scene, "targets": {f"g{i}": [0.0, 0.0, 0.0] for i in range(9)}})
    with pytest.raises(BadMessage, match="Evidence.hand: expected"):
        Evidence(t=0.0, index=0, grip=None, grip_confidence=0.0, grip_visible=False, transport=None,
                 transport_confidence=0.0, transport_visible=False, goal=None, goal_confidence=0.0,
                 goal_visible=False, color=None, color_confidence=0.0, hand=[1.0, 2.0], object=None)


def test_nan_and_inf_are_refused_where_not_allowed():
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(BadMessage, match="Clock.dt"):
            decode(Clock, msgpack.packb({"v": 1, "t": 0.0, "step": 1, "dt": bad}))
