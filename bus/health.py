"""Service health through zenoh liveliness tokens `mf/<cell>/health/<service>/<pid>/<zenoh id>`.

    token = health.declare("planner")      alive until token.close() or the process ends
    names = await health.alive()           services alive now (a liveliness query)
    found = await health.members()         service -> the Incarnations (pid, zenoh id) holding its tokens
    cells = await health.cells("trial")    the cells of the zenoh network in which a service is alive
    async for service, alive in health.watch(): ...   changes, starting with those alive now
    watch.incarnations("planner")          the Incarnations a watch sees now

A token names the process and the zenoh session that hold it, so health cannot be spoofed by name alone:
the launcher counts a service healthy only while a token carries the pid it started, and two tokens of
one name (a stray or hostile peer, a second copy) are a duplicate that `mirrorfield status` reports.
A token vanishes at once when its process is killed (the router sees the connection close) and after the
session lease (10 s by default) when a process freezes. Used by every service (through the bus) and by
the launcher (deploy/) to decide "healthy".
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import os
from typing import NamedTuple

import zenoh

from bus.errors import BusClosed
from bus.keys import HEALTH, ROOT, Keys
from bus.zcompat import callback


WATCH_SETTLE_S = 0.3


class Incarnation(NamedTuple):
    """One process's claim to be `service`: its pid and its zenoh session id (0 and "" for a bare-name token
    of an older peer)."""

    service: str
    pid: int
    zid: str


def parse_token(prefix: str, key: str) -> Incarnation | None:
    """The Incarnation a token key `<prefix><service>[/<pid>/<zid>]` names; None when it is not one."""
    if not key.startswith(prefix):
        return None
    parts = key[len(prefix):].split("/")
    if len(parts) == 1 and parts[0]:
        return Incarnation(parts[0], 0, "")
    if len(parts) == 3 and parts[0] and parts[1].isdigit():
        return Incarnation(parts[0], int(parts[1]), parts[2])
    return None


def duplicates(members: dict[str, set[Incarnation]]) -> dict[str, set[Incarnation]]:
    """The services held by more than one process."""
    return {name: found for name, found in members.items() if len(found) > 1}


class Token:
    """One declared liveliness token; close() (idempotent) withdraws it."""

    def __init__(self, token: zenoh.LivelinessToken, service: str, on_close) -> None:
        self.service = service
        self._token = token
        self._on_close = on_close
        self._closed = False

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._on_close(self)
        with contextlib.suppress(Exception):
            self._token.undeclare()


class Watch:
    """Async iterator of (service, alive) health changes; close() (idempotent) stops it."""

    def __init__(self, health: Health) -> None:
        self._events: collections.deque[tuple[str, bool]] = collections.deque()
        # tokens seen per service; zenoh may report a token twice (history + live): emit changes only
        self._tokens: dict[str, set[Incarnation]] = {}
        self._waiter: asyncio.Future | None = None
        self._closed = False
        self._health = health
        self.on_token = None  # called (in the loop) at every token change, a second one of a name included
        loop = health._loop

        def on_sample(sample: zenoh.Sample) -> None:  # zenoh thread
            alive = sample.kind == zenoh.SampleKind.PUT
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._push, str(sample.key_expr), alive)

        self._sub = health._session.liveliness().declare_subscriber(
            health._keys.health_all, callback(on_sample), history=True)

    def incarnations(self, service: str) -> set[Incarnation]:
        """The processes holding `service`'s tokens now (as far as this watch has seen)."""
        return set(self._tokens.get(service, ()))

    @property
    def members(self) -> dict[str, set[Incarnation]]:
        return {name: set(found) for name, found in self._tokens.items() if found}

    def _push(self, key: str, alive: bool) -> None:
        inc = parse_token(self._health._prefix, key)
        if self._closed or inc is None:
            return
        found = self._tokens.setdefault(inc.service, set())
        was, before = bool(found), len(found)
        (found.add if alive else found.discard)(inc)
        if len(found) != before and self.on_token is not None:
            self.on_token()
        if bool(found) == was:
            return  # another token of a service already alive (or one of several gone): no change of name
        self._events.append((inc.service, bool(found)))
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    def __aiter__(self) -> Watch:
        return self

    async def __anext__(self) -> tuple[str, bool]:
        while not self._events:
            if self._closed:
                raise StopAsyncIteration
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        return self._events.popleft()

    async def next(self, timeout: float | None = None) -> tuple[str, bool]:
        return await asyncio.wait_for(self.__anext__(), timeout)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._health._watches.discard(self)
        with contextlib.suppress(Exception):
            self._sub.undeclare()
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)


