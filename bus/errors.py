"""The bus package's exception tree; every error the bus raises is one of these.

    BusError                 base of everything below
    ├── BusConfigError       bad MF_* variable or json5 config key (names it)
    ├── BadMessage           payload or message that fails validation (names the field); also a ValueError
    ├── BusTimeout           a request got no reply in time (names the key and the timeout)
    ├── RemoteError          the serving side's handler failed (carries its kind and message)
    └── BusClosed            the bus or subscription was used after close()

Third-party errors (zenoh, msgpack) are translated where they enter: `raise BadMessage(...) from exc`.
"""

from __future__ import annotations


class BusError(Exception):
    """Base class of every bus error."""


class BusConfigError(BusError):
    """A configuration value (environment variable or json5 key) is invalid; the text names it."""


class BadMessage(BusError, ValueError):
    """A payload or message failed validation; the text names the field and what was wrong."""


class BusTimeout(BusError, TimeoutError):
    """A request got no reply within its timeout."""


class RemoteError(BusError):
    """The handler serving a request raised; `kind` is its exception class name on the remote side."""

    def __init__(self, key: str, kind: str, message: str) -> None:
        super().__init__(f"request on {key} failed remotely: {kind}: {message}")
        self.key = key
        self.kind = kind
        self.message = message


class BusClosed(BusError):
    """The bus, a subscription or a server was used after close()."""
