"""The registry maps every key of bus/keys.py to its message type, and finds the topic of a concrete key."""

import inspect

import pytest

from bus import messages as m
from bus import registry
from bus.keys import Keys

# Keys members that are not one topic: builders, wildcards over a parametrised topic, health, the bench's own.
NOT_TOPICS = {"key", "everything", "health", "health_token", "health_all", "twin_frames", "twin_infos", "frame_acks",
              "camera_frames", "camera_infos", "bench", "cell"}


def _key_members():
    return {name for name, _ in inspect.getmembers(Keys) if not name.startswith("_")} - NOT_TOPICS


def test_every_key_of_the_key_space_has_exactly_one_topic():
    assert {t.name for t in registry.TOPICS} == _key_members()
    assert len(registry.TOPICS) == len(registry.BY_NAME)


@pytest.mark.parametrize("key, name, message", [
    ("mf/cell0/twin/stage", "twin_stage", m.Stage),
    ("mf/c7/camera/frame/left", "camera_frame", m.Frame),
    ("mf/cell0/tracking/frame_ack", "frame_ack", m.FrameAck),
    ("mf/cell0/planner/reinforcement", "planner_reinforcement", m.Reinforcement),
], ids=["queryable", "parametrised, other cell", "parametrised by service", "stream"])
def test_lookup_finds_the_topic_of_a_concrete_key(key, name, message):
    topic = registry.lookup(key)
    assert topic is not None and topic.name == name and topic.message is message


def test_lookup_of_a_key_no_service_uses_is_none():
    assert registry.lookup("mf/cell0/twin/nosuch") is None
    assert registry.lookup("mf/cell0/camera/frame/left/extra") is None


def test_a_parametrised_expression_is_a_wildcard_without_a_value():
    keys = Keys("cell3")
    topic = registry.BY_NAME["camera_frame"]
    assert topic.expr(keys) == keys.camera_frames
    assert topic.expr(keys, "right") == "mf/cell3/camera/frame/right"
    assert registry.BY_NAME["frame_ack"].expr(keys) == keys.frame_acks


def test_queryables_name_their_reply_and_streams_do_not():
    for topic in registry.TOPICS:
        assert (topic.reply is not None) == (topic.kind == registry.QUERYABLE), topic.name
        assert issubclass(topic.message, m.Message)


def test_services_served_and_subscribed():
    assert {t.name for t in registry.served_by("twin")} == {"twin_stage", "twin_reset", "twin_stop", "twin_demo",
                                                             "twin_execute", "twin_calibrate"}
    assert {t.name for t in registry.subscribed_by("cognition")} == {"tracking_evidence", "tracking_scene",
                                                                      "planner_reinforcement"}
    assert {t.name for t in registry.carrying(m.Scene)} == {"tracking_scene", "tracking_scene_query"}
