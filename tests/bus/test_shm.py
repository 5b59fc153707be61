"""Large payloads through zenoh shared memory (bus.shm): the pool, its bound and fall-back, the config, and
a frame crossing processes through shared memory and, to a receiver with it off, over TCP."""

from __future__ import annotations

import asyncio
import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from bus.config import BusConfig
from bus.errors import BusConfigError
from bus.messages import Ack, Frame
from bus.session import Queue, open_bus
from bus.shm import DEFAULT_POOL_BYTES, SHM_MIN_BYTES, SharedMemory
from tests.bus.bus_testing import free_port, stop_process

REPO = Path(__file__).resolve().parents[2]
MIB = 1024 * 1024


def _frame(index: int, n: int = 300_000) -> Frame:
    data = np.random.default_rng(index).integers(0, 256, n, dtype=np.uint8).tobytes()
    return Frame(t=0.1 * index, camera="left", index=index, encoding="png", data=data, width=640, height=480)


# ------------------------------------------------------------------------------------------------ the pool

def test_small_payloads_stay_bytes_and_large_ones_go_into_shared_memory():
    pool = SharedMemory(1 * MIB)
    small = b"x" * (SHM_MIN_BYTES - 1)
    assert pool.wrap(small) is small and pool.sent == 0  # below the threshold: never allocated
    large = os.urandom(SHM_MIN_BYTES)
    wrapped = pool.wrap(large)
    assert isinstance(wrapped, zenoh.ZBytes) and wrapped.as_shm() is not None
    assert wrapped.to_bytes() == large and pool.sent == 1
    too_big = b"y" * (2 * MIB)
    assert pool.wrap(too_big) is too_big and pool.fallbacks == 0  # larger than the whole pool: bytes
    pool.close()


def test_a_full_pool_falls_back_to_bytes_and_recovers_once_buffers_are_released():
    pool = SharedMemory(1 * MIB)
    payload = os.urandom(300_000)
    held = []  # buffers receivers still hold
    while (wrapped := pool.wrap(payload)) is not payload:
        held.append(wrapped)
        assert len(held) <= 4, "a pool of 1 MiB held more than 4 x 300 KB"
    assert len(held) >= 2 and pool.fallbacks == 1  # full: that payload took the network path, counted
    held.clear()  # the receivers drop them: garbage collection makes room again
    again = pool.wrap(payload)
    assert isinstance(again, zenoh.ZBytes) and again.to_bytes() == payload and pool.fallbacks == 1
    pool.close()


def test_a_pool_that_cannot_be_created_leaves_every_payload_on_the_network(monkeypatch, caplog):
    from zenoh import shm

    def refuse(size):
        raise zenoh.ZError("no /dev/shm here")

    monkeypatch.setattr(shm.ShmProvider, "default_backend", refuse)
    pool = SharedMemory(1 * MIB)
    payload = os.urandom(SHM_MIN_BYTES)
    assert pool.wrap(payload) is payload and pool.wrap(payload) is payload and pool.sent == 0
    warnings = [r for r in caplog.records if "cannot create a shared-memory pool" in r.getMessage()]
    assert len(warnings) == 1  # said once, not per payload


def test_pool_size_is_validated():
    for bad in (-1, 1.5, "16", 2 ** 40):
        with pytest.raises(BusConfigError, match="pool size"):
            SharedMemory(bad)


# ------------------------------------------------------------------------------------------------ config

def test_pool_from_the_environment_and_its_errors():
    assert BusConfig.from_env({}).shm_pool_bytes == DEFAULT_POOL_BYTES
    assert BusConfig.from_env({"MF_BUS_SHM_POOL_MIB": "4"}).shm_pool_bytes == 4 * MIB
    off = BusConfig.from_env({"MF_BUS_SHM_POOL_MIB": "0"})
    assert off.shm_pool_bytes == 0 and not off.shm_enabled()
    assert BusConfig.from_env(off.env()).shm_pool_bytes == 0  # a child process inherits it
    for bad, what in (("lots", "not a number"), ("-2", "0 \\(off\\) or more"), ("5000", "pool size")):
        with pytest.raises(BusConfigError, match=f"MF_BUS_SHM_POOL_MIB.*{what}"):
            BusConfig.from_env({"MF_BUS_SHM_POOL_MIB": bad})


