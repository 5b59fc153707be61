"""Fuzz: hostile payloads on every key a service of the stack subscribes to or serves (bus.registry),
sent through the router to the real processes; afterwards every service has the same pid and answers a
legitimate request (issue 10, deliverable 1).

Per key: the known attacks on every entry of the message (tests/bus/hostile.py KNOWN), then hypothesis's
payloads. Streams get the payload as a put; queryables as a request, which must always be answered: a payload that
does not decode as the key's request type gets an ErrorReply of kind bad-request (a valid one may run; its
caller gives up after QUERY_TIMEOUT_S and the handler is cancelled). CI runs FUZZ_EXAMPLES payloads per
key; MF_FUZZ_EXAMPLES=N runs more (figures in the issue's note).
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from bus import registry
from bus.errors import BadMessage, BusTimeout, ErrorKind, RemoteError
from bus.keys import Keys
from bus.messages import (Ack, ErrorReply, Frame, PlanReply, PlanRequest, Reset, TrialStart, TrialStarted, decode,
                          encode)
from tests.bus.hostile import fuzz_examples, known_payloads, payloads
from tests.hardening.conftest import SERVICES
from tests.hardening.probe import pids

pytestmark = [pytest.mark.slow, pytest.mark.render, pytest.mark.timeout(900)]
FUZZ_EXAMPLES = fuzz_examples(20)
QUERY_TIMEOUT_S = 1.0
SENT: dict[str, int] = {}


def _targets() -> list[registry.Topic]:
    chosen = []
    for topic in registry.TOPICS:
        if topic.kind == registry.QUERYABLE and topic.owner in SERVICES:
            chosen.append(topic)
        elif topic.kind == registry.STREAM and set(topic.users) & set(SERVICES):
            chosen.append(topic)
    return chosen


TARGETS = _targets()


def _key(topic: registry.Topic, keys: Keys) -> str:
    return topic.expr(keys, "left" if topic.param == "camera" else "tracking" if topic.param else None)


def _valid(msg_type, payload: bytes) -> bool:
    try:
        decode(msg_type, payload)
    except BadMessage:
        return False
    return True


@pytest.fixture(scope="module")
def before(stack, probe):
    return pids(stack["run_dir"])


@pytest.mark.parametrize("topic", TARGETS, ids=[t.name for t in TARGETS])
def test_hostile_payloads_never_kill_or_silence_a_service(topic, stack, probe, before):
    key = _key(topic, probe.bus.keys)

    @settings(max_examples=FUZZ_EXAMPLES, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.function_scoped_fixture])
    @given(payload=payloads(topic.message))
    def send(payload: bytes) -> None:
        SENT[topic.name] = SENT.get(topic.name, 0) + 1
        if topic.kind == registry.STREAM:
            probe.put(key, payload)
            return
        valid = _valid(topic.message, payload)
        try:
            ok, reply = probe.request_raw(key, payload, QUERY_TIMEOUT_S)
        except BusTimeout:
            assert valid, f"{key}: an invalid request got no answer"
            return
        if not valid:
            assert not ok and decode(ErrorReply, reply).kind == ErrorKind.BAD_REQUEST
        elif not ok:
            assert decode(ErrorReply, reply).kind in ErrorKind._value2member_map_

    for payload in known_payloads(topic.message):  # the adversarial cases, exhaustively, then hypothesis
        send.hypothesis.inner_test(payload)
    send()
    probe.flush()
    round_trips(probe, set(topic.users) | {topic.owner})  # the services have taken what was sent by then
    assert pids(stack["run_dir"]) == before, f"a service restarted while fuzzing {key}"


def round_trips(probe, services: set[str]) -> None:
    """One harmless request to each of `services` that serves one, answered after what was sent before."""
    keys = probe.bus.keys
    calls = {"cognition": (keys.cognition_trial, TrialStart(trial=0, experiment="fuzz", weights="keep"), TrialStarted),
             "tracking": (keys.tracking_trial, TrialStart(trial=0, experiment="fuzz"), Ack),
             "twin": (keys.twin_reset, Reset(), Ack)}
    for service in sorted(services & calls.keys()):
        key, msg, reply = calls[service]
        try:
            probe.request(key, msg, reply, 60.0)
        except (RemoteError, BusTimeout):
            pass  # the pid check that follows says whether the service is still the same process


def test_every_service_kept_its_pid_and_answers_a_legitimate_request(stack, probe, before):
    keys = probe.bus.keys
    assert pids(stack["run_dir"]) == before
    assert set(SERVICES) <= probe.alive()
    assert isinstance(probe.request(keys.twin_reset, Reset(), Ack, 60.0), Ack)
    start = TrialStart(trial=1, experiment="fuzz", weights="naive")
    assert isinstance(probe.request(keys.tracking_trial, start, Ack, 30.0), Ack)
    assert isinstance(probe.request(keys.cognition_trial, start, TrialStarted, 30.0), TrialStarted)
    from tests.scenes import scene_message_of
    from twin.scenario import default

    plan = PlanRequest(t=0.0, start=np.zeros(6), scene=scene_message_of(default()), goal="high", grip="PG",
                       transport="AT", reinforce=False)
    try:
        assert isinstance(probe.request(keys.planner_plan, plan, PlanReply, 120.0), PlanReply)
    except RemoteError as exc:  # an answer naming what was wrong is an answer (e.g. a start outside limits)
        assert exc.kind != ErrorKind.BUSY, exc
    with pytest.raises(RemoteError) as info:  # trial: its legitimate request is a whole experiment (minutes)
        probe.request(keys.trial_run, TrialStart(trial=1, experiment="x"), Ack, 10.0)
    assert info.value.kind == ErrorKind.BAD_REQUEST
    # camera relays a twin frame as its own
    frame = Frame(t=0.0, camera="left", index=123456, encoding="png", data=b"", width=4, height=4)

    async def relayed() -> bool:
        sub = probe.bus.subscribe(keys.camera_frame("left"), Frame)
        try:
            for _ in range(50):
                probe.bus.put_raw(keys.twin_frame("left"), encode(frame))
                try:
                    got = await sub.recv(0.2)
                except asyncio.TimeoutError:
                    continue
                if got.index == frame.index:
                    return True
            return False
        finally:
            sub.close()

    assert probe.run(relayed())
    assert pids(stack["run_dir"]) == before
    print("payloads per key:", SENT)
