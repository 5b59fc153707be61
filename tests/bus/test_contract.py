"""The bus contract, run against the in-memory fake and against real zenoh sessions through a router."""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass
from typing import ClassVar

import msgpack
import numpy as np
import pytest

from bus.errors import BadMessage, BusClosed, BusTimeout, ErrorKind, RemoteError
from bus.inbox import Latest, Queue
from bus.messages import Ack, CameraInfo, Clock, Message, Ping
from tests.bus.bus_testing import wait_until

pytestmark = pytest.mark.asyncio


@dataclass(frozen=True, kw_only=True)
class Tiny(Message):
    """A message with a small size cap, for the oversized-payload case."""

    MAX_BYTES: ClassVar[int] = 256
    n: int


def clock(step: int) -> Clock:
    return Clock(t=step * 0.002, step=step, dt=0.002)


async def test_publish_subscribe_delivers_typed_messages_in_order(pair):
    key = pair.a.keys.twin_clock
    sub = pair.b.subscribe(key, Clock, Queue(100))
    await pair.settle()
    for step in range(20):
        await pair.a.publish(key, clock(step))
    got = [(await sub.recv(3.0)).step for _ in range(20)]
    assert got == list(range(20))
    assert sub.stats.delivered == 20 and sub.stats.bad == 0


async def test_arrays_arrive_intact(pair):
    key = pair.a.keys.camera_info("left")
    sub = pair.b.subscribe(pair.b.keys.camera_infos, CameraInfo)
    await pair.settle()
    k = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    sent = CameraInfo(t=0.0, camera="left", width=640, height=480, K=k, distortion=np.zeros(5), pose=np.eye(4))
    await pair.a.publish(key, sent)
    got = await sub.recv(3.0)
    np.testing.assert_array_equal(got.K, k)
    assert got.pose.shape == (4, 4)


async def test_wildcard_subscription_yields_keys(pair):
    sub = pair.b.subscribe(pair.b.keys.camera_frames, Ping)
    await pair.settle()
    await pair.a.publish(pair.a.keys.camera_frame("left"), Ping(t=0.0, seq=1, sent_ns=0))
    await pair.a.publish(pair.a.keys.camera_frame("right"), Ping(t=0.0, seq=2, sent_ns=0))
    items = sub.items()
    got = [await asyncio.wait_for(items.__anext__(), 3.0) for _ in range(2)]
    assert [(k.rsplit("/", 1)[1], m.seq) for k, m in got] == [("left", 1), ("right", 2)]


async def test_latest_keeps_only_the_newest_and_counts_the_skipped(pair):
    key = pair.a.keys.twin_state
    sub = pair.b.subscribe(key, Clock, Latest())
    await pair.settle()
    for step in range(5):
        await pair.a.publish(key, clock(step))
    await wait_until(lambda: sub.stats.received == 5)
    assert (await sub.recv(1.0)).step == 4
    assert sub.stats.skipped == 4
    with pytest.raises(asyncio.TimeoutError):
        await sub.recv(0.1)


async def test_latest_is_per_key_on_a_wildcard(pair):
    sub = pair.b.subscribe(pair.b.keys.camera_frames, Ping, Latest())
    await pair.settle()
    for seq in range(3):
        for camera in ("left", "right"):
            await pair.a.publish(pair.a.keys.camera_frame(camera), Ping(t=0.0, seq=seq, sent_ns=0))
    await wait_until(lambda: sub.stats.received == 6)
    got = {(await sub.recv(1.0)).seq for _ in range(2)}
    assert got == {2} and sub.stats.skipped == 4


async def test_queue_overflow_drops_the_oldest_counts_them_per_key_and_says_so(pair, caplog):
    key = pair.a.keys.trial_events
    sub = pair.b.subscribe(key, Clock, Queue(maxsize=3))
    await pair.settle()
    with caplog.at_level(logging.WARNING, logger="bus"):
        for step in range(6):
            await pair.a.publish(key, clock(step))
        await wait_until(lambda: sub.stats.received == 6)
    assert [(await sub.recv(1.0)).step for _ in range(3)] == [3, 4, 5]
    assert sub.stats.overflowed == 3 and pair.b.drop_counts == {key: 3}
    assert "behind" in caplog.text and key in caplog.text


