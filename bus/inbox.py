"""Subscription buffering shared by the zenoh bus and the fake: delivery policy, decoding, bad-input counting.

Two visibly different policies (STYLE.md habit 5):
    Latest()        keep only the newest message per key; older undelivered ones are skipped and counted
                    in `stats.skipped` (camera frames, state streams: a slow consumer sees fresh data).
    Queue(maxsize)  every message, in order, in a bounded queue; if the consumer falls `maxsize` behind,
                    the oldest is dropped, counted in `stats.overflowed` and logged (events, decisions).

Both are bounded in bytes as well as in count (`max_bytes` of undelivered payloads; Latest also holds at
most `max_keys` keys of a wildcard, a peer choosing the keys): beyond a bound the oldest undelivered
message goes, counted in `stats.overflowed` and per key in the bus's `drop_counts`. The hand-off from
zenoh's thread to the loop (`Staging`) has the same bounds. A typed Queue subscription of the zenoh bus
takes its messages from the hand-off's deque itself (one queue: zenoh's thread appends, the consumer pops,
the drain only wakes it; no move per message), so it holds at most its bounds; a Latest or raw one has
its items moved into the inbox once per burst, so a loop that is busy for a while holds at most twice them. When an inbox that held more than TRIM_AFTER_BYTES or TRIM_AFTER_ITEMS (or skipped or shed that much, or
whose hand-off overflowed) drains, freed memory goes back to the system (bus.malloc.trim), so a flood
leaves no lasting footprint.

`consume(inbox, handler)` runs a handler per message and survives its exceptions (counted in
`stats.failed`, logged through a rate limit): a service's consumer loops use it.

Messages are decoded in the consumer's task when it takes them (a skipped frame is never decoded). A bad
payload is counted (per subscription in `stats.bad`, per key in the bus's `bad_counts`), logged through a
rate limit with bounded memory (bus.ratelog: the key and the source are the sender's choice) and dropped;
iteration continues with the next message.
"""

from __future__ import annotations

import asyncio
import collections
import inspect
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from bus import malloc
from bus.errors import BadMessage, BusError
from bus.messages import Message, decode, decoder
from bus.ratelog import BoundedCounter, RateLimitedLog

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)

# (raw item) -> (key, payload bytes, source); the backend knows how to open its own items. Key and source
# may be backend objects (zenoh KeyExpr, ZBytes attachment): they are turned into text only when needed.
Extract = Callable[[Any], tuple[Any, bytes, Any]]
# (raw item) -> payload bytes: the hot path's accessor, when the backend can open the payload alone (the key
# and source are then extracted only for a bad payload, items() or a raw subscription).
PayloadOf = Callable[[Any], bytes]
# (raw item) -> payload size in bytes, for the byte bounds
SizeOf = Callable[[Any], int]

DEFAULT_MAX_BYTES = 16 * 1024 * 1024  # undelivered payload bytes per subscription: about 50 frames
# of 640 x 480 PNG (2.5 s of stereo at 10 fps); an unpaced twin waits for acknowledgements (2 frames ahead), so
# only a flood fills it
DEFAULT_MAX_KEYS = 1024  # keys a Latest() subscription keeps a newest message for (a wildcard's keys)
TRIM_AFTER_BYTES = 8 * 1024 * 1024  # an inbox that held this much trims the heap once it is empty again
TRIM_AFTER_ITEMS = 1000  # ... or this many messages (a consumer that keeps up holds a few)


def source_name(source: Any) -> str:
    """The sending service's name from a source as extracted (str, bytes-like with to_bytes(), or None)."""
    if source is None:
        return "unknown source"
    if isinstance(source, str):
        return source
    return source.to_bytes().decode("utf-8", "replace")


def _positive(owner: str, name: str, value: Any) -> None:
    if type(value) is not int or value < 1:
        raise BusError(f"{owner}.{name} must be a positive int, got {value!r}")


