"""Helpers shared by the bus tests (imported as tests.bus.bus_testing; tests/bus is not a package so that
it never shadows the real `bus` package)."""

from __future__ import annotations

import asyncio
import socket
import subprocess
from collections.abc import Callable
from dataclasses import dataclass


def stop_process(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    """Terminate a child process and reap it; SIGKILL when it does not exit within `grace_s`."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(grace_s)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Pair:
    a: object
    b: object
    backend: str

    async def settle(self) -> None:
        """Let declarations reach the other side (zenoh needs a moment; the fake none)."""
        await asyncio.sleep(0.15 if self.backend == "zenoh" else 0)


async def wait_until(predicate: Callable[[], bool], timeout: float = 3.0) -> None:
    deadline = asyncio.get_running_loop().time() + timeout
    while not predicate():
        if asyncio.get_running_loop().time() > deadline:
            raise AssertionError("condition not reached in time")
        await asyncio.sleep(0.01)
