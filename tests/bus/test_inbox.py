"""Inbox policies in isolation (no network): Latest per key, bounded Queue, bad input, close, timeouts."""

import asyncio

import pytest

from bus.errors import BusError
from bus.inbox import BadInputLog, Inbox, Latest, Queue
from bus.messages import Clock, encode
from bus.process import loop_factory

def _inbox(policy, log=None):
    return Inbox("mf/c/twin/clock", Clock, policy, lambda item: item, log or BadInputLog(), lambda: None)


def _item(step, key="mf/c/twin/clock"):
    return key, encode(Clock(t=step * 0.1, step=step, dt=0.1)), "twin"


@pytest.mark.asyncio
async def test_queue_delivers_everything_in_order_up_to_maxsize_then_drops_the_oldest():
    log = BadInputLog()
    inbox = _inbox(Queue(maxsize=4), log)
    for step in range(6):
        inbox.push(_item(step))
    assert [(await inbox.recv(0.1)).step for _ in range(4)] == [2, 3, 4, 5]
    assert inbox.stats.overflowed == 2 and inbox.stats.received == 6
    assert log.drops == {"mf/c/twin/clock": 2}


@pytest.mark.asyncio
async def test_latest_keeps_the_newest_per_key_in_arrival_order():
    inbox = _inbox(Latest())
    for step, key in [(1, "a"), (2, "b"), (3, "a")]:
        inbox.push(_item(step, key), key)
    assert [(await inbox.recv(0.1)).step for _ in range(2)] == [2, 3]
    assert inbox.stats.skipped == 1


@pytest.mark.asyncio
async def test_bad_items_are_skipped_and_counted_per_key():
    log = BadInputLog()
    inbox = _inbox(Queue(), log)
    inbox.push(("k1", b"\xc1", "x"))
    inbox.push(_item(5))
    assert (await inbox.recv(0.1)).step == 5
    assert inbox.stats.bad == 1 and log.counts == {"k1": 1}


@pytest.mark.asyncio
async def test_recv_times_out_and_close_ends_iteration():
    inbox = _inbox(Queue())
    with pytest.raises(asyncio.TimeoutError):
        await inbox.recv(0.05)
    inbox.push(_item(1))
    inbox.close()
    assert [m.step async for m in inbox] == [1]  # what arrived before close is still delivered
    inbox.push(_item(2))  # ignored after close
    assert inbox.stats.received == 1


@pytest.mark.parametrize("policy", [Queue(maxsize=1), Latest()], ids=["queue", "latest"])
@pytest.mark.asyncio
async def test_a_waiting_consumer_wakes_on_push(policy):
    inbox = _inbox(policy)
    waiter = asyncio.create_task(inbox.recv(1.0))
    await asyncio.sleep(0)
    inbox.push(_item(7), "mf/c/twin/clock")
    assert (await waiter).step == 7


@pytest.mark.asyncio
async def test_with_a_payload_accessor_key_and_source_are_opened_only_when_needed():
    """The zenoh backend's hot path reads only the payload; a bad payload and items() still get the key
    and source from the full extract."""
    opened = []

    def extract(item):
        opened.append(item)
        return item

    log = BadInputLog()
    inbox = Inbox("mf/c/twin/*", Clock, Queue(), extract, log, lambda: None, lambda item: item[1])
    inbox.push(_item(1, "mf/c/twin/a"))
    assert (await inbox.recv(0.1)).step == 1 and opened == []
    inbox.push(("mf/c/twin/b", b"\xc1", "x"))
    inbox.push(_item(2, "mf/c/twin/c"))
    async for key, msg in inbox.items():
        assert (key, msg.step) == ("mf/c/twin/c", 2)
        break
    assert log.counts == {"mf/c/twin/b": 1} and [item[0] for item in opened] == ["mf/c/twin/b", "mf/c/twin/c"]


@pytest.mark.asyncio
async def test_async_for_takes_waiting_messages_then_waits_for_more():
    inbox = _inbox(Queue())
    inbox.push(_item(1))
    got = []

    async def consume():
        async for msg in inbox:
            got.append(msg.step)

    task = asyncio.create_task(consume())
    await asyncio.sleep(0)
    inbox.push(_item(2))
    await asyncio.sleep(0)
    inbox.close()
    await asyncio.wait_for(task, 1.0)
    assert got == [1, 2]


def test_policies_are_validated():
    with pytest.raises(BusError, match="maxsize"):
        Queue(maxsize=0)
    with pytest.raises(BusError, match="policy"):
        _inbox("latest")


def test_event_loop_choice(monkeypatch):
    assert loop_factory("asyncio") is None
    monkeypatch.setenv("MF_EVENT_LOOP", "asyncio")
    assert loop_factory() is None



def test_decode_item_decodes_known_keys_and_counts_bad_payloads():
    from bus.inbox import decode_item
    from bus.messages import Ping

    log = BadInputLog()
    clock = Clock(t=1.0, step=2, dt=0.01)
    assert decode_item("mf/c/twin/clock", (encode(clock), "twin"), Clock, log) == clock
    assert decode_item("mf/c/twin/other", (encode(clock), "twin"), None, log) is None  # not handled: no count
    assert log.counts == {}
    assert decode_item("mf/c/twin/clock", (b"\xc1 not msgpack", "mallory"), Clock, log) is None
    wrong_type = encode(Ping(t=0.0, seq=1, sent_ns=0))
    assert decode_item("mf/c/twin/clock", (wrong_type, "mallory"), Clock, log) is None
    assert log.counts == {"mf/c/twin/clock": 2}
