"""The one place that builds zenoh callback handlers (their `indirect` option is marked unstable upstream)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import zenoh


def callback(on_item: Callable[[Any], Any], on_done: Callable[[], Any] | None = None) -> Any:
    """A zenoh callback handler.

    Without `on_done` (subscribers, queryables) it runs directly on zenoh's network thread
    (`indirect=False`), saving a thread hop per message; that is safe because every bus callback only calls
    `loop.call_soon_threadsafe` (never zenoh, never blocks). With `on_done` (gets) it keeps zenoh's default
    dedicated callback thread, the only mode where `on_done` is guaranteed to run after the last item:
    direct callbacks of one get may run on several threads, and `on_done` could overtake a reply.
    """
    if on_done is not None:
        return zenoh.handlers.Callback(on_item, on_done)
    try:
        return zenoh.handlers.Callback(on_item, indirect=False)
    except TypeError:
        return zenoh.handlers.Callback(on_item)
