"""A client of the stack's router on its own event loop thread, with blocking calls for sync tests:
raw puts and requests, typed requests, subscriptions, and each service's pid and RSS (launcher state)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from pathlib import Path

import psutil

from bus.config import BusConfig
from bus.session import open_bus


class Probe:
    def __init__(self, service: str = "hardening-probe") -> None:
        self.service = service
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._stack: contextlib.AsyncExitStack | None = None
        self.bus = None

    def __enter__(self) -> Probe:
        self._thread.start()
        self.run(self._open())
        return self

    async def _open(self) -> None:
        self._stack = contextlib.AsyncExitStack()
        self.bus = await self._stack.enter_async_context(open_bus(BusConfig.from_env(), service=self.service,
                                                                  alive=False))

    def __exit__(self, *exc) -> None:
        with contextlib.suppress(Exception):
            self.run(self._stack.aclose(), 30.0)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(10.0)

    def run(self, coro, timeout: float = 120.0):
        """Run a coroutine on the probe's loop and wait for its result."""
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def put(self, key: str, payload: bytes) -> None:
        self.loop.call_soon_threadsafe(self.bus.put_raw, key, payload)

    def flush(self) -> None:
        """Wait until every put handed to the loop so far has been sent."""
        self.run(asyncio.sleep(0))

    def request_raw(self, key: str, payload: bytes, timeout: float) -> tuple[bool, bytes]:
        return self.run(self.bus.request_raw(key, payload, timeout=timeout), timeout + 10.0)

    def request(self, key: str, msg, reply_type, timeout: float):
        return self.run(self.bus.request(key, msg, reply_type, timeout=timeout), timeout + 10.0)

    def alive(self) -> set[str]:
        return self.run(self.bus.alive(1.0))

    def wait_alive(self, names: set[str], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not names <= self.alive():
            if time.monotonic() > deadline:
                raise AssertionError(f"not alive after {timeout} s: {sorted(names - self.alive())}")
            time.sleep(0.2)


def pids(run_dir: Path) -> dict[str, int]:
    """Each service's pid as the launcher recorded it."""
    state = json.loads(next((run_dir / "launcher").glob("*.json")).read_text())
    return {name: s["pid"] for name, s in state["services"].items() if s.get("pid")}


def memory_mib(pid: int) -> dict[str, float]:
    """RSS and its parts (/proc/<pid>/status, MiB): `own` = RssAnon + RssFile, what the process holds
    itself; `shmem` = pages of shared memory it has mapped (zenoh's shared-memory transport maps each
    sender's pool: those pages are the sender's, counted in every reader's RSS)."""
    fields = {}
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            name, _, value = line.partition(":")
            if name in ("VmRSS", "RssAnon", "RssFile", "RssShmem"):
                fields[name] = int(value.split()[0]) / 1024
    return {"rss": fields["VmRSS"], "own": fields["RssAnon"] + fields["RssFile"], "shmem": fields["RssShmem"]}


def rss_mib(pid: int) -> float:
    return psutil.Process(pid).memory_info().rss / 2**20


def largest_mappings(pid: int, n: int = 5) -> list[tuple[int, str]]:
    """The `n` mappings holding most RSS (KiB, name): where a service's memory is, when a bound fails."""
    found, current = [], "?"
    with open(f"/proc/{pid}/smaps") as smaps:
        for line in smaps:
            parts = line.split()
            if "-" in parts[0] and len(parts) >= 5 and ":" in parts[3]:
                current = parts[5] if len(parts) > 5 else f"anon {parts[0]}"
            elif parts[0] == "Rss:":
                found.append((int(parts[1]), current))
    return sorted(found, reverse=True)[:n]