class Health:
    """Health operations on one zenoh session (a bus owns one: `bus.health`)."""

    def __init__(self, session: zenoh.Session, keys: Keys, loop: asyncio.AbstractEventLoop) -> None:
        self._session = session
        self._keys = keys
        self._loop = loop
        self._prefix = keys.health("x")[:-1]  # "mf/<cell>/health/"
        self._tokens: set[Token] = set()
        self._watches: set[Watch] = set()
        self._closed = False
        self._quiet_after = 0.0  # loop time before which a liveliness get may see partial state

    @property
    def incarnation(self) -> Incarnation:
        """This process and session, as its tokens name them (service left empty)."""
        return Incarnation("", os.getpid(), str(self._session.info.zid()))

    def declare(self, service: str) -> Token:
        if self._closed:
            raise BusClosed("health of a closed bus")
        me = self.incarnation
        token = Token(self._session.liveliness().declare_token(self._keys.health_token(service, me.pid, me.zid)),
                      service, self._tokens.discard)
        self._tokens.add(token)
        return token

    async def alive(self, timeout: float = 1.0) -> set[str]:
        """Services with a token in this cell now; waits at most `timeout` s for the answers."""
        return set(await self.members(timeout))

    async def members(self, timeout: float = 1.0) -> dict[str, set[Incarnation]]:
        """service -> the processes (Incarnations) holding its tokens now; at most `timeout` s."""
        found: dict[str, set[Incarnation]] = {}
        for key in await self._tokens_at(self._keys.health_all, timeout):
            inc = parse_token(self._prefix, key)
            if inc is not None:
                found.setdefault(inc.service, set()).add(inc)
        return found

    async def cells(self, service: str, timeout: float = 1.0) -> set[str]:
        """The cells in which `service` holds a token now (every cell sharing this zenoh network)."""
        keys = await self._tokens_at(f"{ROOT}/*/{HEALTH}/{service}/**", timeout)
        return {key.split("/")[1] for key in keys}

    async def _tokens_at(self, expr: str, timeout: float) -> set[str]:
        """The liveliness token keys matching `expr` now; at most `timeout` s."""
        if self._closed:
            raise BusClosed("health of a closed bus")
        loop = self._loop
        wait = self._quiet_after - loop.time()
        if wait > 0:
            await asyncio.sleep(wait)
        keys: set[str] = set()
        done = loop.create_future()

        def add(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                keys.add(str(reply.ok.key_expr))

        def on_reply(reply: zenoh.Reply) -> None:  # zenoh thread
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(add, reply)

        def on_done() -> None:  # zenoh thread
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(lambda: done.done() or done.set_result(None))

        self._session.liveliness().get(expr, callback(on_reply, on_done), timeout=timeout)
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(done, timeout + 1.0)
        await asyncio.sleep(0)  # replies queued before `done` have run
        return keys

    def watch(self) -> Watch:
        if self._closed:
            raise BusClosed("health of a closed bus")
        watch = Watch(self)
        self._watches.add(watch)
        # Measured with zenoh 1.10: for some tens of ms after a liveliness subscriber is declared, a
        # liveliness get from the same session can miss tokens. alive() waits this window out.
        self._quiet_after = self._loop.time() + WATCH_SETTLE_S
        return watch

    async def aclose(self) -> None:
        self._closed = True
        for watch in list(self._watches):
            watch.close()
        for token in list(self._tokens):
            token.close()
