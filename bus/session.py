"""The asyncio bus over zenoh: `async with open_bus(config, service="planner") as bus: ...`.

    await bus.publish(key, msg)                         encode + put (non-blocking; block=True for lossless)
    sub = bus.subscribe(key, MsgType, policy=Latest() | Queue(maxsize));  async for msg in sub: ...
    bus.serve(key, ReqType, handler)                    coroutine handler behind a queryable
    reply = await bus.request(key, req, ReplyType, timeout=2.0)   BusTimeout / RemoteError / BadMessage
    await bus.alive(); bus.watch_alive(); bus.declare_alive(name)  health (bus.health)

Zenoh rules (PLATFORM.md): zenoh callbacks only hand their item to the event loop (a bounded
bus.inbox.Staging, drained by one `loop.call_soon_threadsafe` per burst); decoding, handlers and replies
run in the loop; blocking zenoh calls (open, close) run in `asyncio.to_thread`; each query is dropped
after its reply. A request carries its timeout (selector parameter `mf_timeout`, seconds), so the
server cancels a handler whose caller has given up (bus.server). Never fork after opening a bus (start
processes with subprocess or multiprocessing "spawn").
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, TypeVar

import zenoh

from bus.config import BusConfig
from bus.errors import BusClosed, BusError, BusTimeout, ErrorKind, RemoteError
from bus.health import Health
from bus.inbox import BadInputLog, Inbox, Latest, Policy, Queue, Staging
from bus.keys import Keys
from bus.malloc import tune_for_large_payloads
from bus.messages import Message, encode, encoder
from bus.server import TIMEOUT_PARAMETER, Server, reply_value
from bus.shm import SHM_MIN_BYTES, SharedMemory
from bus.zcompat import callback

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Message)


def _extract(sample: zenoh.Sample) -> tuple[Any, bytes, Any]:
    """Key expression, payload and the sender's attachment (its service name), opened lazily by Inbox."""
    return sample.key_expr, sample.payload.to_bytes(), sample.attachment


def _payload_of(sample: zenoh.Sample) -> bytes:
    """The payload alone (the receive hot path; key and attachment cost about 0.2 us each to open)."""
    return sample.payload.to_bytes()


def _size_of(sample: zenoh.Sample) -> int:
    return len(sample.payload)


def _key_of(sample: zenoh.Sample) -> str:
    return str(sample.key_expr)


def _in_shm(sample: zenoh.Sample) -> bool:
    """Whether the payload arrived in shared memory (asked only of large ones: bus.shm.SHM_MIN_BYTES)."""
    return sample.payload.as_shm() is not None


def _zenoh_refuses(what: str, key: str, exc: Exception) -> BusError:
    return BusError(f"zenoh refuses to {what} {key!r}: {str(exc).split(' at /')[0]}")


