"""Subscription buffering shared by the zenoh bus and the fake: delivery policy, decoding, bad-input counting.

Two visibly different policies (STYLE.md habit 5):
    Latest()        keep only the newest message per key; older undelivered ones are skipped and counted
                    in `stats.skipped` (camera frames, state streams: a slow consumer sees fresh data).
    Queue(maxsize)  every message, in order, in a bounded queue; if the consumer falls `maxsize` behind,
                    the newest is dropped, counted in `stats.overflowed` and logged (events, decisions).

Messages are decoded in the consumer's task when it takes them (a skipped frame is never decoded). A bad
payload is counted (per subscription in `stats.bad`, per key in the bus's `bad_counts`), logged once per
(key, source) and dropped; iteration continues with the next message.
"""

from __future__ import annotations

import asyncio
import collections
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from bus.errors import BadMessage, BusError
from bus.messages import Message, decode

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)

# (raw item) -> (key, payload bytes, source); the backend knows how to open its own items. Key and source
# may be backend objects (zenoh KeyExpr, ZBytes attachment): they are turned into text only when needed.
Extract = Callable[[Any], tuple[Any, bytes, Any]]
# (raw item) -> payload bytes: the hot path's accessor, when the backend can open the payload alone (the key
# and source are then extracted only for a bad payload, items() or a raw subscription).
PayloadOf = Callable[[Any], bytes]


def source_name(source: Any) -> str:
    """The sending service's name from a source as extracted (str, bytes-like with to_bytes(), or None)."""
    if source is None:
        return "unknown source"
    if isinstance(source, str):
        return source
    return source.to_bytes().decode("utf-8", "replace")


@dataclass(frozen=True)
class Latest:
    """Latest-wins per key: a slow consumer skips stale messages (counted as skipped)."""


@dataclass(frozen=True)
class Queue:
    """Lossless up to `maxsize` undelivered messages; beyond that the newest are dropped and counted."""

    maxsize: int = 1000

    def __post_init__(self) -> None:
        if not isinstance(self.maxsize, int) or self.maxsize < 1:
            raise BusError(f"Queue.maxsize must be a positive int, got {self.maxsize!r}")


Policy = Latest | Queue


@dataclass
class Stats:
    """Counters of one subscription; none of them is ever reset."""

    received: int = 0    # arrived from the network
    delivered: int = 0   # handed to the consumer (decoded and valid)
    bad: int = 0         # failed to decode or validate, dropped
    skipped: int = 0     # Latest: replaced by a newer message before delivery
    overflowed: int = 0  # Queue: dropped because the queue was full


class BadInputLog:
    """Per-key counts of bad payloads, and the (key, source) pairs already logged (shared by a bus)."""

    def __init__(self) -> None:
        self.counts: collections.Counter[str] = collections.Counter()
        self._logged: set[tuple[str, str]] = set()

    def record(self, key: str, source: str, error: Exception) -> None:
        self.counts[key] += 1
        if (key, source) not in self._logged:
            self._logged.add((key, source))
            log.warning("dropped a bad message on %s from %s: %s (further bad messages from this source on "
                        "this key are counted, not logged)", key, source, error)


def _expire(waiter: asyncio.Future) -> None:
    if not waiter.done():
        waiter.set_exception(asyncio.TimeoutError("no message within the timeout"))