@dataclass(frozen=True)
class Latest:
    """Latest-wins per key: a slow consumer skips stale messages (counted as skipped); at most `max_keys`
    keys and `max_bytes` undelivered (the oldest key's message goes first, counted as overflowed)."""

    max_keys: int = DEFAULT_MAX_KEYS
    max_bytes: int = DEFAULT_MAX_BYTES

    def __post_init__(self) -> None:
        _positive("Latest", "max_keys", self.max_keys)
        _positive("Latest", "max_bytes", self.max_bytes)


@dataclass(frozen=True)
class Queue:
    """Lossless up to `maxsize` undelivered messages and `max_bytes` of payload; beyond either the oldest
    are dropped and counted."""

    maxsize: int = 1000
    max_bytes: int = DEFAULT_MAX_BYTES

    def __post_init__(self) -> None:
        _positive("Queue", "maxsize", self.maxsize)
        _positive("Queue", "max_bytes", self.max_bytes)


Policy = Latest | Queue


@dataclass
class Stats:
    """Counters of one subscription; none of them is ever reset."""

    received: int = 0    # arrived from the network
    delivered: int = 0   # handed to the consumer (decoded and valid)
    bad: int = 0         # failed to decode or validate, dropped
    skipped: int = 0     # Latest: replaced by a newer message before delivery
    overflowed: int = 0  # dropped because the inbox (or its hand-off) was over its bounds
    failed: int = 0      # consume(): the handler raised on it
    shared: int = 0      # arrived through zenoh shared memory (bus.shm; zenoh buses, large payloads)


class BadInputLog:
    """What a bus dropped, per key: bad payloads (`counts`) and messages over an inbox's bounds (`drops`);
    bad payloads are logged through a rate limit (each (key, source) at most once a minute, at most 10
    lines at once and one per 5 s after). Memory is bounded: at most 1024 keys are counted by name."""

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self.counts = BoundedCounter()
        self.drops = BoundedCounter()
        self.limiter = RateLimitedLog(logger or log)

    def record(self, key: str, source: str, error: Exception) -> None:
        self.counts.add(key)
        self.limiter.warn((key, source), "dropped a bad message on %s from %s: %s (bad messages are counted "
                          "per key; this warning is rate-limited)", key, source, error)

    def dropped(self, key: str, n: int = 1) -> None:
        self.drops.add(key, n)


class Staging:
    """The hand-off from zenoh's callback thread to the event loop, bounded like the inbox it feeds: at
    most `max_items` and `max_bytes`; beyond them the oldest staged item goes (counted per key by the
    inbox at the next drain). `put` runs in zenoh's thread (one per subscription: a single producer),
    `take` in the loop's (a single consumer).

    The common path takes no lock (a lock, a fresh deque and a dict per drain cost a small round trip
    about 15% in `bench bus`): the deque's append and popleft are atomic under the GIL, and each byte
    counter has one writer (put and shed bytes the producer, taken bytes the consumer), so the bytes
    staged are `put - shed - taken`. A consumer's pop is counted a moment after it leaves the deque, so
    the producer may see one item too many and shed early, never late: both bounds always hold. The lock
    guards only the per-key drop counts (the rare path). `_pending` says a drain is scheduled and has not
    started: put reads it after appending and take clears it before popping, so every item is taken by
    a drain that is already scheduled or by the one its put schedules."""

    def __init__(self, max_items: int, max_bytes: int, key_of: Callable[[Any], str]) -> None:
        self.max_items, self.max_bytes = max_items, max_bytes
        self._key_of = key_of
        self._items: collections.deque[tuple[Any, int]] = collections.deque()
        self._pending = False
        self._put_bytes = 0  # producer only
        self._shed_bytes = 0  # producer only
        self._taken_bytes = 0  # consumer only
        self._lock = threading.Lock()  # guards _dropped
        self._dropped = BoundedCounter(64)

    def put(self, item: Any, size: int) -> bool:
        """Stage one item; True when no drain is pending (the caller schedules one)."""
        items = self._items
        items.append((item, size))
        self._put_bytes += size
        if len(items) > self.max_items or self._put_bytes - self._shed_bytes - self._taken_bytes > self.max_bytes:
            self._shed()
        if self._pending:
            return False
        self._pending = True
        return True

    def _shed(self) -> None:
        items = self._items
        with self._lock:
            while len(items) > self.max_items or \
                    self._put_bytes - self._shed_bytes - self._taken_bytes > self.max_bytes:
                try:
                    old, old_size = items.popleft()
                except IndexError:  # the consumer took the rest meanwhile
                    break
                self._shed_bytes += old_size
                self._dropped.add(self._key_of(old))

    def take(self) -> tuple[list[tuple[Any, int]], dict[str, int]]:
        """Everything staged, and the drops (per key) since the last take."""
        self._pending = False  # first: an item put from now on schedules another drain
        items = self._items
        out = []
        while items:
            try:
                entry = items.popleft()
            except IndexError:  # the producer shed the rest meanwhile
                break
            self._taken_bytes += entry[1]
            out.append(entry)
        return out, self.take_drops()

    def take_drops(self) -> dict[str, int]:
        """The drops (per key) since the last take (consumer side)."""
        if not self._dropped:
            return {}
        with self._lock:
            dropped = dict(self._dropped)
            self._dropped.clear()
        return dropped


