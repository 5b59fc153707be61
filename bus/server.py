"""A coroutine handler behind a zenoh queryable: every query is answered, with its reply or an ErrorReply.

Each query is handed from zenoh's thread to the event loop and decoded at once: a request that does not
decode or validate is answered ErrorKind.BAD_REQUEST without waiting behind running handlers. A valid one
runs in its own task, at most `concurrency` at a time in arrival order, with at most `backlog` more
waiting; beyond that it is answered ErrorKind.BUSY at once (never left to time out). A request carries
its caller's timeout (selector parameter `mf_timeout`): when it has passed (plus `give_up_grace`), the
caller has given up and its handler is cancelled (answered CANCELLED, counted in `abandoned`). A failing handler is answered with
`kind_of(exc)` (bus.errors: INTERNAL unless the exception declares its kind), logged through a rate limit,
and the server keeps serving; nothing a handler raises reaches the service's task group. Each query is
dropped right after its answer so the caller never waits for its timeout.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Awaitable, Callable
from typing import Any

import zenoh

from bus.errors import BadMessage, BusError, ErrorKind, RemoteError, kind_of
from bus.inbox import BadInputLog
from bus.messages import ErrorReply, Message, decode, encode
from bus.ratelog import RateLimitedLog
from bus.validate import bounded_repr
from bus.zcompat import callback

log = logging.getLogger(__name__)
TIMEOUT_PARAMETER = "mf_timeout"  # the caller's timeout in seconds, as a selector parameter of its get
MAX_MESSAGE_CHARS = 2000  # of an ErrorReply's message (ErrorReply caps it at 4000)


def error_reply(kind: ErrorKind, message: str, error: str = "") -> bytes:
    """An encoded ErrorReply (the message cut to MAX_MESSAGE_CHARS)."""
    return encode(ErrorReply(kind=ErrorKind(kind).value, message=message[:MAX_MESSAGE_CHARS], error=error[:64]))


def decode_request(server, payload: bytes, source: str) -> tuple[Message | None, bytes | None]:
    """(request, None) or (None, encoded BAD_REQUEST ErrorReply); counts and logs a bad one."""
    try:
        return decode(server.req_type, payload), None
    except BadMessage as exc:
        server.bad_input.record(server.key, source, exc)
        server.failed += 1
        return None, error_reply(ErrorKind.BAD_REQUEST, str(exc), "BadMessage")


async def run_handler(server, request: Message, source: str) -> tuple[bytes, bool]:
    """Run the handler on a decoded request: (encoded reply, True) or (encoded ErrorReply, False). Never
    raises except on cancellation."""
    try:
        reply = await server.handler(request)
        if not isinstance(reply, Message):
            raise TypeError(f"handler returned {type(reply).__name__}, not a Message")
        encoded = encode(reply)
    except Exception as exc:  # noqa: BLE001 - every failure is answered; the server keeps serving
        server.failed += 1
        kind = kind_of(exc)
        text = _exception_text(exc)
        server.limiter.warn((server.key, type(exc).__name__), "server %s: handler failed on a request from %s "
                            "(%s): %s: %s", server.key, source, kind, type(exc).__name__, text[:300])
        return error_reply(kind, text, type(exc).__name__), False
    server.handled += 1
    return encoded, True


def _exception_text(exc: BaseException) -> str:
    try:
        return str(exc)[:MAX_MESSAGE_CHARS]
    except Exception:  # noqa: BLE001 - an exception whose str() fails
        return bounded_repr(exc)


async def respond(server, payload: bytes, source: str) -> tuple[bytes, bool]:
    """Decode a request for `server` (its key, req_type, handler, counters), run the handler, and return
    (encoded reply, True) or (encoded ErrorReply, False). Never raises except on cancellation."""
    request, refusal = decode_request(server, payload, source)
    if refusal is not None:
        return refusal, False
    return await run_handler(server, request, source)


def reply_value(key: str, ok: bytes | None, err: bytes | None, reply_type: type) -> Any:
    """The requester's side: a validated reply, or RemoteError from an error reply."""
    if ok is not None:
        try:
            return decode(reply_type, ok)
        except BadMessage as exc:
            raise BadMessage(f"reply on {key}: {exc}") from exc
    raw = err or b""
    try:
        error = decode(ErrorReply, raw)
    except BadMessage:
        raise RemoteError(key, ErrorKind.TRANSPORT, raw[:200].decode("utf-8", "replace") or "error reply") from None
    raise RemoteError(key, error.kind, error.message, error.error)


def caller_timeout(query: zenoh.Query) -> float | None:
    """The caller's timeout in seconds from the query's parameters; None if absent or not a positive number."""
    try:
        text = query.parameters.get(TIMEOUT_PARAMETER)
        value = float(text) if text else math.nan
    except (ValueError, TypeError, zenoh.ZError):
        return None
    return value if 0 < value < 1e6 else None


def give_up_grace(timeout: float) -> float:
    """How long after a caller's timeout its handler is cancelled (0.5 s + 10%): the caller's own timer,
    started before the query reached the server, has fired by then."""
    return 0.5 + 0.1 * timeout


