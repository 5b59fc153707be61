"""The bus between real processes: a router and a peer service started with subprocess (never fork)."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import pytest_asyncio

from bus.config import BusConfig
from bus.errors import RemoteError
from bus.messages import Ack, Clock, Ping
from bus.session import Queue, open_bus
from tests.bus.bus_testing import free_port, stop_process

pytestmark = [pytest.mark.asyncio, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[1]


def _spawn(module: str, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", module], cwd=REPO, env={**os.environ, **env},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)


async def _wait_alive(bus, name: str, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while name not in await bus.alive(0.5):
        assert time.monotonic() < deadline, f"{name} did not come alive"
        await asyncio.sleep(0.05)


@pytest_asyncio.fixture
async def stack():
    """Router + peer processes, and a client bus in this process, all in a fresh cell."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = f"p{os.getpid()}x{free_port()}"
    router = _spawn("services.nodes.router", {"MF_CELL": cell, "MF_ZENOH_LISTEN": endpoint})
    peer = _spawn("tests.bus.peer_process", {"MF_CELL": cell, "MF_ZENOH_MODE": "client",
                                             "MF_ZENOH_CONNECT": endpoint})
    try:
        config = BusConfig(cell=cell, mode="client", connect=(endpoint,))
        async with open_bus(config, service="tester") as bus:
            await _wait_alive(bus, "peer")
            yield bus, router, peer
    finally:
        stop_process(peer)
        stop_process(router)


async def test_publish_subscribe_between_processes(stack):
    bus, _, _ = stack
    pongs = bus.subscribe(bus.keys.key("peer", "pong"), Clock, Queue(1000))
    await asyncio.sleep(0.2)
    for step in range(50):
        await bus.publish(bus.keys.key("peer", "ping"), Clock(t=step * 0.01, step=step, dt=0.01))
    got = [(await pongs.recv(5.0)).step for _ in range(50)]
    assert got == [1000 + s for s in range(50)]


async def test_request_reply_between_processes(stack):
    bus, _, _ = stack
    key = bus.keys.key("peer", "echo")
    reply = await bus.request(key, Ping(t=2.0, seq=5, sent_ns=0), Ack, timeout=5.0)
    assert reply == Ack(t=2.0, note="echo 5")
    with pytest.raises(RemoteError, match="ValueError: unlucky 13"):
        await bus.request(key, Ping(t=0.0, seq=13, sent_ns=0), Ack, timeout=5.0)
    assert (await bus.request(key, Ping(t=0.0, seq=6, sent_ns=0), Ack, timeout=5.0)).note == "echo 6"


async def test_sigkilled_process_disappears_from_the_alive_set_promptly(stack):
    bus, _, peer = stack
    watch = bus.watch_alive()
    assert "peer" in await bus.alive()
    killed_at = time.monotonic()
    os.kill(peer.pid, signal.SIGKILL)
    while True:
        service, alive = await watch.next(5.0)
        if service == "peer" and not alive:
            break
    assert time.monotonic() - killed_at < 2.0
    assert "peer" not in await bus.alive()


async def test_sigterm_stops_a_service_cleanly(stack):
    bus, _, peer = stack
    peer.send_signal(signal.SIGTERM)
    assert peer.wait(10) == 0
    assert "peer" not in await bus.alive()
