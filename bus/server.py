"""A coroutine handler behind a zenoh queryable: requests decoded and validated, errors become ErrorReply.

Each query is handed from zenoh's thread to the event loop, handled in its own task (at most
`concurrency` at a time, in arrival order), answered with `reply` (or `reply_err` carrying an
ErrorReply), and dropped at once so the caller never waits for its timeout. A failing handler is logged
and reported to the caller; the server keeps serving.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Awaitable, Callable
from typing import Any

import zenoh

from bus.errors import BadMessage, BusError, RemoteError
from bus.inbox import BadInputLog
from bus.messages import ErrorReply, Message, decode, encode
from bus.zcompat import callback

log = logging.getLogger(__name__)


async def respond(server, payload: bytes, source: str) -> tuple[bytes, bool]:
    """Decode a request for `server` (its key, req_type, handler, counters), run the handler, and return
    (encoded reply, True) or (encoded ErrorReply, False). Never raises except on cancellation."""
    try:
        request = decode(server.req_type, payload)
    except BadMessage as exc:
        server.bad_input.record(server.key, source, exc)
        server.failed += 1
        return encode(ErrorReply(kind="BadMessage", message=str(exc))), False
    try:
        reply = await server.handler(request)
        if not isinstance(reply, Message):
            raise TypeError(f"handler returned {type(reply).__name__}, not a Message")
        encoded = encode(reply)
    except Exception as exc:
        server.failed += 1
        log.warning("server %s: handler failed on a request from %s: %s: %s", server.key, source,
                    type(exc).__name__, exc)
        return encode(ErrorReply(kind=type(exc).__name__, message=str(exc)[:2000])), False
    server.handled += 1
    return encoded, True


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
        raise RemoteError(key, "zenoh", raw.decode("utf-8", "replace") or "error reply") from None
    raise RemoteError(key, error.kind, error.message)


class Server:
    """Serves one key; `close()` (idempotent) undeclares the queryable and cancels running handlers."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop, key: str, req_type: type,
                 handler: Callable[[Any], Awaitable[Message]], concurrency: int, bad_input: BadInputLog,
                 on_close: Callable[[], None]) -> None:
        if concurrency < 1:
            raise ValueError(f"concurrency must be >= 1, got {concurrency}")
        self.key = key
        self.req_type = req_type
        self.handled = 0
        self.failed = 0
        self.handler = handler
        self.bad_input = bad_input
        self._loop = loop
        self._on_close = on_close
        self._limit = asyncio.Semaphore(concurrency)
        self._tasks: set[asyncio.Task] = set()
        self._closed = False

        def on_query(query: zenoh.Query) -> None:  # zenoh thread: hand over, nothing else
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._start, query)

        try:
            self._queryable = session.declare_queryable(key, callback(on_query))
        except zenoh.ZError as exc:
            raise BusError(f"zenoh refuses to serve {key!r}: {str(exc).split(' at /')[0]}") from exc

    def _start(self, query: zenoh.Query) -> None:
        if self._closed:
            query.drop()
            return
        task = self._loop.create_task(self._handle(query))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _handle(self, query: zenoh.Query) -> None:
        try:
            payload = query.payload
            source = (query.attachment.to_bytes().decode("utf-8", "replace") if query.attachment
                      else "unknown source")
            async with self._limit:
                reply, ok = await respond(self, payload.to_bytes() if payload is not None else b"", source)
            if ok:
                query.reply(query.key_expr, reply)
            else:
                query.reply_err(reply)
        except asyncio.CancelledError:
            with contextlib.suppress(Exception):
                query.reply_err(encode(ErrorReply(kind="Cancelled", message=f"server on {self.key} closed")))
            raise
        finally:
            query.drop()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._on_close()
        with contextlib.suppress(Exception):
            self._queryable.undeclare()
        for task in list(self._tasks):
            task.cancel()