def test_zenoh_config_has_one_pool_and_honours_the_file(tmp_path):
    conf = BusConfig().to_zenoh()
    assert conf.get_json("transport/shared_memory/enabled") == "true"
    # zenoh's implicit second pool is off: the bus's pool is the bound
    assert conf.get_json("transport/shared_memory/transport_optimization/enabled") == "false"
    assert BusConfig(shm_pool_bytes=0).to_zenoh().get_json("transport/shared_memory/enabled") == "false"
    file = tmp_path / "z.json5"
    file.write_text('{ transport: { shared_memory: { enabled: false } } }')
    from_file = BusConfig(config_file=file)
    assert not from_file.shm_enabled()
    assert from_file.to_zenoh().get_json("transport/shared_memory/enabled") == "false"


# ------------------------------------------------------------------------------------------------ processes

def _spawn(args: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], cwd=REPO, env={**os.environ, **env},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_frame_crosses_processes_through_shared_memory_and_over_tcp_when_it_is_off():
    """One publisher, two receiving processes on this host: one with shared memory (the frame arrives as a
    shared-memory buffer), one with it off (zenoh sends the same bytes over TCP); both decode the same
    frame, and the publisher's service code is the same for both."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = f"shm{os.getpid()}x{free_port()}"
    client = {"MF_CELL": cell, "MF_ZENOH_MODE": "client", "MF_ZENOH_CONNECT": endpoint}
    procs = [_spawn(["services.nodes.router"], {"MF_CELL": cell, "MF_ZENOH_LISTEN": endpoint}),
             _spawn(["tests.bus.shm_peer", "peer-shm"], client),
             _spawn(["tests.bus.shm_peer", "peer-tcp"], {**client, "MF_BUS_SHM_POOL_MIB": "0"})]
    try:
        config = BusConfig(cell=cell, mode="client", connect=(endpoint,))
        async with open_bus(config, service="tester") as bus:
            seen = {name: bus.subscribe(bus.keys.key("peer", "seen", name), Ack, Queue(10))
                    for name in ("peer-shm", "peer-tcp")}
            deadline = time.monotonic() + 30
            while not {"peer-shm", "peer-tcp"} <= await bus.alive(0.5):
                assert time.monotonic() < deadline, "the receiving processes did not come up"
                assert all(p.poll() is None for p in procs), "a process of the test died"
                await asyncio.sleep(0.1)
            frames = [_frame(i) for i in (1, 2)]
            got: dict[str, list[list[str]]] = {name: [] for name in seen}
            # the receivers' subscriptions reach the router before they declare themselves alive; a
            # frame sent before ours propagated would be lost, so resend until both have answered
            while any(not replies for replies in got.values()):
                assert time.monotonic() < deadline, f"no receiver answered: {got}"
                await bus.publish(bus.keys.key("peer", "frame"), frames[0], block=True)
                for name, inbox in seen.items():
                    try:
                        got[name].append((await inbox.recv(0.5)).note.split())
                    except asyncio.TimeoutError:
                        pass
            await bus.publish(bus.keys.key("peer", "frame"), frames[1], block=True)
            for name, inbox in seen.items():
                while got[name][-1][0] != "2":
                    got[name].append((await inbox.recv(10.0)).note.split())
            assert bus.shm is not None and bus.shm.sent >= 2 and bus.shm.fallbacks == 0
    finally:
        for proc in reversed(procs):
            stop_process(proc)
    digests = {str(f.index): hashlib.sha256(f.data).hexdigest() for f in frames}
    for name, replies in got.items():
        for index, digest, _ in replies:
            assert digest == digests[index], f"{name} decoded frame {index} differently"
    shm_count, tcp_count = int(got["peer-shm"][-1][2]), int(got["peer-tcp"][-1][2])
    assert shm_count == len(got["peer-shm"])  # every frame it received came through shared memory
    assert tcp_count == 0  # shared memory off: every frame came over the network
