"""The bus package's exception tree; every error the bus raises is one of these.

    BusError                 base of everything below
    ├── BusConfigError       bad MF_* variable or json5 config key (names it)
    ├── BadMessage           payload or message that fails validation (names the field); also a ValueError
    ├── BusTimeout           a request got no reply in time (names the key and the timeout)
    ├── RemoteError          the request was answered with an ErrorReply (carries its ErrorKind and message)
    ├── RequestRefused       raise from a handler to answer with a chosen ErrorKind
    └── BusClosed            the bus or subscription was used after close()

Third-party errors (zenoh, msgpack) are translated where they enter: `raise BadMessage(...) from exc`.

ErrorKind is the closed set of what an ErrorReply can say, the one place callers look to act on an error
(`except RemoteError as exc: if exc.kind == ErrorKind.BUSY: ...`). A handler's exception is answered with
`kind_of(exc)`: RequestRefused's kind, else the exception's `error_kind` attribute if it names a member
(so a library's exception can declare its kind without importing the bus), else INTERNAL. To add a kind,
add a member below with its one-line meaning; nothing else changes.
"""

from __future__ import annotations

import enum


class ErrorKind(enum.StrEnum):
    """What went wrong with a request, as the caller can act on it."""

    BAD_REQUEST = "bad-request"  # the request did not decode or validate (the message names the field)
    INTERNAL = "internal"        # the handler failed unexpectedly (a bug or an unforeseen state)
    BUSY = "busy"                # the key has as many requests running and waiting as it allows; retry later
    CANCELLED = "cancelled"      # the handler was stopped: its caller gave up, or the server closed
    TRANSPORT = "transport"      # (caller side) the error reply was zenoh's own, not an ErrorReply
    NO_LINKS = "no-links"        # cognition has no learned links persisted (run the train experiment)
    UNREADABLE_LINKS = "unreadable-links"  # a links file exists but cannot be read: kept, never retrained over
    PREEMPTED = "preempted"      # a newer stage, reset or stop superseded the activity asked for


def kind_of(exc: BaseException) -> ErrorKind:
    """The ErrorKind a handler's exception is answered with (INTERNAL unless it declares one)."""
    kind = getattr(exc, "error_kind", None)
    if isinstance(kind, str) and kind in ErrorKind._value2member_map_:
        return ErrorKind(kind)
    return ErrorKind.INTERNAL


class BusError(Exception):
    """Base class of every bus error."""


class BusConfigError(BusError):
    """A configuration value (environment variable or json5 key) is invalid; the text names it."""


class BadMessage(BusError, ValueError):
    """A payload or message failed validation; the text names the field and what was wrong."""


class BusTimeout(BusError, TimeoutError):
    """A request got no reply within its timeout."""


class RemoteError(BusError):
    """A request was answered with an ErrorReply: `kind` (an ErrorKind) says what to do about it,
    `message` what was wrong, `error` the exception class on the serving side (may be empty)."""

    def __init__(self, key: str, kind: str, message: str, error: str = "") -> None:
        what = f"{error}: {message}" if error else message
        super().__init__(f"request on {key} failed remotely ({kind}): {what}")
        self.key = key
        self.kind = ErrorKind(kind) if kind in ErrorKind._value2member_map_ else ErrorKind.TRANSPORT
        self.message = message
        self.error = error


class RequestRefused(BusError):
    """Raise from a request handler to answer with `kind` (an ErrorKind) and `message`."""

    def __init__(self, kind: ErrorKind | str, message: str) -> None:
        super().__init__(message)
        self.error_kind = ErrorKind(kind)


class BusClosed(BusError):
    """The bus, a subscription or a server was used after close()."""
