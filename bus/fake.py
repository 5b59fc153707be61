"""An in-memory bus with the zenoh bus's API, for testing service logic without zenoh.

    network = FakeNetwork()
    async with open_fake_bus(network, service="planner") as a, open_fake_bus(network, service="trial") as b:
        ...   # a and b talk as through a router: same encoding, validation, policies, errors, health

Messages go through the same encode/decode, Inbox policies, bad-input counting and request/reply error
mapping as the real bus; delivery is asynchronous (scheduled on the event loop), like a network. All buses
of one network must share one event loop. The contract tests (tests/bus/test_contract.py) run the same
assertions against this fake and against real zenoh sessions.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, TypeVar

from bus.config import BusConfig
from bus.errors import BusClosed, BusTimeout, ErrorKind
from bus.inbox import BadInputLog, Inbox, Latest, Policy, Queue
from bus.keys import Keys, check_expr
from bus.messages import Message, encode
from bus.ratelog import RateLimitedLog
from bus.server import decode_request, error_reply, log as server_log, reply_value, run_handler

M = TypeVar("M", bound=Message)


def matches(expr: str, key: str) -> bool:
    """Whether key expression `expr` (with `*` = one chunk, `**` = any chunks) matches the concrete `key`."""
    return _match(expr.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    return bool(chunks) and (head == "*" or head == chunks[0]) and _match(rest, chunks[1:])


class FakeNetwork:
    """What a router would know: subscriptions, queryables and health tokens of every fake bus."""

    def __init__(self) -> None:
        self.subs: list[tuple[str, Inbox, bool]] = []
        self.servers: list[FakeServer] = []
        self.tokens: dict[str, int] = {}
        self.watches: list[FakeWatch] = []
        self.published: list[tuple[str, bytes]] = []  # every payload put on the network, for assertions

    def deliver(self, key: str, payload: bytes, source: str) -> None:
        self.published.append((key, payload))
        loop = asyncio.get_running_loop()
        for expr, inbox, latest in list(self.subs):
            if matches(expr, key):
                loop.call_soon(inbox.push, (key, payload, source), key if latest else None)

    def token_change(self, service: str, delta: int) -> None:
        before = self.tokens.get(service, 0)
        after = before + delta
        self.tokens[service] = after
        if after == 0:
            del self.tokens[service]
        if (before == 0) != (after == 0):
            for watch in list(self.watches):
                watch.push((service, after > 0))


class FakeServer:
    """A fake queryable: the same request decoding, limits (busy beyond concurrency + backlog) and error
    replies as bus.server.Server; a caller's timeout cancels its handler (asyncio.wait_for)."""

    def __init__(self, network: FakeNetwork, key: str, req_type: type, handler, bad_input: BadInputLog,
                 concurrency: int = 1, backlog: int = 8) -> None:
        self.key, self.req_type, self.handler, self.bad_input = key, req_type, handler, bad_input
        self.handled = 0
        self.failed = 0
        self.busy = 0
        self.abandoned = 0
        self.in_flight = 0
        self.capacity = concurrency + backlog
        self.limiter = RateLimitedLog(server_log)
        self.limit = asyncio.Semaphore(concurrency)
        self._network = network
        network.servers.append(self)
        self._closed = False

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._network.servers.remove(self)


class FakeToken:
    def __init__(self, network: FakeNetwork, service: str) -> None:
        self.service = service
        self._network = network
        self._closed = False
        network.token_change(service, +1)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._network.token_change(self.service, -1)


class FakeWatch:
    """Health changes, starting with the services alive now (like the zenoh Watch)."""

    def __init__(self, network: FakeNetwork) -> None:
        self._network = network
        self._events: asyncio.Queue[tuple[str, bool]] = asyncio.Queue()
        self._closed = False
        for service in sorted(network.tokens):
            self._events.put_nowait((service, True))
        network.watches.append(self)

    def push(self, event: tuple[str, bool]) -> None:
        if not self._closed:
            self._events.put_nowait(event)

    def __aiter__(self) -> FakeWatch:
        return self

    async def __anext__(self) -> tuple[str, bool]:
        if self._closed and self._events.empty():
            raise StopAsyncIteration
        return await self._events.get()

    async def next(self, timeout: float | None = None) -> tuple[str, bool]:
        return await asyncio.wait_for(self.__anext__(), timeout)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._network.watches.remove(self)