class Server:
    """Serves one key; `close()` (idempotent) undeclares the queryable and cancels running handlers."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop, key: str, req_type: type,
                 handler: Callable[[Any], Awaitable[Message]], concurrency: int, bad_input: BadInputLog,
                 on_close: Callable[[], None], backlog: int = 8) -> None:
        if type(concurrency) is not int or concurrency < 1:
            raise ValueError(f"concurrency must be an int >= 1, got {concurrency!r}")
        if type(backlog) is not int or backlog < 0:
            raise ValueError(f"backlog must be an int >= 0, got {backlog!r}")
        self.key = key
        self.req_type = req_type
        self.handled = 0
        self.failed = 0
        self.busy = 0       # answered BUSY: `concurrency` running and `backlog` waiting already
        self.abandoned = 0  # cancelled because the caller's timeout had passed
        self.handler = handler
        self.bad_input = bad_input
        self.limiter = RateLimitedLog(log)
        self.capacity = concurrency + backlog
        self._loop = loop
        self._on_close = on_close
        self._limit = asyncio.Semaphore(concurrency)
        self._tasks: set[asyncio.Task] = set()
        self._closed = False

        def on_query(query: zenoh.Query) -> None:  # zenoh thread: hand over, nothing else
            try:
                loop.call_soon_threadsafe(self._start, query)
            except RuntimeError:  # loop closed during shutdown: answer nothing, but let the caller go
                with contextlib.suppress(Exception):
                    query.drop()

        try:
            self._queryable = session.declare_queryable(key, callback(on_query))
        except zenoh.ZError as exc:
            raise BusError(f"zenoh refuses to serve {key!r}: {str(exc).split(' at /')[0]}") from exc

    @property
    def in_flight(self) -> int:
        """Requests admitted and not yet answered (running or waiting)."""
        return len(self._tasks)

    def _start(self, query: zenoh.Query) -> None:
        """Loop thread: decode, refuse or admit one query; never raises."""
        try:
            if self._closed:
                self._answer(query, error_reply(ErrorKind.CANCELLED, f"server on {self.key} closed"), False)
                return
            payload = query.payload
            source = (query.attachment.to_bytes().decode("utf-8", "replace")[:64] if query.attachment
                      else "unknown source")
            request, refusal = decode_request(self, payload.to_bytes() if payload is not None else b"", source)
            if refusal is not None:
                self._answer(query, refusal, False)
                return
            if len(self._tasks) >= self.capacity:
                self.busy += 1
                self.limiter.warn((self.key, "busy"), "server %s: busy (%d running or waiting); answered busy",
                                  self.key, len(self._tasks))
                self._answer(query, error_reply(ErrorKind.BUSY, f"{self.key} has {len(self._tasks)} requests "
                                                "running or waiting (its limit); try again later"), False)
                return
            task = self._loop.create_task(self._handle(query, request, source))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)
            timeout = caller_timeout(query)
            if timeout is not None:  # a grace beyond it: the caller's own timer fires first
                expire = self._loop.call_later(timeout + give_up_grace(timeout), self._give_up, task, timeout)
                task.add_done_callback(lambda _: expire.cancel())
        except Exception as exc:  # noqa: BLE001 - a query never takes the loop down
            log.exception("server %s: could not take a query: %s", self.key, exc)
            self._answer(query, error_reply(ErrorKind.INTERNAL, f"server on {self.key}: {type(exc).__name__}"),
                         False)

    def _give_up(self, task: asyncio.Task, timeout: float) -> None:
        if not task.done():
            self.abandoned += 1
            task.cancel(f"the caller's timeout of {timeout:g} s has passed")

    def _answer(self, query: zenoh.Query, reply: bytes, ok: bool) -> None:
        try:
            if ok:
                query.reply(query.key_expr, reply)
            else:
                query.reply_err(reply)
        except Exception as exc:  # noqa: BLE001 - e.g. the query already finished on zenoh's side
            log.debug("server %s: could not answer a query: %s", self.key, exc)
        finally:
            with contextlib.suppress(Exception):
                query.drop()

    async def _handle(self, query: zenoh.Query, request: Message, source: str) -> None:
        answered = False
        try:
            async with self._limit:
                reply, ok = await run_handler(self, request, source)
            self._answer(query, reply, ok)
            answered = True
        except asyncio.CancelledError as exc:
            why = exc.args[0] if exc.args and isinstance(exc.args[0], str) else f"server on {self.key} closed"
            self._answer(query, error_reply(ErrorKind.CANCELLED, why), False)
            answered = True
            if self._closed:
                raise
            # cancelled because the caller gave up: the task ends normally (nothing to propagate)
        finally:
            if not answered:
                self._answer(query, error_reply(ErrorKind.INTERNAL, f"server on {self.key} failed"), False)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._on_close()
        with contextlib.suppress(Exception):
            self._queryable.undeclare()
        for task in list(self._tasks):
            task.cancel(f"server on {self.key} closed")
