"""glibc allocator settings for a process that moves large payloads over the bus (applied by open_bus).

Every hop of a 300 KB camera frame allocates payload-sized buffers that no API can avoid (zenoh-python
1.10 copies bytes into its own ZBytes and back out, msgpack copies a bin field): the packed message, the
ZBytes copy, the received payload and the decoded `bytes` field. With glibc's defaults a buffer above the
dynamic mmap threshold, or a freed stretch at the heap's top above the trim threshold, goes back to the
kernel at once, so the next message maps it again and page-faults on every 4 KiB page. Measured with
`mirrorfield bench bus` (2 cores): the measuring process spent about 620 us of CPU per 300 KB round trip
through the bus, 400 us with the settings below; raw zenoh's figures did not change.

Settings: buffers up to MMAP_THRESHOLD come from the heap and are reused; up to TRIM_THRESHOLD of free
heap is kept (a process may hold that much freed memory). Elsewhere than glibc (musl, macOS) nothing is
changed. MF_MALLOC_TUNE=0 turns this off.

Keeping freed memory is right while messages flow and wrong after a flood: `trim_soon()` (called by an
inbox that held more than a few MiB once it is empty again) runs glibc's malloc_trim a second later, at
most once a second per process, so the freed heap goes back to the kernel (measured: tracking after a
flood of 1 MiB frames, see tests/hardening/test_flood.py).
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import functools
import logging
import os
import time

log = logging.getLogger(__name__)

MMAP_THRESHOLD = 16 * 1024 * 1024  # above the largest message (DEFAULT_MAX_BYTES 8 MiB); glibc's max is 32 MiB
TRIM_THRESHOLD = 64 * 1024 * 1024
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameter numbers (malloc.h)
_tuned: list[bool] = []
TRIM_DELAY_S = 1.0  # after the inbox emptied: the messages just taken are being processed, then freed
_trim_state = {"scheduled": False, "last": -1e9}


@functools.cache
def _libc():
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None


def trim() -> bool:
    """Give free heap memory back to the kernel now (glibc malloc_trim); False where that is not glibc."""
    _trim_state["scheduled"] = False
    _trim_state["last"] = time.monotonic()
    libc = _libc()
    malloc_trim = getattr(libc, "malloc_trim", None)
    if malloc_trim is None:
        return False
    malloc_trim.argtypes, malloc_trim.restype = (ctypes.c_size_t,), ctypes.c_int
    malloc_trim(0)
    return True


def trim_soon() -> None:
    """trim() TRIM_DELAY_S from now on the running loop (coalesced: at most one pending, one per second)."""
    if _trim_state["scheduled"] or os.environ.get("MF_MALLOC_TUNE", "1") == "0":
        return
    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        return
    _trim_state["scheduled"] = True
    delay = max(TRIM_DELAY_S, _trim_state["last"] + 1.0 - time.monotonic())
    loop.call_later(delay, trim)


def tune_for_large_payloads() -> bool:
    """Apply the settings once per process; True if glibc accepted them (False: not glibc, or turned off)."""
    if _tuned:
        return _tuned[0]
    ok = False
    if os.environ.get("MF_MALLOC_TUNE", "1") != "0":
        mallopt = getattr(_libc(), "mallopt", None)  # None: not glibc
        if mallopt is not None:
            mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
            ok = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1 and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
            if not ok:
                log.debug("glibc refused the allocator settings for large payloads")
    _tuned.append(ok)
    return ok
