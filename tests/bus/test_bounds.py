"""Bounded resources (issue 10): inboxes and the zenoh hand-off bounded in bytes and count with drops
counted per key, the bad-input log rate-limited with bounded memory, image headers read without decoding."""

from __future__ import annotations

import logging
import struct
import zlib

import cv2
import numpy as np
import pytest

from bus.errors import BadMessage, BusError
from bus.inbox import BadInputLog, Inbox, Latest, Queue, Staging
from bus.messages import Clock, encode
from bus.ratelog import OVERFLOW, BoundedCounter, RateLimitedLog
from bus.semantic import image_size


def _inbox(policy, log=None, key="mf/c/twin/clock"):
    return Inbox(key, Clock, policy, lambda item: item, log or BadInputLog(), lambda: None)


def _item(step, key="mf/c/twin/clock"):
    return key, encode(Clock(t=step * 0.1, step=step, dt=0.1)), "twin"


@pytest.mark.asyncio
async def test_a_queue_is_bounded_in_bytes_dropping_the_oldest():
    log = BadInputLog()
    inbox = _inbox(Queue(maxsize=1000, max_bytes=100), log)
    size = len(_item(0)[1])
    for step in range(10):
        inbox.push(_item(step))
    kept = 100 // size
    assert inbox.stats.overflowed == 10 - kept and log.drops == {"mf/c/twin/clock": 10 - kept}
    assert [(await inbox.recv(0.1)).step for _ in range(kept)] == list(range(10 - kept, 10))


@pytest.mark.asyncio
async def test_latest_keeps_at_most_max_keys_of_a_wildcard():
    log = BadInputLog()
    inbox = _inbox(Latest(max_keys=3), log)
    for i in range(5):
        key = f"mf/c/camera/frame/cam{i}"
        inbox.push(_item(i, key), key)
    assert inbox.stats.overflowed == 2
    assert log.drops == {"mf/c/camera/frame/cam0": 1, "mf/c/camera/frame/cam1": 1}
    assert sorted([(await inbox.recv(0.1)).step for _ in range(3)]) == [2, 3, 4]


@pytest.mark.asyncio
async def test_latest_is_bounded_in_bytes_too():
    inbox = Inbox("mf/c/*", None, Latest(max_bytes=200), lambda item: item, BadInputLog(), lambda: None)
    for i in range(10):
        inbox.push((f"k{i}", bytes([i]) * 60, "peer"), f"k{i}")
    assert inbox.stats.overflowed == 7  # 3 x 60 B fit in 200 B
    assert [(await inbox.recv(0.1))[0][0] for _ in range(3)] == [7, 8, 9]


def test_staging_bounds_the_hand_off_and_reports_drops_per_key():
    staging = Staging(max_items=3, max_bytes=1000, key_of=lambda item: item[0])
    assert staging.put(("a", 1), 10)  # the first item of a burst schedules a drain
    assert not staging.put(("a", 2), 10)
    for i in range(3, 6):
        staging.put(("b" if i == 5 else "a", i), 10)
    items, dropped = staging.take()
    assert [item for item, _ in items] == [("a", 3), ("a", 4), ("b", 5)] and dropped == {"a": 2}
    staging.put(("c", 1), 600)
    staging.put(("c", 2), 600)  # over max_bytes: the older goes
    items, dropped = staging.take()
    assert [item for item, _ in items] == [("c", 2)] and dropped == {"c": 1}
    assert staging.take() == ([], {})


def test_staged_drops_are_counted_by_the_inbox():
    log = BadInputLog()
    inbox = _inbox(Queue(), log)
    inbox.dropped({"mf/c/twin/clock": 4})
    assert inbox.stats.overflowed == 4 and inbox.stats.received == 4 and log.drops == {"mf/c/twin/clock": 4}


@pytest.mark.parametrize("policy", [lambda: Queue(max_bytes=0), lambda: Queue(maxsize=True),
                                    lambda: Latest(max_keys=0), lambda: Latest(max_bytes=-1)],
                         ids=["queue-bytes", "queue-bool", "latest-keys", "latest-bytes"])
def test_bounds_must_be_positive_ints(policy):
    with pytest.raises(BusError, match="must be a positive int"):
        policy()