async def test_bad_payloads_are_counted_logged_once_and_valid_ones_all_delivered(pair, caplog):
    key = pair.a.keys.tracking_evidence
    sub = pair.b.subscribe(key, Tiny, Queue(100))
    await pair.settle()
    rng = np.random.default_rng(1)
    bad_payloads = [
        rng.bytes(40),                                                  # random bytes
        msgpack.packb({"v": 1, "t": 0.0, "n": "seven"}),                # wrong type
        msgpack.packb({"v": 1, "t": 0.0}),                              # missing field
        msgpack.packb({"v": 1, "t": math.nan, "n": 1}),                 # NaN where not allowed
        msgpack.packb({"v": 1, "t": 0.0, "n": 1, "pad": b"x" * 400}),   # oversized (cap 256 B)
        msgpack.packb([1, 2, 3]),                                       # not a map
        msgpack.packb({"v": 9, "t": 0.0, "n": 1}),                      # wrong version
    ]
    with caplog.at_level(logging.WARNING, logger="bus"):
        for i, payload in enumerate(bad_payloads):
            await pair.a.publish(key, Tiny(t=0.0, n=2 * i))
            pair.a.put_raw(key, payload)
        await pair.a.publish(key, Tiny(t=0.0, n=99))
        got = [(await sub.recv(3.0)).n for _ in range(len(bad_payloads) + 1)]
    assert got == [2 * i for i in range(len(bad_payloads))] + [99]
    assert sub.stats.bad == len(bad_payloads)
    assert pair.b.bad_counts == {key: len(bad_payloads)}
    logged = [r for r in caplog.records if "bad message" in r.getMessage()]
    assert len(logged) == 1 and key in logged[0].getMessage() and "alpha" in logged[0].getMessage()


async def test_request_reply(pair):
    async def handler(req: Ping) -> Ack:
        return Ack(t=req.t, note=f"pong {req.seq}")

    pair.b.serve(pair.b.keys.planner_plan, Ping, handler)
    await pair.settle()
    reply = await pair.a.request(pair.a.keys.planner_plan, Ping(t=1.0, seq=7, sent_ns=0), Ack, timeout=3.0)
    assert reply == Ack(t=1.0, note="pong 7")


async def test_handler_errors_become_remote_errors_and_the_server_keeps_serving(pair):
    async def handler(req: Ping) -> Ack:
        if req.seq == 13:
            raise ValueError("no plan for 13")
        return Ack(note="ok")

    server = pair.b.serve(pair.b.keys.planner_plan, Ping, handler)
    await pair.settle()
    with pytest.raises(RemoteError, match="ValueError: no plan for 13") as info:
        await pair.a.request(pair.a.keys.planner_plan, Ping(t=0.0, seq=13, sent_ns=0), Ack, timeout=3.0)
    assert info.value.kind == ErrorKind.INTERNAL and info.value.error == "ValueError"
    assert info.value.key == pair.a.keys.planner_plan
    assert (await pair.a.request(pair.a.keys.planner_plan, Ping(t=0.0, seq=1, sent_ns=0), Ack)).note == "ok"
    assert server.failed == 1 and server.handled == 1


async def test_a_request_of_the_wrong_type_is_a_remote_bad_message(pair):
    async def handler(req: Clock) -> Ack:
        return Ack()

    pair.b.serve(pair.b.keys.twin_stage, Clock, handler)
    await pair.settle()
    with pytest.raises(RemoteError, match="bad-request.*Clock") as info:
        await pair.a.request(pair.a.keys.twin_stage, Ping(t=0.0, seq=1, sent_ns=0), Ack, timeout=3.0)
    assert info.value.kind == ErrorKind.BAD_REQUEST


