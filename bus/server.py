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

from bus.errors import BadMessage
from bus.inbox import BadInputLog
from bus.messages import ErrorReply, Message, decode, encode
from bus.zcompat import callback

log = logging.getLogger("bus")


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
        self._handler = handler
        self._loop = loop
        self._bad_input = bad_input
        self._on_close = on_close
        self._limit = asyncio.Semaphore(concurrency)
        self._tasks: set[asyncio.Task] = set()
        self._closed = False

        def on_query(query: zenoh.Query) -> None:  # zenoh thread: hand over, nothing else
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._start, query)

        self._queryable = session.declare_queryable(key, callback(on_query))

    def _start(self, query: zenoh.Query) -> None:
        if self._closed:
            query.drop()
            return
        task = self._loop.create_task(self._handle(query))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _handle(self, query: zenoh.Query) -> None:
        try:
            async with self._limit:
                reply, error = await self._answer(query)
            if error is None:
                query.reply(query.key_expr, encode(reply))
            else:
                query.reply_err(encode(error))
        except asyncio.CancelledError:
            with contextlib.suppress(Exception):
                query.reply_err(encode(ErrorReply(kind="Cancelled", message=f"server on {self.key} closed")))
            raise
        except Exception as exc:  # e.g. the reply itself does not encode
            log.exception("server %s: cannot reply", self.key)
            with contextlib.suppress(Exception):
                query.reply_err(encode(ErrorReply(kind=type(exc).__name__, message=str(exc))))
        finally:
            query.drop()

    async def _answer(self, query: zenoh.Query) -> tuple[Message | None, ErrorReply | None]:
        payload = query.payload
        source = query.attachment.to_bytes().decode("utf-8", "replace") if query.attachment else "unknown source"
        try:
            request = decode(self.req_type, payload.to_bytes() if payload is not None else b"")
        except BadMessage as exc:
            self._bad_input.record(self.key, source, exc)
            self.failed += 1
            return None, ErrorReply(kind="BadMessage", message=str(exc))
        try:
            reply = await self._handler(request)
            if not isinstance(reply, Message):
                raise TypeError(f"handler returned {type(reply).__name__}, not a Message")
        except Exception as exc:
            self.failed += 1
            log.warning("server %s: handler failed on a request from %s: %s: %s", self.key, source,
                        type(exc).__name__, exc)
            return None, ErrorReply(kind=type(exc).__name__, message=str(exc))
        self.handled += 1
        return reply, None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._on_close()
        with contextlib.suppress(Exception):
            self._queryable.undeclare()
        for task in list(self._tasks):
            task.cancel()