_handler_log = RateLimitedLog(log)


async def consume(inbox: Inbox, handler: Callable[..., Any], *, items: bool = False) -> None:
    """Call `handler(msg)` (awaited if it returns an awaitable) for every message of `inbox` until it is
    closed; with items=True `handler(key, msg)` for each of `inbox.items()` (wildcards, raw payloads). An
    exception from the handler is counted in `inbox.stats.failed`, logged through a rate limit and the next
    message is handled: one message a service cannot handle never ends its task group."""
    source = inbox.items() if items else _single(inbox)
    async for key, msg in source:
        try:
            result = handler(key, msg) if items else handler(msg)
            if inspect.isawaitable(result):
                await result
        except Exception as exc:  # noqa: BLE001 - the service goes on with the next message
            inbox.stats.failed += 1
            _handler_log.warn((inbox.key, type(exc).__name__), "subscription %s: the handler failed on a %s "
                              "(%d so far): %s: %s", inbox.key, type(msg).__name__, inbox.stats.failed,
                              type(exc).__name__, str(exc)[:300])


def decode_item(key: str, raw: tuple[bytes, str], msg_type: type[M] | None, bad_input: BadInputLog) -> M | None:
    """One raw (payload, source) item of an undecoded wildcard subscription (`subscribe(key, None)`,
    `items()`) as a `msg_type` message; None when `msg_type` is None (a key the caller does not handle)
    or the payload is bad (then counted and logged through `bad_input`, like a typed subscription's).
    Services subscribe undecoded to keep several types in one ordered stream (cognition, tracking)."""
    if msg_type is None:
        return None
    payload, source = raw
    try:
        return decode(msg_type, payload)
    except BadMessage as exc:
        bad_input.record(key, source, exc)
        return None


async def _single(inbox: Inbox):
    async for msg in inbox:
        yield None, msg


def _expire(waiter: asyncio.Future) -> None:
    if not waiter.done():
        waiter.set_exception(asyncio.TimeoutError("no message within the timeout"))


