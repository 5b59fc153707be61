"""The one place that builds zenoh callback handlers (their signature is marked unstable upstream)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import zenoh


def callback(on_item: Callable[[Any], Any], on_done: Callable[[], Any] | None = None) -> Any:
    """A zenoh callback handler run directly on zenoh's network thread.

    `indirect=False` saves a thread hop per message; it is safe because every bus callback only calls
    `loop.call_soon_threadsafe` (never zenoh, never blocks). Falls back to the default where unsupported.
    """
    try:
        return zenoh.handlers.Callback(on_item, on_done, indirect=False)
    except TypeError:
        return zenoh.handlers.Callback(on_item, on_done)