async def test_a_reply_of_the_wrong_type_is_bad_message(pair):
    async def handler(req: Ping) -> Ping:
        return req

    pair.b.serve(pair.b.keys.twin_reset, Ping, handler)
    await pair.settle()
    with pytest.raises(BadMessage, match="reply on .*twin/reset"):
        await pair.a.request(pair.a.keys.twin_reset, Ping(t=0.0, seq=1, sent_ns=0), Ack, timeout=3.0)


async def test_request_without_a_server_times_out_naming_the_key(pair):
    with pytest.raises(BusTimeout, match="no reply on .*planner/plan within 0.3 s"):
        await pair.a.request(pair.a.keys.planner_plan, Ping(t=0.0, seq=1, sent_ns=0), Ack, timeout=0.3)


async def test_slow_handler_times_out(pair):
    async def handler(req: Ping) -> Ack:
        await asyncio.sleep(2.0)
        return Ack()

    pair.b.serve(pair.b.keys.twin_execute, Ping, handler)
    await pair.settle()
    with pytest.raises(BusTimeout):
        await pair.a.request(pair.a.keys.twin_execute, Ping(t=0.0, seq=1, sent_ns=0), Ack, timeout=0.3)


WAIT_S = 15.0


async def test_health_alive_and_watch(pair):
    # each step waits for its event (bounded generously: a loaded 2-core CI machine was once slower than 3 s)
    assert {"alpha", "beta"} <= await pair.a.alive()
    watch = pair.a.watch_alive()
    seen = {await watch.next(WAIT_S) for _ in range(2)}
    assert seen == {("alpha", True), ("beta", True)}
    token = pair.b.declare_alive("beta-extra")
    assert await watch.next(WAIT_S) == ("beta-extra", True)
    token.close()
    token.close()  # idempotent
    assert await watch.next(WAIT_S) == ("beta-extra", False)
    assert "beta-extra" not in await pair.a.alive()
    watch.close()


async def test_close_is_idempotent_and_ends_iteration(pair):
    sub = pair.b.subscribe(pair.b.keys.twin_clock, Clock)
    results = []

    async def consume():
        async for msg in sub:
            results.append(msg)

    task = asyncio.create_task(consume())
    await asyncio.sleep(0.05)
    sub.close()
    sub.close()
    await asyncio.wait_for(task, 2.0)
    await pair.b.close()
    await pair.b.close()
    with pytest.raises(BusClosed):
        await pair.b.publish(pair.b.keys.twin_clock, clock(0))


async def test_closed_bus_withdraws_its_health_token(pair):
    assert "beta" in await pair.a.alive()
    await pair.b.close()
    deadline = asyncio.get_running_loop().time() + 5.0
    while "beta" in await pair.a.alive():  # a condition, not a sleep: the withdrawal crosses the router
        assert asyncio.get_running_loop().time() < deadline, "the token of a closed bus is still alive after 5 s"
        await asyncio.sleep(0.02)


@dataclass(frozen=True, kw_only=True)
class _TinyWithBlob(Tiny):
    blob: bytes


async def test_publish_refuses_an_oversized_message_at_the_sender(pair):
    with pytest.raises(BadMessage, match="_TinyWithBlob: encoded size .* exceeds the cap of 256 B"):
        await pair.a.publish(pair.a.keys.trial_events, _TinyWithBlob(t=0.0, n=1, blob=b"x" * 300))


@pytest.mark.parametrize("bad_key", ["mf//x", "mf/x*", "mf/**/**"])
async def test_invalid_keys_are_bus_errors_naming_the_key(pair, bad_key):
    from bus.errors import BusError

    with pytest.raises(BusError, match="mf"):
        pair.a.subscribe(bad_key, Clock)
    with pytest.raises(BusError, match="mf"):
        pair.a.serve(bad_key, Clock, None)