class Inbox(Generic[M]):
    """The consumer side of one subscription: an async iterator of decoded messages (or raw payloads)."""

    def __init__(self, key: str, msg_type: type[M] | None, policy: Policy, extract: Extract,
                 bad_log: BadInputLog, on_close: Callable[[], None], payload_of: PayloadOf | None = None,
                 size_of: SizeOf | None = None, key_of: Callable[[Any], str] | None = None,
                 shared_of: Callable[[Any], bool] | None = None, shared_min: int = 0,
                 staging: Staging | None = None) -> None:
        if not isinstance(policy, (Latest, Queue)):
            raise BusError(f"policy must be Latest() or Queue(maxsize), got {policy!r}")
        self.key = key
        self.msg_type = msg_type
        self.policy = policy
        self.stats = Stats()
        self._extract = extract
        self._payload_of = payload_of if msg_type is not None else None
        self._decode = decoder(msg_type) if msg_type is not None else None  # compiled once per type
        self._bad_log = bad_log
        self._on_close = on_close
        if size_of is None:
            size_of = ((lambda item: len(payload_of(item))) if payload_of is not None
                       else (lambda item: len(extract(item)[1])))
        self._size_of = size_of
        self._latest = isinstance(policy, Latest)
        self._maxsize = policy.max_keys if self._latest else policy.maxsize
        self.max_bytes = policy.max_bytes
        self._items: collections.deque[tuple[Any, int]] = collections.deque()
        self._slots: dict[str, tuple[Any, int]] = {}  # Latest: key -> (newest item, its size)
        self._bytes = 0  # payload bytes waiting
        # the flood footprint since the inbox was last empty: the most bytes waiting, plus every byte skipped
        # (Latest) or shed; a Latest inbox holds one frame per key, so under a flood of large frames only the
        # skipped ones show what went through zenoh's and the hand-off's buffers (freed, not yet trimmed)
        self._held = 0
        self._waiter: asyncio.Future[None] | None = None
        self._closed = False
        # push_staged (the zenoh bus's drain): the concrete key of a raw item (Latest needs it; a key without
        # wildcards is every sample's key, so it is not opened per message) and whether one of at least
        # `shared_min` bytes arrived through shared memory (stats.shared; small payloads never do)
        self._key_of = key_of if self._latest and "*" in key else None
        self._shared_of = shared_of
        self._shared_min = shared_min if shared_of is not None else float("inf")
        # A typed Queue with a Staging (the zenoh bus): the staged deque *is* the queue. zenoh's thread appends to it
        # (bounded there, oldest shed, stats.received and stats.shared counted there: their only writer) and
        # the consumer takes from it directly, so a message is moved once, not twice; the drain only wakes
        # the consumer and folds the staged drops in. Latest keeps its slots (one per key) and moves items.
        # (typed subscriptions only; raw ones, for tools, have items moved like Latest)
        self._staging = staging if staging is not None and not self._latest and self._payload_of else None
        self.owns_staging = self._staging is not None  # then the backend counts received and shared
        if self._staging is not None:
            self._items = self._staging._items
            self._take = self._take_staged  # no branch per message

    # -- producer side, called in the event loop's thread only
    def push(self, item: Any, key: str | None = None, size: int | None = None) -> None:
        """Add one raw item (Latest needs its concrete key; `size` its payload bytes, measured if None)."""
        if self._closed:
            return
        self.stats.received += 1
        if size is None:
            size = self._size_of(item)
        if self._staging is not None:  # (tools and tests only: the zenoh bus stages from its thread)
            if self._staging.put(item, size):
                self.push_staged(self._staging)
            return
        if self._latest:
            store: Any = self._slots
            old = store.pop(key, None)
            if old is not None:
                self.stats.skipped += 1  # re-inserted below: delivery order follows arrival of the newest
                self._bytes -= old[1]
                self._held += old[1]  # a skipped message was a backlog too (its buffers are freed memory now)
            store[key] = (item, size)
        else:
            store = self._items
            store.append((item, size))
        self._bytes += size
        if self._bytes > self.max_bytes or len(store) > self._maxsize:
            self._shed()
        if self._bytes > self._held:
            self._held = self._bytes
        if len(store) >= TRIM_AFTER_ITEMS and self._held < TRIM_AFTER_BYTES:
            self._held = TRIM_AFTER_BYTES  # a backlog of many small messages is a flood too
        waiter = self._waiter
        if waiter is not None:
            self._waiter = None  # the consumer parks on a fresh one next time
            if not waiter.done():
                waiter.set_result(None)

    def push_staged(self, staging: Staging) -> None:
        """Move everything `staging` holds into the inbox (the zenoh bus's drain, in the loop's thread, once
        per burst): the same as `dropped(drops)` and `push(item, key, size)` for each staged item in turn,
        with the consumer woken once, the key given by `key_of` (the subscription's own key unless it has
        wildcards) and stats.shared counted through `shared_of` for payloads of at least `shared_min` bytes.
        One loop without a call per message: this is every subscription's receive path."""
        if staging is self._staging:  # the staged deque is the queue: nothing to move
            staging._pending = False  # first: an item put from now on schedules another drain
            if staging._dropped:
                self.dropped(staging.take_drops())
            # push's footprint bookkeeping, once per burst: the bytes and items waiting now
            waiting = staging._put_bytes - staging._shed_bytes - staging._taken_bytes
            if waiting > self._held:
                self._held = waiting
            if len(self._items) >= TRIM_AFTER_ITEMS and self._held < TRIM_AFTER_BYTES:
                self._held = TRIM_AFTER_BYTES  # a backlog of many small messages is a flood too
            waiter = self._waiter
            if waiter is not None:
                self._waiter = None
                if not waiter.done():
                    waiter.set_result(None)
            return
        entries, drops = staging.take()  # from now on a new item schedules another drain
        if drops:
            self.dropped(drops)
        if self._closed or not entries:
            return
        stats = self.stats
        stats.received += len(entries)
        shared_of, shared_min, max_bytes, maxsize = self._shared_of, self._shared_min, self.max_bytes, self._maxsize
        if self._latest:
            slots, key_of, key = self._slots, self._key_of, self.key
            for entry in entries:
                item, size = entry
                if size >= shared_min and shared_of(item):
                    stats.shared += 1
                k = key if key_of is None else key_of(item)
                old = slots.pop(k, None)
                if old is not None:
                    stats.skipped += 1
                    self._bytes -= old[1]
                    self._held += old[1]
                slots[k] = entry
                self._bytes += size
                if self._bytes > max_bytes or len(slots) > maxsize:
                    self._shed()
                if self._bytes > self._held:
                    self._held = self._bytes
        else:
            store = self._items
            for entry in entries:
                size = entry[1]
                if size >= shared_min and shared_of(entry[0]):
                    stats.shared += 1
                store.append(entry)
                self._bytes += size
                if self._bytes > max_bytes or len(store) > maxsize:
                    self._shed()
                if self._bytes > self._held:
                    self._held = self._bytes
                if len(store) >= TRIM_AFTER_ITEMS and self._held < TRIM_AFTER_BYTES:
                    self._held = TRIM_AFTER_BYTES
        waiter = self._waiter
        if waiter is not None:
            self._waiter = None
            if not waiter.done():
                waiter.set_result(None)

    def dropped(self, counts: dict[str, int]) -> None:
        """Items dropped before they reached this inbox (by its Staging), per key."""
        for key, n in counts.items():
            if self._staging is None:  # staged: zenoh's thread counted them when they arrived
                self.stats.received += n
            self._count_drop(key, n)
        self._held = max(self._held, TRIM_AFTER_BYTES)  # the hand-off overflowed: a flood, trim once drained

    def _shed(self) -> None:
        """Drop the oldest undelivered items until both bounds hold (the newest item always stays unless it
        alone exceeds max_bytes)."""
        store = self._slots if self._latest else None
        while self._bytes > self.max_bytes or len(store if store is not None else self._items) > self._maxsize:
            if store is not None:
                if not store:
                    break
                oldest = next(iter(store))
                item, size = store.pop(oldest)
            else:
                if not self._items:
                    break
                item, size = self._items.popleft()
            self._bytes -= size
            self._held += size  # shed under a flood: its footprint counts towards the trim
            self._count_drop(str(self._extract(item)[0]))

    def _count_drop(self, key: str, n: int = 1) -> None:
        before = self.stats.overflowed
        self.stats.overflowed += n
        self._bad_log.dropped(key, n)
        if before.bit_length() != self.stats.overflowed.bit_length():  # the 1st, 2nd, 4th, 8th, ... drop
            log.warning("subscription %s: consumer is behind (bounds: %d messages, %d B waiting); dropped %d "
                        "oldest so far", self.key, self._maxsize, self.max_bytes, self.stats.overflowed)

    # -- consumer side
    # The hot path: a message already waiting is taken without awaiting anything; otherwise the consumer
    # parks on one future that the producer's push() resolves (no extra task, no timer unless asked).
    def __aiter__(self) -> Inbox[M]:
        return self

    async def __anext__(self) -> M:
        staging = self._staging
        while True:
            items = self._items
            if staging is not None:  # _take_staged, inlined: every message of a typed zenoh Queue
                while items:
                    try:
                        item, size = items.popleft()
                    except IndexError:  # shed meanwhile (counted at the next drain)
                        break
                    staging._taken_bytes += size
                    if not items and self._held >= TRIM_AFTER_BYTES:
                        self._held = 0
                        malloc.trim_soon()  # the flood is over: give its memory back
                    try:
                        msg = self._decode(self._payload_of(item))
                    except BadMessage as exc:
                        self._bad(item, exc)
                        continue
                    self.stats.delivered += 1
                    return msg
            elif self._slots or items:
                taken = self._take()
                if taken is not None:
                    return taken[1]
            if self._closed:
                raise StopAsyncIteration
            self._waiter = asyncio.get_running_loop().create_future()
            await self._waiter  # whoever wakes it (push, push_staged, close) clears self._waiter first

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

    def _take(self) -> tuple[Any, Any] | None:
        """(raw item, message) of the first valid item waiting, or None when none is left (bad ones are
        counted and dropped). The key and source are opened only where needed (bad input, items())."""
        payload_of = self._payload_of
        while self._slots or self._items:
            if self._latest:  # _pop(), inlined for the hot path
                item, size = self._slots.pop(next(iter(self._slots)))
            else:
                item, size = self._items.popleft()
            self._bytes -= size
            if not self._bytes and self._held >= TRIM_AFTER_BYTES and not (self._slots or self._items):
                self._held = 0
                malloc.trim_soon()  # the flood is over: give its memory back
            if payload_of is None:
                _, payload, source = self._extract(item)
                if self.msg_type is None:
                    self.stats.delivered += 1
                    return item, (payload, source_name(source))
            else:
                payload = payload_of(item)
            try:
                msg = self._decode(payload)
            except BadMessage as exc:
                self.stats.bad += 1
                key, _, source = self._extract(item)
                self._bad_log.record(str(key), source_name(source), exc)
                continue
            self.stats.delivered += 1
            return item, msg
        return None

    def _take_staged(self) -> tuple[Any, Any] | None:
        """_take of a typed Queue inbox over a Staging (the zenoh bus's subscriptions; see __init__, which
        installs it as self._take): the staged deque is popped directly, its bytes counted as taken there
        (zenoh's thread may shed from its left meanwhile)."""
        items, staging, payload_of, decode = self._items, self._staging, self._payload_of, self._decode
        while items:
            try:
                item, size = items.popleft()
            except IndexError:  # shed meanwhile (counted at the next drain)
                return None
            staging._taken_bytes += size
            if not items and self._held >= TRIM_AFTER_BYTES:
                self._held = 0
                malloc.trim_soon()  # the flood is over: give its memory back
            try:
                msg = decode(payload_of(item))
            except BadMessage as exc:
                self._bad(item, exc)
                continue
            self.stats.delivered += 1
            return item, msg
        return None

    def _bad(self, item: Any, exc: BadMessage) -> None:
        """Count and log (rate-limited) one bad payload; the caller goes on with the next item."""
        self.stats.bad += 1
        key, _, source = self._extract(item)
        self._bad_log.record(str(key), source_name(source), exc)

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
        if waiter is not None:
            self._waiter = None
            if not waiter.done():
                waiter.set_result(None)

    @property
    def closed(self) -> bool:
        return self._closed

    def __repr__(self) -> str:
        return f"<Subscription {self.key} {self.policy} {self.stats}>"
