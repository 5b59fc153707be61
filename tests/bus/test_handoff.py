"""The receive and send hot paths (issue 15): a typed Queue subscription takes from zenoh's hand-off deque
itself (one queue, bounded there, ordered, every message delivered or counted), a Latest subscription on
a key without wildcards never opens a sample's key, and the bus's own encoder gives encode's bytes and
errors."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
import pytest_asyncio

import bus.messages as m
from bus.config import BusConfig
from bus.errors import BadMessage
from bus.inbox import BadInputLog, Inbox, Latest, Queue, Staging
from bus.messages import Clock, Ping, encode, encoder
from bus.session import open_bus
from tests.bus.bus_testing import free_port, wait_until



@pytest_asyncio.fixture
async def zpair(router_endpoint):
    config = BusConfig(cell=f"t{free_port()}", mode="client", connect=(router_endpoint,))
    async with open_bus(config, service="alpha") as a, open_bus(config, service="beta") as b:
        yield a, b


@pytest.mark.asyncio
async def test_only_a_typed_queue_shares_the_hand_off_deque(zpair):
    a, b = zpair
    key = a.keys.trial_events
    assert b.subscribe(key, Clock, Queue(10)).owns_staging
    assert not b.subscribe(key, Clock, Latest()).owns_staging
    assert not b.subscribe(key, None, Queue(10)).owns_staging  # raw (tools): items moved as before


@pytest.mark.asyncio
async def test_a_flood_into_a_consuming_queue_is_ordered_and_every_message_accounted_for(zpair):
    """zenoh's thread appends while the consumer takes from the same deque: what is delivered is in order,
    ends with the last message sent, and delivered + bad + overflowed = received = sent; the byte count of
    the hand-off returns to zero."""
    a, b = zpair
    key = a.keys.trial_events
    sub = b.subscribe(key, Ping, Queue(maxsize=20))
    await asyncio.sleep(0.15)  # declarations reach the router
    n = 3000
    delivered: list[int] = []

    async def consume() -> None:
        async for msg in sub:
            delivered.append(msg.seq)
            if msg.seq == n - 1:
                return
            if msg.seq % 7 == 0:
                await asyncio.sleep(0)  # a consumer that lets the loop run now and then falls behind

    consumer = asyncio.create_task(consume())
    for seq in range(n):
        await a.publish(key, Ping(t=0.0, seq=seq, sent_ns=0), block=True)
        if seq % 500 == 0:
            a.put_raw(key, b"\xc1 not msgpack", block=True)  # bad ones are counted, never fatal
        if seq % 10 == 0:
            await asyncio.sleep(0)  # the consumer runs while zenoh's thread keeps appending
    await asyncio.wait_for(consumer, 20.0)
    await wait_until(lambda: sub.stats.received == n + 6)
    stats = sub.stats
    assert delivered == sorted(set(delivered)) and delivered[-1] == n - 1
    assert len(delivered) > 20 and stats.overflowed > 0  # both happened: it consumed and it fell behind
    assert stats.delivered == len(delivered)
    assert stats.delivered + stats.bad + stats.overflowed == stats.received == n + 6
    assert b.drop_counts.get(key, 0) == stats.overflowed and b.bad_counts.get(key, 0) == stats.bad
    staging = sub._staging
    assert not staging._items and staging._put_bytes - staging._shed_bytes - staging._taken_bytes == 0


@pytest.mark.asyncio
async def test_a_typed_queue_is_bounded_by_its_policy_alone(zpair):
    """The hand-off is the queue: a consumer that does not read holds at most `maxsize` messages and
    `max_bytes` bytes (before, the hand-off and the inbox could each hold that much), the newest kept."""
    a, b = zpair
    key = a.keys.trial_events
    size = len(encode(Ping(t=0.0, seq=0, sent_ns=0)))
    by_count = b.subscribe(key, Ping, Queue(maxsize=5))
    by_bytes = b.subscribe(key, Ping, Queue(maxsize=1000, max_bytes=3 * size))
    await asyncio.sleep(0.15)
    for seq in range(40):
        await a.publish(key, Ping(t=0.0, seq=seq, sent_ns=0), block=True)
    await wait_until(lambda: by_count.stats.received == 40 and by_bytes.stats.received == 40)
    await asyncio.sleep(0)  # the last drain folds the hand-off's drops into the stats
    await wait_until(lambda: by_count.stats.overflowed == 35 and by_bytes.stats.overflowed == 37)
    assert [(await by_count.recv(1.0)).seq for _ in range(5)] == list(range(35, 40))
    assert [(await by_bytes.recv(1.0)).seq for _ in range(3)] == list(range(37, 40))
    with pytest.raises(asyncio.TimeoutError):
        await by_count.recv(0.05)


@pytest.mark.asyncio
async def test_a_closed_queue_ends_iteration_after_what_had_arrived(zpair):
    a, b = zpair
    key = a.keys.trial_events
    sub = b.subscribe(key, Ping, Queue(100))
    await asyncio.sleep(0.15)
    for seq in range(3):
        await a.publish(key, Ping(t=0.0, seq=seq, sent_ns=0), block=True)
    await wait_until(lambda: sub.stats.received == 3)
    sub.close()
    assert [msg.seq async for msg in sub] == [0, 1, 2]


def _staged_latest(key: str, key_of) -> tuple[Inbox, Staging]:
    staging = Staging(64, 1 << 20, key_of)
    inbox = Inbox(key, Clock, Latest(), lambda item: item, BadInputLog(), lambda: None,
                  payload_of=lambda item: item[1], size_of=lambda item: len(item[1]), key_of=key_of)
    return inbox, staging


@pytest.mark.asyncio
async def test_latest_on_a_key_without_wildcards_never_opens_a_samples_key():
    opened: list[str] = []

    def key_of(item):
        opened.append(item[0])
        return item[0]

    inbox, staging = _staged_latest("mf/c/twin/state", key_of)
    for step in range(4):
        staging.put(("mf/c/twin/state", encode(Clock(t=0.0, step=step, dt=0.1)), "twin"), 40)
    inbox.push_staged(staging)
    assert opened == [] and inbox.stats.skipped == 3 and (await inbox.recv(0.1)).step == 3

    inbox, staging = _staged_latest("mf/c/camera/*", key_of)  # a wildcard: the newest per concrete key
    for step in range(4):
        staging.put((f"mf/c/camera/{'lr'[step % 2]}", encode(Clock(t=0.0, step=step, dt=0.1)), "cam"), 40)
    inbox.push_staged(staging)
    assert len(opened) == 4 and inbox.stats.skipped == 2
    assert sorted([(await inbox.recv(0.1)).step for _ in range(2)]) == [2, 3]


def test_the_bus_encoder_gives_encodes_bytes_and_errors_for_every_type():
    from tests.bus.examples import example

    own = encoder()
    checked = 0
    for cls in sorted(set(m.REGISTRY.values()), key=lambda c: c.__name__):
        try:
            msg = example(cls)
        except Exception:  # noqa: BLE001 - a type the example builder cannot make (test-local types)
            continue
        assert own(msg) == encode(msg), cls.__name__
        checked += 1
    assert checked >= 10

    def error(fn, value) -> str:
        with pytest.raises(BadMessage) as info:
            fn(value)
        return str(info.value)

    def unchecked(pad) -> Ping:  # what a sender's bug could hand over (construction would refuse it)
        msg = object.__new__(Ping)
        msg.__dict__.update(t=0.0, seq=1, sent_ns=0, pad=pad)
        return msg

    too_big = unchecked(b"x" * (Ping.MAX_BYTES + 1))
    unencodable, with_object_array = unchecked(object()), unchecked(np.array([object()]))
    for bad in ({"v": 1}, too_big, unencodable, with_object_array):
        assert error(own, bad) == error(encode, bad)
    assert own(Ping(t=0.0, seq=2, sent_ns=0)) == encode(Ping(t=0.0, seq=2, sent_ns=0))  # usable after errors
