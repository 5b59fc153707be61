"""Large payloads through zenoh shared memory between processes of one host (issue 15.2).

A bus whose config has a pool (BusConfig.shm_pool_bytes > 0, MF_BUS_SHM_POOL_MIB, default 16) writes
every encoded payload of at least SHM_MIN_BYTES into a buffer of its own POSIX shared-memory pool and puts
that buffer: a subscriber on the same host whose session has shared memory enabled maps the pool and
reads the payload without it crossing a socket; a subscriber elsewhere (another host, or a session with
shared memory off) gets the same bytes over the network, converted by zenoh on that link. Services see no
difference: the same key, the same message type, and every receiver gets a zenoh.ZBytes either way.

The pool is the bound: a process never holds more than `shm_pool_bytes` of shared memory for what it
sends (zenoh's implicit "transport optimization", which would give each session a second pool of 16 MiB
for any message over 3 KiB, is turned off by BusConfig.to_zenoh). A buffer stays allocated until every
receiver has dropped the sample (an inbox holds undelivered samples, at most its max_bytes): when the
pool is full, even after collecting the buffers no one holds any more and defragmenting, the payload
goes as plain bytes over the network instead (counted in `fallbacks`), so a slow receiver never blocks
a publisher nor grows its memory. Receivers map each sender's pool: those pages are shared memory
(RssShmem), not the receiver's own (tests/hardening bounds the own pages).

Numbers (measured here, 2 cores, loaded; services/bench/bus.py measures the round trips):
  - SHM_MIN_BYTES = 32 KiB: allocating and filling a buffer costs about 5 us at 8-32 KiB against well
    under 1 us to hand zenoh the bytes, while a payload of 32 KiB already spans several of the network
    path's copies (socket, router, socket, reassembly); below it the network path is cheaper.
  - DEFAULT_POOL_BYTES = 16 MiB (zenoh's own default pool size): about 50 frames of a 640 x 480 PNG
    (~300 KB), the same as an inbox's default byte bound (bus.inbox.DEFAULT_MAX_BYTES), so one receiver
    that falls a whole inbox behind is what it takes to push the sender onto the network path.
  - The pool is created at the first large put (about 80 ms once per process, loaded), not at open:
    most services never send a payload that large.
"""

from __future__ import annotations

import logging

import zenoh

from bus.errors import BusConfigError

log = logging.getLogger(__name__)

SHM_MIN_BYTES = 32 * 1024
DEFAULT_POOL_BYTES = 16 * 1024 * 1024
MAX_POOL_BYTES = 1024 * 1024 * 1024  # a configuration error beyond this (a typo in MiB, not a need)


def check_pool_bytes(value: object, source: str = "MF_BUS_SHM_POOL_MIB") -> int:
    """The pool size in bytes, validated (0 turns shared memory off); BusConfigError naming `source`."""
    if type(value) is not int or not 0 <= value <= MAX_POOL_BYTES:
        raise BusConfigError(f"{source}: pool size {value!r} must be an int from 0 to {MAX_POOL_BYTES} bytes "
                             f"({MAX_POOL_BYTES >> 20} MiB)")
    return value


class SharedMemory:
    """One process's pool of shared memory for the payloads it publishes (see the module docstring).

    `wrap(payload)` -> a zenoh.ZBytes in shared memory, or `payload` itself when the pool is full or the
    payload is smaller than `min_bytes`. Used from the event loop's thread only.
    """

    def __init__(self, pool_bytes: int = DEFAULT_POOL_BYTES, min_bytes: int = SHM_MIN_BYTES) -> None:
        self.pool_bytes = check_pool_bytes(pool_bytes, "SharedMemory.pool_bytes")
        self.min_bytes = min_bytes
        self.sent = 0  # payloads put through shared memory
        self.fallbacks = 0  # payloads of at least min_bytes sent as bytes because the pool was full
        self._provider = None
        self._policy = None
        self._broken = False  # the pool could not be created: every payload goes as bytes
        self._warned_full = False

    def _open(self) -> bool:
        try:
            from zenoh import shm  # a zenoh built without shared memory has no zenoh.shm

            self._provider = shm.ShmProvider.default_backend(self.pool_bytes)
            # allocate; if that fails, collect the buffers no receiver holds and retry, then defragment
            # and retry once more
            self._policy = shm.GarbageCollect(shm.JustAlloc(), shm.Defragment(shm.JustAlloc(), shm.JustAlloc()))
        except Exception as exc:  # e.g. /dev/shm missing or too small: the network path still works
            self._broken = True
            log.warning("cannot create a shared-memory pool of %d MiB (%s); large payloads go over the network",
                        self.pool_bytes >> 20, exc)
            return False
        return True

    def wrap(self, payload: bytes) -> bytes | zenoh.ZBytes:
        n = len(payload)
        if n < self.min_bytes or self._broken or n > self.pool_bytes:
            return payload
        if self._provider is None and not self._open():
            return payload
        try:
            buf = self._provider.alloc(n, self._policy)
        except zenoh.ZError:  # full: every buffer is still held by a receiver
            self.fallbacks += 1
            if not self._warned_full:
                self._warned_full = True
                log.warning("shared-memory pool of %d MiB is full (receivers hold its buffers); payloads go "
                            "over the network until buffers are released (counted in fallbacks)",
                            self.pool_bytes >> 20)
            return payload
        buf[0:n] = payload
        self.sent += 1
        return zenoh.ZBytes(buf)

    def close(self) -> None:
        """Drop the pool (buffers receivers still hold stay valid until they drop them)."""
        self._provider = None
        self._policy = None
