"""The one place that builds zenoh callback handlers.

zenoh-python runs a Callback handler on its own dedicated Python thread by default ("indirect"): zenoh's
network threads hand samples over without taking the GIL, and that thread calls ours in order, with
`on_done` after the last item. Measured with services/bench/bus.py (2 cores, through a router):
round trips are the same as with `indirect=False` (callbacks on zenoh's network threads), and one-way
throughput is about 3x higher (45-63k against 12-18k msgs/s), because the network threads never wait
for the GIL. Every bus callback only calls `loop.call_soon_threadsafe` (never zenoh, never blocks).
Re-measured later (bench bus --quick, 4 runs each, alternating, load about 5): with indirect=False the
small round trip got slower (overhead_ratio_p50 median 2.0 against 1.84) and throughput fell to 14-24k
from 50-84k msgs/s: the sample reaches Python sooner, but the loop then waits longer for the GIL. Express
publishers (no batching) did not shorten round trips either and cut throughput to 9-15k msgs/s.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import zenoh


def callback(on_item: Callable[[Any], Any], on_done: Callable[[], Any] | None = None) -> Any:
    """A zenoh callback handler calling `on_item` per item and `on_done` once after the last one."""
    return zenoh.handlers.Callback(on_item, on_done)