class Bus:
    """One zenoh session of one service. Build it with `open_bus`; every method runs in its event loop."""

    def __init__(self, session: zenoh.Session, config: BusConfig, service: str,
                 loop: asyncio.AbstractEventLoop) -> None:
        self.config = config
        self.service = service
        self.keys = Keys(config.cell)
        self.bad_input = BadInputLog()
        self._session = session
        self._loop = loop
        # the attachment every put and request carries, converted to zenoh's type once, not per put
        self._source = zenoh.ZBytes(service.encode())
        self._publishers: dict[tuple[str, bool], zenoh.Publisher] = {}
        self._encode = encoder()  # encode with a Packer of the bus's own: publishing runs in its loop alone
        # large payloads to this host's processes through shared memory (bus.shm); None: the network only
        self.shm = SharedMemory(config.shm_pool_bytes) if config.shm_enabled() else None
        self._shm_min = self.shm.min_bytes if self.shm is not None else None
        self._subs: set[Inbox] = set()
        self._servers: set[Server] = set()
        self.health = Health(session, self.keys, loop)
        self._closed = False

    @property
    def bad_counts(self) -> dict[str, int]:
        """Bad payloads dropped so far, per key."""
        return dict(self.bad_input.counts)

    @property
    def drop_counts(self) -> dict[str, int]:
        """Messages dropped so far because a subscription's bounds were full, per key."""
        return dict(self.bad_input.drops)

    def _check_open(self) -> None:
        if self._closed:
            raise BusClosed(f"bus of {self.service} is closed")

    # -- publish/subscribe
    async def publish(self, key: str, msg: Message, *, block: bool = False) -> None:
        """Encode and send `msg` on `key`. block=True waits for room instead of dropping under congestion."""
        if self._closed:  # publish_nowait's body, inlined: this is every service's send hot path
            raise BusClosed(f"bus of {self.service} is closed")
        payload = self._encode(msg)
        publisher = self._publishers.get((key, block))
        if publisher is None or (self._shm_min is not None and len(payload) >= self._shm_min):
            self.put_raw(key, payload, block=block)  # a new key, or a payload for shared memory
            return
        try:  # put_raw's common path, inlined (a declared publisher, a payload for the network)
            publisher.put(payload, attachment=self._source)
        except zenoh.ZError as exc:
            raise _zenoh_refuses("publish on", key, exc) from exc

    def publish_nowait(self, key: str, msg: Message, *, block: bool = False) -> None:
        self._check_open()
        self.put_raw(key, self._encode(msg), block=block)

    def put_raw(self, key: str, payload: bytes, *, block: bool = False) -> None:
        """Send raw bytes (tools and tests; services publish typed messages). A payload of at least
        bus.shm.SHM_MIN_BYTES goes into this process's shared-memory pool when the session has one."""
        publisher = self._publishers.get((key, block))
        if publisher is None:
            self._check_open()
            try:
                publisher = self._session.declare_publisher(key, congestion_control=(
                    zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP))
            except zenoh.ZError as exc:
                raise _zenoh_refuses("publish on", key, exc) from exc
            self._publishers[(key, block)] = publisher
        if self._shm_min is not None and len(payload) >= self._shm_min:
            payload = self.shm.wrap(payload)
        try:
            publisher.put(payload, attachment=self._source)
        except zenoh.ZError as exc:
            raise _zenoh_refuses("publish on", key, exc) from exc

    def subscribe(self, key: str, msg_type: type[M] | None, policy: Policy = Queue()) -> Inbox[M]:
        """An async iterator of validated `msg_type` messages on `key` (wildcards allowed).

        `msg_type=None` yields (payload bytes, source) pairs undecoded (tools only).
        """
        self._check_open()
        loop = self._loop
        inbox: Inbox[M]
        zsub: list[Any] = []
        latest = isinstance(policy, Latest)
        staging = Staging(policy.max_keys if latest else policy.maxsize, policy.max_bytes, _key_of)

        def on_sample(sample: zenoh.Sample) -> None:
            # zenoh thread: hand over, nothing else. One wake-up per burst: while a drain is pending,
            # further samples only join the stage (saves a syscall and a loop pass each).
            size = len(sample.payload)
            if fused:  # the staged deque is the (typed Queue) inbox's own (bus.inbox.Inbox): arrivals count here
                stats = inbox.stats
                stats.received += 1
                if size >= SHM_MIN_BYTES and sample.payload.as_shm() is not None:
                    stats.shared += 1  # only large payloads can be in shared memory (bus.shm)
            if staging.put(sample, size):
                try:
                    loop.call_soon_threadsafe(drain)
                except RuntimeError:  # loop closed during shutdown
                    pass

        def on_close() -> None:
            self._subs.discard(inbox)
            with contextlib.suppress(Exception):
                zsub[0].undeclare()

        inbox = Inbox(key, msg_type, policy, _extract, self.bad_input, on_close, _payload_of, _size_of,
                      key_of=_key_of, shared_of=_in_shm, shared_min=SHM_MIN_BYTES, staging=staging)
        fused = inbox.owns_staging
        # the drain, in the loop's thread once per burst: the consumer woken (Latest and raw: items moved)
        drain = functools.partial(inbox.push_staged, staging)  # a C-level call, no Python frame of its own
        try:
            zsub.append(self._session.declare_subscriber(key, callback(on_sample)))
        except zenoh.ZError as exc:
            raise _zenoh_refuses("subscribe to", key, exc) from exc
        self._subs.add(inbox)
        return inbox

    # -- request/reply
    def serve(self, key: str, req_type: type[M], handler: Callable[[M], Awaitable[Message]], *,
              concurrency: int = 1, backlog: int = 8) -> Server:
        """Answer requests on `key` with `await handler(request)`, at most `concurrency` at once and
        `backlog` waiting (more are answered ErrorKind.BUSY); handler errors become ErrorReply."""
        self._check_open()
        server = Server(self._session, self._loop, key, req_type, handler, concurrency,
                        self.bad_input, lambda: self._servers.discard(server), backlog=backlog)
        self._servers.add(server)
        return server

    async def request(self, key: str, req: Message, reply_type: type[R], *, timeout: float = 2.0) -> R:
        """Send `req` to the queryable on `key` and return its validated reply.

        Raises BusTimeout (nobody answered within `timeout` s), RemoteError (the handler failed),
        BadMessage (the reply does not validate as `reply_type`).
        """
        sent = self._loop.time()
        reply = await self._get(key, encode(req), timeout)
        try:
            return _reply_value(key, reply, reply_type, timeout)
        except RemoteError as exc:
            if exc.kind == ErrorKind.CANCELLED and self._loop.time() - sent >= timeout:
                # the server gave up on us after our timeout: to the caller that is a timeout
                raise BusTimeout(f"no reply on {key} within {timeout} s (the handler ran past it)") from exc
            raise

    async def request_raw(self, key: str, payload: bytes, *, timeout: float = 2.0) -> tuple[bool, bytes]:
        """Send raw bytes as a request (tools and tests): (True, reply bytes) or (False, error bytes);
        BusTimeout when nobody answered."""
        reply = await self._get(key, bytes(payload), timeout)
        ok, err = reply.ok, reply.err
        if ok is None and err is not None and err.payload.to_bytes() == b"Timeout":
            raise BusTimeout(f"no reply on {key} within {timeout} s (the queryable did not answer in time)")
        return (True, ok.payload.to_bytes()) if ok is not None else (False, err.payload.to_bytes())

    async def _get(self, key: str, payload: bytes, timeout: float) -> zenoh.Reply:
        self._check_open()
        loop = self._loop
        future: asyncio.Future[Any] = loop.create_future()

        def settle(value: Any) -> None:
            if not future.done():
                future.set_result(value)

        def on_reply(reply: zenoh.Reply) -> None:  # zenoh thread
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(settle, reply)

        def on_done() -> None:  # zenoh thread: the query finished (all replies in, or timed out)
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(settle, None)

        try:
            selector = zenoh.Selector(key, {TIMEOUT_PARAMETER: f"{timeout:.6g}"})
            self._session.get(selector, callback(on_reply, on_done), payload=payload, timeout=timeout,
                              attachment=self._source)
        except zenoh.ZError as exc:
            raise _zenoh_refuses("send a request to", key, exc) from exc
        try:
            reply = await asyncio.wait_for(future, timeout + 1.0)
        except asyncio.TimeoutError:
            reply = None
        if reply is None:
            raise BusTimeout(f"no reply on {key} within {timeout} s (no queryable answered)")
        return reply

    # -- health
    def declare_alive(self, name: str | None = None):
        """Declare `name` (default: this service) alive until the token or the bus is closed."""
        self._check_open()
        return self.health.declare(name or self.service)

    async def alive(self, timeout: float = 1.0) -> set[str]:
        """Names of the services alive now in this cell."""
        self._check_open()
        return await self.health.alive(timeout)

    async def cells(self, service: str, timeout: float = 1.0) -> set[str]:
        """The cells (of every cell on this zenoh network) in which `service` is alive now."""
        self._check_open()
        return await self.health.cells(service, timeout)

    def routers(self) -> int:
        """How many zenoh routers this session has a transport to now (zenoh's own link state: a router
        that dies closes its TCP links at once). Unlike a liveliness query it needs no answer, so a loaded
        machine cannot make a live router look gone (services.protocol.trial)."""
        self._check_open()
        return len(list(self._session.info.routers_zid()))

    async def members(self, timeout: float = 1.0):
        """service -> the processes (bus.health.Incarnation: pid, zenoh id) holding its health tokens now."""
        self._check_open()
        return await self.health.members(timeout)

    def watch_alive(self):
        """Async iterator of (service, alive) changes, starting with those alive now."""
        self._check_open()
        return self.health.watch()

    # -- lifetime
    async def close(self) -> None:
        """Close every subscription, server, token and the session. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for inbox in list(self._subs):
            inbox.close()
        for server in list(self._servers):
            server.close()
        await self.health.aclose()
        for publisher in self._publishers.values():
            with contextlib.suppress(Exception):
                publisher.undeclare()
        self._publishers.clear()
        await asyncio.to_thread(self._session.close)
        if self.shm is not None:
            self.shm.close()

    @property
    def closed(self) -> bool:
        return self._closed


def _reply_value(key: str, reply: zenoh.Reply, reply_type: type[R], timeout: float) -> R:
    ok, err = reply.ok, reply.err
    if ok is None and err is not None and err.payload.to_bytes() == b"Timeout":  # zenoh's own query timeout
        raise BusTimeout(f"no reply on {key} within {timeout} s (the queryable did not answer in time)")
    return reply_value(key, ok.payload.to_bytes() if ok is not None else None,
                       err.payload.to_bytes() if err is not None else None, reply_type)


@contextlib.asynccontextmanager
async def open_bus(config: BusConfig | None = None, *, service: str, alive: bool = True) -> AsyncIterator[Bus]:
    """Open a bus session for `service` (config from the environment by default).

    With alive=True the service's health token `mf/<cell>/health/<service>/<pid>/<zid>` is declared at once; pass
    alive=False and call `bus.declare_alive()` when the service is ready, if readiness takes a while.
    """
    config = BusConfig.from_env() if config is None else config
    zconfig = config.to_zenoh(service)  # the service name is its identity where credentials are in use
    tune_for_large_payloads()  # once per process (bus.malloc): no page faults per large message
    try:
        session = await asyncio.to_thread(zenoh.open, zconfig)
    except Exception as exc:
        raise BusError(f"cannot open a zenoh session ({config.effective_mode()} mode, connect "
                       f"{list(config.connect)}, listen {list(config.listen)}): {exc}") from exc
    bus = Bus(session, config, service, asyncio.get_running_loop())
    try:
        if alive:
            bus.declare_alive()
        yield bus
    finally:
        await bus.close()


__all__ = ["Bus", "open_bus", "Latest", "Queue"]