class Inbox(Generic[M]):
    """The consumer side of one subscription: an async iterator of decoded messages (or raw payloads)."""

    def __init__(self, key: str, msg_type: type[M] | None, policy: Policy, extract: Extract,
                 bad_log: BadInputLog, on_close: Callable[[], None], payload_of: PayloadOf | None = None) -> None:
        if not isinstance(policy, (Latest, Queue)):
            raise BusError(f"policy must be Latest() or Queue(maxsize), got {policy!r}")
        self.key = key
        self.msg_type = msg_type
        self.policy = policy
        self.stats = Stats()
        self._extract = extract
        self._payload_of = payload_of if msg_type is not None else None
        self._bad_log = bad_log
        self._on_close = on_close
        self._latest = isinstance(policy, Latest)
        self._maxsize = 0 if self._latest else policy.maxsize
        self._items: collections.deque[Any] = collections.deque()
        self._slots: dict[str, Any] = {}  # Latest: key -> newest item
        self._waiter: asyncio.Future[None] | None = None
        self._closed = False

    # -- producer side, called in the event loop's thread only
    def push(self, item: Any, key: str | None = None) -> None:
        """Add one raw item (Latest needs its concrete key)."""
        if self._closed:
            return
        self.stats.received += 1
        if self._latest:
            if key in self._slots:
                self.stats.skipped += 1
                del self._slots[key]  # re-insert: delivery order follows arrival of the newest
            self._slots[key] = item
        elif len(self._items) >= self._maxsize:
            self.stats.overflowed += 1
            if self.stats.overflowed & (self.stats.overflowed - 1) == 0:  # 1st, 2nd, 4th, 8th, ...
                log.warning("subscription %s: consumer is %d messages behind; dropped %d so far "
                            "(Queue(maxsize=%d))", self.key, self._maxsize, self.stats.overflowed, self._maxsize)
            return
        else:
            self._items.append(item)
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    # -- consumer side
    # The hot path: a message already waiting is taken without awaiting anything; otherwise the consumer
    # parks on one future that the producer's push() resolves (no extra task, no timer unless asked).
    def __aiter__(self) -> Inbox[M]:
        return self

    async def __anext__(self) -> M:
        while True:
            if self._slots or self._items:
                taken = self._take()
                if taken is not None:
                    return taken[1]
            if self._closed:
                raise StopAsyncIteration
            waiter = self._waiter = asyncio.get_running_loop().create_future()
            try:
                await waiter
            finally:
                self._waiter = None

    async def items(self):
        """Async iterator of (key, message): for wildcard subscriptions."""
        while True:
            try:
                item, msg = await self._next()
            except StopAsyncIteration:
                return
            yield str(self._extract(item)[0]), msg

    async def recv(self, timeout: float | None = None) -> M:
        """The next message; asyncio.TimeoutError after `timeout` s; StopAsyncIteration once closed."""
        if self._slots or self._items:
            taken = self._take()
            if taken is not None:
                return taken[1]
        return (await self._next(timeout))[1]

    def _pop(self) -> Any:
        if self._latest:
            key = next(iter(self._slots))
            return self._slots.pop(key)
        return self._items.popleft()

    def _take(self) -> tuple[Any, Any] | None:
        """(raw item, message) of the first valid item waiting, or None when none is left (bad ones are
        counted and dropped). The key and source are opened only where needed (bad input, items())."""
        payload_of = self._payload_of
        while self._slots or self._items:
            item = self._pop()
            if payload_of is None:
                _, payload, source = self._extract(item)
                if self.msg_type is None:
                    self.stats.delivered += 1
                    return item, (payload, source_name(source))
            else:
                payload = payload_of(item)
            try:
                msg = decode(self.msg_type, payload)
            except BadMessage as exc:
                self.stats.bad += 1
                key, _, source = self._extract(item)
                self._bad_log.record(str(key), source_name(source), exc)
                continue
            self.stats.delivered += 1
            return item, msg
        return None

    async def _next(self, timeout: float | None = None) -> tuple[Any, Any]:
        timer = None
        try:
            while True:
                taken = self._take()
                if taken is not None:
                    return taken
                if self._closed:
                    raise StopAsyncIteration
                loop = asyncio.get_running_loop()
                waiter = self._waiter = loop.create_future()
                if timeout is not None and timer is None:  # a timer, not wait_for: no extra task per call
                    timer = loop.call_later(timeout, _expire, waiter)
                try:
                    await waiter
                finally:
                    self._waiter = None
        finally:
            if timer is not None:
                timer.cancel()

    def close(self) -> None:
        """Stop receiving; a consumer waiting in `async for` ends. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._on_close()
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    @property
    def closed(self) -> bool:
        return self._closed

    def __repr__(self) -> str:
        return f"<Subscription {self.key} {self.policy} {self.stats}>"