class FakeBus:
    """The Bus API (bus.session.Bus) over a FakeNetwork."""

    def __init__(self, network: FakeNetwork, config: BusConfig, service: str) -> None:
        self.config = config
        self.service = service
        self.keys = Keys(config.cell)
        self.bad_input = BadInputLog()
        self._network = network
        self._owned: list[Any] = []
        self._closed = False

    @property
    def bad_counts(self) -> dict[str, int]:
        return dict(self.bad_input.counts)

    @property
    def drop_counts(self) -> dict[str, int]:
        return dict(self.bad_input.drops)

    def _check_open(self) -> None:
        if self._closed:
            raise BusClosed(f"bus of {self.service} is closed")

    async def publish(self, key: str, msg: Message, *, block: bool = False) -> None:
        self.publish_nowait(key, msg, block=block)

    def publish_nowait(self, key: str, msg: Message, *, block: bool = False) -> None:
        self._check_open()
        self.put_raw(key, encode(msg))

    def put_raw(self, key: str, payload: bytes, *, block: bool = False) -> None:
        self._check_open()
        check_expr(key)
        self._network.deliver(key, bytes(payload), self.service)

    def subscribe(self, key: str, msg_type: type[M] | None, policy: Policy = Queue()) -> Inbox[M]:
        self._check_open()
        check_expr(key)
        entry: list[Any] = []

        def on_close() -> None:
            with contextlib.suppress(ValueError):
                self._network.subs.remove(entry[0])

        inbox = Inbox(key, msg_type, policy, lambda item: item, self.bad_input, on_close)
        entry.append((key, inbox, isinstance(policy, Latest)))
        self._network.subs.append(entry[0])
        self._owned.append(inbox)
        return inbox

    def serve(self, key: str, req_type: type[M], handler: Callable[[M], Awaitable[Message]], *,
              concurrency: int = 1, backlog: int = 8) -> FakeServer:
        self._check_open()
        check_expr(key)
        server = FakeServer(self._network, key, req_type, handler, self.bad_input, concurrency, backlog)
        self._owned.append(server)
        return server

    async def request(self, key: str, req: Message, reply_type: type[M], *, timeout: float = 2.0) -> M:
        ok, reply = await self.request_raw(key, encode(req), timeout=timeout)
        return reply_value(key, reply if ok else None, None if ok else reply, reply_type)

    async def request_raw(self, key: str, payload: bytes, *, timeout: float = 2.0) -> tuple[bool, bytes]:
        self._check_open()
        check_expr(key)
        server = next((s for s in self._network.servers if matches(s.key, key)), None)
        if server is None:
            raise BusTimeout(f"no reply on {key} within {timeout} s (no queryable answered)")
        try:
            reply, ok = await asyncio.wait_for(_fake_respond(server, payload, self.service), timeout)
        except asyncio.TimeoutError:
            server.abandoned += 1
            raise BusTimeout(f"no reply on {key} within {timeout} s (the queryable did not answer in time)") from None
        return ok, reply

    def declare_alive(self, name: str | None = None) -> FakeToken:
        self._check_open()
        token = FakeToken(self._network, name or self.service)
        self._owned.append(token)
        return token

    async def alive(self, timeout: float = 1.0) -> set[str]:
        self._check_open()
        await asyncio.sleep(0)
        return set(self._network.tokens)

    def routers(self) -> int | None:
        """A fake network has no routers to count: None (the caller asks liveliness instead)."""
        self._check_open()
        return None

    async def cells(self, service: str, timeout: float = 1.0) -> set[str]:
        """A fake network is one cell: this bus's, when `service` is alive in it."""
        return {self.keys.cell} if service in await self.alive(timeout) else set()

    async def members(self, timeout: float = 1.0) -> dict:
        """Like Bus.members; a fake token names no process (pid 0, no zenoh id)."""
        from bus.health import Incarnation

        return {name: {Incarnation(name, 0, "")} for name in await self.alive(timeout)}

    def watch_alive(self) -> FakeWatch:
        self._check_open()
        watch = FakeWatch(self._network)
        self._owned.append(watch)
        return watch

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for resource in reversed(self._owned):
            resource.close()

    @property
    def closed(self) -> bool:
        return self._closed


async def _fake_respond(server: FakeServer, payload: bytes, source: str) -> tuple[bytes, bool]:
    """bus.server.Server's order: decode first (bad-request at once), busy beyond capacity, then run."""
    request, refusal = decode_request(server, payload, source)
    if refusal is not None:
        return refusal, False
    if server.in_flight >= server.capacity:
        server.busy += 1
        return error_reply(ErrorKind.BUSY, f"{server.key} has {server.in_flight} requests running or waiting "
                           "(its limit); try again later"), False
    server.in_flight += 1
    try:
        async with server.limit:
            return await run_handler(server, request, source)
    finally:
        server.in_flight -= 1


@contextlib.asynccontextmanager
async def open_fake_bus(network: FakeNetwork, *, service: str, alive: bool = True,
                        config: BusConfig | None = None) -> AsyncIterator[FakeBus]:
    """Like bus.session.open_bus, on an in-memory network."""
    bus = FakeBus(network, config or BusConfig(), service)
    try:
        if alive:
            bus.declare_alive()
        yield bus
    finally:
        await bus.close()
