"""Queryables always answer (fake and real zenoh): bad requests at once even while the handler is busy,
`busy` beyond concurrency + backlog, a handler whose caller gave up is cancelled, typed ErrorKinds."""

from __future__ import annotations

import asyncio

import pytest

from bus.errors import BusTimeout, ErrorKind, RemoteError, RequestRefused
from bus.messages import Ack, Ping, encode
from tests.bus.bus_testing import wait_until

pytestmark = pytest.mark.asyncio


def ping(seq: int) -> Ping:
    return Ping(t=0.0, seq=seq, sent_ns=0)


async def test_a_bad_request_is_answered_at_once_while_the_handler_is_busy(pair):
    release = asyncio.Event()

    async def handler(req: Ping) -> Ack:
        await release.wait()
        return Ack(note=str(req.seq))

    pair.b.serve(pair.b.keys.twin_execute, Ping, handler)
    await pair.settle()
    key = pair.a.keys.twin_execute
    slow = asyncio.create_task(pair.a.request(key, ping(1), Ack, timeout=10.0))
    await asyncio.sleep(0.05)
    ok, raw = await pair.a.request_raw(key, b"\x92\x01", timeout=3.0)  # answered before the slow one ends
    assert not ok and b"bad-request" in raw
    release.set()
    assert (await slow).note == "1"


async def test_requests_beyond_concurrency_and_backlog_are_answered_busy(pair):
    release = asyncio.Event()

    async def handler(req: Ping) -> Ack:
        await release.wait()
        return Ack(note=str(req.seq))

    server = pair.b.serve(pair.b.keys.twin_demo, Ping, handler, concurrency=1, backlog=2)
    await pair.settle()
    key = pair.a.keys.twin_demo
    admitted = [asyncio.create_task(pair.a.request(key, ping(i), Ack, timeout=10.0)) for i in range(3)]
    await wait_until(lambda: server.in_flight == 3)
    with pytest.raises(RemoteError, match="busy") as info:
        await pair.a.request(key, ping(9), Ack, timeout=3.0)
    assert info.value.kind == ErrorKind.BUSY and server.busy == 1
    release.set()
    assert [(await t).note for t in admitted] == ["0", "1", "2"]  # arrival order, none lost


async def test_a_handler_whose_caller_gave_up_is_cancelled(pair):
    started, cancelled = asyncio.Event(), asyncio.Event()

    async def handler(req: Ping) -> Ack:
        started.set()
        try:
            await asyncio.sleep(30)
        except asyncio.CancelledError:
            cancelled.set()
            raise
        return Ack()

    server = pair.b.serve(pair.b.keys.planner_plan, Ping, handler)
    await pair.settle()
    with pytest.raises(BusTimeout):
        await pair.a.request(pair.a.keys.planner_plan, ping(1), Ack, timeout=0.3)
    await asyncio.wait_for(cancelled.wait(), 3.0)
    assert server.abandoned == 1
    # the server is free again at once
    started.clear()
    pair.b.serve(pair.b.keys.planner_telemetry, Ping, lambda req: _ack())
    await pair.settle()
    assert await pair.a.request(pair.a.keys.planner_telemetry, ping(2), Ack, timeout=3.0) == Ack()


async def _ack() -> Ack:
    return Ack()


@pytest.mark.parametrize("raised, kind", [
    (ValueError("no"), ErrorKind.INTERNAL),
    (RequestRefused(ErrorKind.BAD_REQUEST, "goal 'middle' is not a target"), ErrorKind.BAD_REQUEST),
    (type("Declared", (Exception,), {"error_kind": "busy"})("twin busy"), ErrorKind.BUSY),
    (type("Undeclared", (Exception,), {"error_kind": "no-such-kind"})("x"), ErrorKind.INTERNAL),
], ids=["plain", "refused", "declared", "unknown-declared"])
async def test_handler_exceptions_are_answered_with_their_kind(pair, raised, kind):
    async def handler(req: Ping) -> Ack:
        raise raised

    pair.b.serve(pair.b.keys.cognition_trial, Ping, handler)
    await pair.settle()
    with pytest.raises(RemoteError) as info:
        await pair.a.request(pair.a.keys.cognition_trial, ping(1), Ack, timeout=3.0)
    assert info.value.kind == kind and info.value.error == type(raised).__name__
    assert str(raised) in str(info.value)


async def test_a_handler_returning_a_non_message_is_answered_internal(pair):
    async def handler(req: Ping):
        return {"not": "a message"}

    pair.b.serve(pair.b.keys.tracking_trial, Ping, handler)
    await pair.settle()
    with pytest.raises(RemoteError, match="handler returned dict") as info:
        await pair.a.request(pair.a.keys.tracking_trial, ping(1), Ack, timeout=3.0)
    assert info.value.kind == ErrorKind.INTERNAL


async def test_a_hostile_request_gets_a_bad_request_reply_not_silence(pair):
    served = []

    async def handler(req: Ping) -> Ack:
        served.append(req)
        return Ack()

    pair.b.serve(pair.b.keys.trial_run, Ping, handler)
    await pair.settle()
    import numpy as np

    from bus import codec
    for payload in (codec.pack({"v": np.zeros(2), "t": 0}), b"\x91" * 1000 + b"\x00", b"", b"\xc1"):
        ok, raw = await pair.a.request_raw(pair.a.keys.trial_run, payload, timeout=3.0)
        assert not ok and b"bad-request" in raw
    assert await pair.a.request(pair.a.keys.trial_run, ping(1), Ack, timeout=3.0) == Ack() and len(served) == 1
    assert pair.b.bad_counts == {pair.b.keys.trial_run: 4}


async def test_error_replies_are_typed_on_the_wire(pair):
    from bus.messages import ErrorReply, decode
    raw = encode(ErrorReply(kind="busy", message="m", error="E"))
    assert decode(ErrorReply, raw).kind == "busy"
    with pytest.raises(Exception, match="not an ErrorKind"):
        ErrorReply(kind="ValueError", message="old style")