def test_the_bad_input_log_is_rate_limited_and_remembers_a_bounded_number_of_sources(caplog):
    now = [0.0]
    log = BadInputLog(logging.getLogger("bus.test"))
    log.limiter = RateLimitedLog(logging.getLogger("bus.test"), burst=3, per_s=0.5, quiet_s=60, max_topics=8,
                                 clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="bus.test"):
        for i in range(10_000):  # a peer inventing a new source name per message
            log.record("mf/c/tracking/evidence", f"peer-{i}", BadMessage("x"))
        assert len(caplog.records) == 3 and log.limiter.suppressed == 9_997
        assert len(log.limiter._recent) <= 8 and log.counts == {"mf/c/tracking/evidence": 10_000}
        now[0] += 2.0  # one token back
        log.record("mf/c/tracking/evidence", "peer-x", BadMessage("x"))
        assert len(caplog.records) == 4 and "9997 similar warnings suppressed" in caplog.records[-1].getMessage()
        log.record("mf/c/tracking/evidence", "peer-x", BadMessage("x"))  # same topic within quiet_s
        now[0] += 100.0
        log.record("mf/c/tracking/evidence", "peer-x", BadMessage("x"))
    assert len(caplog.records) == 5


def test_per_key_counters_hold_a_bounded_number_of_keys():
    counter = BoundedCounter(max_names=3)
    for i in range(100):
        counter.add(f"mf/c/camera/frame/x{i}")
    assert len(counter) == 4 and counter[OVERFLOW] == 97


def _png(width: int, height: int) -> bytes:
    ok, data = cv2.imencode(".png", np.zeros((height, width, 3), np.uint8))
    return data.tobytes()


def test_image_sizes_are_read_from_png_and_jpeg_headers():
    assert image_size("png", _png(64, 48)) == (64, 48)
    ok, jpg = cv2.imencode(".jpg", np.zeros((30, 70, 3), np.uint8))
    assert image_size("jpeg", jpg.tobytes()) == (70, 30)
    ihdr = struct.pack(">IIBBBBB", 100_000, 100_000, 8, 2, 0, 0, 0)  # a bomb's header: read, never decoded
    bomb = b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(ihdr))
    assert image_size("png", bomb) == (100_000, 100_000)
    for encoding, data in [("png", b"\x89PNG garbage"), ("jpeg", b"\xff\xd8\x00"), ("png", jpg.tobytes()),
                           ("jpeg", _png(4, 4)), ("jpeg", b"\xff\xd8\xff\xe0\x00\x01")]:
        with pytest.raises(BadMessage, match="Frame"):
            image_size(encoding, data)


@pytest.mark.asyncio
async def test_consume_survives_a_handler_that_raises_and_counts_it(caplog):
    from bus.inbox import consume

    inbox = _inbox(Queue())
    seen = []

    async def handler(msg):
        if msg.step == 2:
            raise KeyError("a name the service cannot take")
        seen.append(msg.step)

    for step in range(5):
        inbox.push(_item(step))
    inbox.close()  # what arrived before close is still handled, then consume returns
    with caplog.at_level(logging.WARNING, logger="bus"):
        await consume(inbox, handler)
    assert seen == [0, 1, 3, 4] and inbox.stats.failed == 1
    assert "handler failed on a Clock" in caplog.text and "KeyError" in caplog.text


@pytest.mark.asyncio
async def test_consume_items_passes_each_key_and_survives_too():
    from bus.inbox import consume

    inbox = Inbox("mf/c/*", None, Queue(), lambda item: item, BadInputLog(), lambda: None)
    got = []

    def handler(key, raw):
        if key == "mf/c/b":
            raise ValueError("no")
        got.append((key, raw[1]))

    for key in ("mf/c/a", "mf/c/b", "mf/c/a"):
        inbox.push((key, b"x", "peer"))
    inbox.close()
    await consume(inbox, handler, items=True)
    assert got == [("mf/c/a", "peer"), ("mf/c/a", "peer")] and inbox.stats.failed == 1


def test_staging_loses_nothing_between_a_producer_thread_and_the_consumer():
    """zenoh's callback thread puts while the loop takes, without a lock on the common path: every item is
    either taken (in order) or counted as dropped, a drain is asked for whenever none is pending, and the
    byte count returns to zero."""
    import threading

    staging = Staging(max_items=50, max_bytes=10_000, key_of=lambda item: "k")
    n = 20_000
    scheduled = threading.Semaphore(0)

    def produce() -> None:
        for i in range(n):
            if staging.put(i, 1 + i % 300):
                scheduled.release()  # the zenoh side schedules a drain

    taken: list[int] = []
    dropped = 0
    producer = threading.Thread(target=produce)
    producer.start()
    while True:
        if not scheduled.acquire(timeout=10.0):
            assert not producer.is_alive(), "the producer stalled"
            assert not staging._items, "items are staged but no drain was asked for"
            break
        items, drops = staging.take()
        taken += [item for item, _ in items]
        dropped += drops.get("k", 0)
        if not producer.is_alive() and not staging._items:
            break
    producer.join()
    assert len(taken) + dropped == n and taken == sorted(taken) and taken[-1] == n - 1
    assert staging._put_bytes - staging._shed_bytes - staging._taken_bytes == 0
