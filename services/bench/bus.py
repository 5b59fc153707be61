"""`mirrorfield bench bus`: the bus API against raw zenoh-python, side by side, across two processes.

One run starts a router and an echo process (subprocess, never fork), then from this process measures on
the same payloads, through the router:
  - round trip (publish -> echo -> back) p50/p99 in microseconds, for a ~100 B message and a 300 KB
    frame-like payload, raw zenoh over TCP (sessions with shared memory off; blocking channel recv in plain
    threads) and the bus (asyncio API, validated typed messages: Ping and Frame);
  - the same round trips through raw zenoh with only the minimal asyncio bridge (callback ->
    call_soon_threadsafe -> a future the caller awaits), which separates what asyncio's thread hand-off
    costs from what the bus adds. It waits as the bus pinger does (a future per round trip, one deadline
    per block); `raw_asyncio_wait_for_p50_us` is the same anchor with asyncio.wait_for per round trip, as
    figures before issue 15 were measured (an extra future, done callback, timer and loop pass each:
    about 22k more instructions per round trip in this process, callgrind; in wall time within this
    machine's noise), and `overhead_ratio_p50_vs_raw_asyncio_wait_for` the bus against that one;
  - the 300 KB round trip three more ways: the bus as services run it on one host (bus.shm: the frame
    written into the sender's shared-memory pool, `bus_p50_us_300kb_shm`), the bus with shared memory off
    (`bus_p50_us_300kb`: msgpack and TCP, what crosses hosts), and raw zenoh with a shared-memory buffer
    per put whose echo re-puts the received buffer (`raw_shm_p50_us_300kb`, the floor: no codec, no copy
    on the echo side);
  - one-way throughput in messages/s of the small message, counted at the receiver;
  - the CPU time this (the measuring) process spends per small round trip, raw, raw + asyncio and bus
    (`*_cpu_us_per_rt`, `cpu_ratio_vs_raw_asyncio`): the bus's own cost with the machine's load left out,
    to compare variants of the bus on a busy machine.
Targets: overhead_ratio_p50_vs_raw_asyncio (bus/raw+asyncio, small) <= 1.15 and bus_p99_us <= 1000
(issues 2 and 15); ratio_300kb_shm_vs_raw_tcp (bus with shared memory / raw zenoh over TCP) <= 1.0.
`python -m services.bench.bus --echo` is the echo side.
"""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from bus.config import BusConfig
from bus.keys import Keys
from bus.messages import Frame, Message, Ping, encode
from bus.process import loop_factory, run
from bus.session import Queue, open_bus
from bus.shm import SharedMemory
from bus.zcompat import callback
from deploy.launcher.health import tcp_open

ECHO = "bench-echo"
# every round-trip publisher blocks rather than drops under congestion: a lost ping would stall the run
_BLOCK = zenoh.CongestionControl.BLOCK
LARGE_BYTES = 300_000


@dataclass(frozen=True)
class _Count(Message):
    """Reply of the echo side: how many flood messages arrived, between first and last arrival (s)."""

    n: int
    first_s: float
    last_s: float


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def small_ping(seq: int = 0) -> Ping:
    """A Ping whose encoded size is about 100 bytes."""
    return Ping(t=1.0, seq=seq, sent_ns=time.perf_counter_ns(), pad=b"p" * 50)


def large_frame(index: int = 0) -> Frame:
    data = np.random.default_rng(index).integers(0, 256, LARGE_BYTES, dtype=np.uint8).tobytes()
    return Frame(t=1.0, camera="left", index=index, encoding="png", data=data, width=640, height=480)


# ------------------------------------------------------------------------------------------------ echo side

class _Counter:
    def __init__(self) -> None:
        self.n, self.first, self.last = 0, 0.0, 0.0

    def hit(self) -> None:
        now = time.perf_counter()
        if self.n == 0:
            self.first = now
        self.n += 1
        self.last = now


def _raw_echo(session: zenoh.Session, keys: Keys, topic: str) -> None:
    """Raw zenoh echo: blocking channel recv in a plain thread, put back the same bytes."""
    pub = session.declare_publisher(keys.bench(f"raw-{topic}-pong"), congestion_control=_BLOCK)
    sub = session.declare_subscriber(keys.bench(f"raw-{topic}-ping"))
    for sample in sub.handler:
        pub.put(sample.payload)


async def _echo_main() -> None:
    config = BusConfig.from_env()
    keys = Keys(config.cell)
    tcp = config.replace(shm_pool_bytes=0)  # shared memory off: every payload crosses the router's sockets
    raw = zenoh.open(tcp.to_zenoh())
    raw_shm = zenoh.open(config.to_zenoh())  # re-puts the shared-memory buffer it received
    for session, topic in ((raw, "small"), (raw, "large"), (raw_shm, "shmlarge")):
        threading.Thread(target=_raw_echo, args=(session, keys, topic), daemon=True).start()
    loop = asyncio.get_running_loop()
    for topic in ("small", "large"):  # raw zenoh with the minimal asyncio bridge, no codec
        apub = raw.declare_publisher(keys.bench(f"aio-{topic}-pong"), congestion_control=_BLOCK)
        raw.declare_subscriber(keys.bench(f"aio-{topic}-ping"), callback(
            lambda sample, apub=apub: loop.call_soon_threadsafe(apub.put, sample.payload)))
    raw_count = _Counter()
    raw.declare_subscriber(keys.bench("raw-flood"), callback(lambda _s: raw_count.hit()))
    async with open_bus(config, service=ECHO, alive=False) as bus, \
            open_bus(tcp, service=f"{ECHO}-tcp", alive=False) as bus_tcp:
        bus_count = _Counter()

        async def echo(topic: str, msg_type: type, bus=bus) -> None:
            pong = keys.bench(f"bus-{topic}-pong")  # the key once, not per message
            async for msg in bus.subscribe(keys.bench(f"bus-{topic}-ping"), msg_type, Queue(100)):
                await bus.publish(pong, msg, block=True)

        async def flood() -> None:
            async for _ in bus.subscribe(keys.bench("bus-flood"), Ping, Queue(1_000_000)):
                bus_count.hit()

        async def count(req: Ping) -> _Count:
            c = raw_count if req.seq == 0 else bus_count
            return _Count(t=0.0, n=c.n, first_s=c.first, last_s=c.last)

        bus.serve(keys.bench("count"), Ping, count)
        tasks = [asyncio.create_task(echo("small", Ping)), asyncio.create_task(echo("shmlarge", Frame)),
                 asyncio.create_task(echo("large", Frame, bus_tcp)), asyncio.create_task(flood())]
        await asyncio.sleep(0.3)  # declarations reach the router before we say ready
        bus.declare_alive()
        try:
            await asyncio.gather(*tasks)
        finally:
            raw.close()
            raw_shm.close()


# ------------------------------------------------------------------------------------------------ measuring side

def _percentiles(samples_ns: list[int]) -> tuple[float, float]:
    arr = np.asarray(samples_ns) / 1e3
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


class _RawPinger:
    """Raw zenoh round trips: put, then block on the reply channel (the plainest fast zenoh-python)."""

    def __init__(self, session: zenoh.Session, keys: Keys, topic: str, payload: bytes,
                 shm: SharedMemory | None = None) -> None:
        self.payload, self.shm = payload, shm
        self.pub = session.declare_publisher(keys.bench(f"raw-{topic}-ping"), congestion_control=_BLOCK)
        self.sub = session.declare_subscriber(keys.bench(f"raw-{topic}-pong"))

    def run(self, n: int) -> list[int]:
        """With `shm`, each put writes the payload into a fresh shared-memory buffer first (as the bus does)."""
        out = []
        put, recv, payload = self.pub.put, self.sub.handler.recv, self.payload
        wrap = self.shm.wrap if self.shm is not None else None
        for _ in range(n):
            start = time.perf_counter_ns()
            put(payload if wrap is None else wrap(payload))
            recv()
            out.append(time.perf_counter_ns() - start)
        return out

    def close(self) -> None:
        self.sub.undeclare()
        self.pub.undeclare()


class _BusPinger:
    """Bus round trips: publish a typed message, await the validated echo."""

    def __init__(self, bus, keys: Keys, topic: str, msg: Message) -> None:
        self.bus, self.msg = bus, msg
        self.key = keys.bench(f"bus-{topic}-ping")
        self.pong = bus.subscribe(keys.bench(f"bus-{topic}-pong"), type(msg), Queue(100))

    async def run(self, n: int) -> list[int]:
        """The echo comes back through the subscription's async iterator, as services consume messages;
        one deadline for the whole block (5 s + 50 ms per round trip) instead of a timer per message."""
        out = []
        publish, pong, key, msg = self.bus.publish, self.pong, self.key, self.msg
        async with asyncio.timeout(5.0 + 0.05 * n):
            for _ in range(n):
                start = time.perf_counter_ns()
                await publish(key, msg, block=True)
                await anext(pong)
                out.append(time.perf_counter_ns() - start)
        return out

    def close(self) -> None:
        self.shared = self.pong.stats.shared  # echoes that arrived through shared memory
        self.pong.close()


class _AioPinger:
    """Raw zenoh through the minimal asyncio bridge (callback -> call_soon_threadsafe -> future): the
    cost of asyncio itself, without the bus's codec, validation and bookkeeping."""

    def __init__(self, session: zenoh.Session, keys: Keys, topic: str, payload: bytes,
                 wait_for: bool = False) -> None:
        self.payload, self.wait_for = payload, wait_for
        self.loop = asyncio.get_running_loop()
        self.future: asyncio.Future | None = None
        self.pub = session.declare_publisher(keys.bench(f"aio-{topic}-ping"), congestion_control=_BLOCK)
        self.sub = session.declare_subscriber(keys.bench(f"aio-{topic}-pong"), callback(
            lambda sample: self.loop.call_soon_threadsafe(self._arrived, sample)))

    def _arrived(self, sample: zenoh.Sample) -> None:
        if self.future is not None and not self.future.done():
            self.future.set_result(sample.payload.to_bytes())

    async def run(self, n: int) -> list[int]:
        """The same waiting as _BusPinger's: one future per round trip (the bus's subscription parks on one
        too), one deadline for the whole block (asyncio.wait_for per message would add a future, a done
        callback, a timer and a loop pass per round trip to the anchor alone). wait_for=True is the anchor
        as it was measured before issue 15 (`raw_asyncio_wait_for_p50_us`, for comparing with old figures)."""
        if self.wait_for:
            return await self._run_wait_for(n)
        out = []
        loop, put, payload = self.loop, self.pub.put, self.payload
        async with asyncio.timeout(5.0 + 0.05 * n):
            for _ in range(n):
                start = time.perf_counter_ns()
                future = self.future = loop.create_future()
                put(payload)
                await future
                out.append(time.perf_counter_ns() - start)
        return out

    async def _run_wait_for(self, n: int) -> list[int]:
        out = []
        for _ in range(n):
            start = time.perf_counter_ns()
            self.future = self.loop.create_future()
            self.pub.put(self.payload)
            await asyncio.wait_for(self.future, 5.0)
            out.append(time.perf_counter_ns() - start)
        return out

    def close(self) -> None:
        self.sub.undeclare()
        self.pub.undeclare()


async def _interleaved(pingers: dict, n: int, blocks: int = 10) -> tuple[dict[str, list[int]], dict[str, float]]:
    """Round trips of every pinger in alternating blocks, so all see the same machine load; a warm-up
    block of each is discarded. Also the CPU time this process spent per round trip (all its threads,
    zenoh's included): unlike the wall-clock figures it hardly moves with the machine's load."""
    await asyncio.sleep(0.3)
    per_block = max(1, n // blocks)
    samples: dict[str, list[int]] = {name: [] for name in pingers}
    cpu_ns = dict.fromkeys(pingers, 0)
    for block in range(blocks + 1):
        for name, pinger in pingers.items():
            cpu = time.process_time_ns()
            got = pinger.run(per_block)
            got = await got if asyncio.iscoroutine(got) else got
            if block:
                cpu_ns[name] += time.process_time_ns() - cpu
                samples[name] += got
    for pinger in pingers.values():
        pinger.close()
    return samples, {name: cpu_ns[name] / 1e3 / max(1, len(samples[name])) for name in pingers}


async def _throughputs(bus, raw: zenoh.Session, keys: Keys, n: int) -> tuple[float, float]:
    payload = encode(small_ping())
    pub = raw.declare_publisher(keys.bench("raw-flood"), congestion_control=zenoh.CongestionControl.BLOCK)
    await asyncio.sleep(0.2)
    for _ in range(n):
        pub.put(payload)
    msg = small_ping()
    for _ in range(n):
        await bus.publish(keys.bench("bus-flood"), msg, block=True)
    await asyncio.sleep(0.5)
    rates = []
    for which in (0, 1):
        c = await bus.request(keys.bench("count"), Ping(t=0.0, seq=which, sent_ns=0), _Count, timeout=5.0)
        rates.append(c.n / (c.last_s - c.first_s) if c.n > 1 and c.last_s > c.first_s else 0.0)
    return rates[0], rates[1]


async def _measure(quick: bool) -> dict:
    n_small, n_large, n_flood = (300, 60, 5000) if quick else (3000, 400, 50000)
    cell = f"bench{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "MF_CELL": cell, "MF_LOG_LEVEL": "WARNING"}
    # Set-up before anything is timed: blocking calls in the coroutine are harmless here.
    repo = str(Path(__file__).resolve().parents[2])  # noqa: ASYNC240
    router = subprocess.Popen([sys.executable, "-m", "services.nodes.router"], cwd=repo,  # noqa: ASYNC220
                              env={**env, "MF_ZENOH_MODE": "router", "MF_ZENOH_LISTEN": endpoint})
    echo = subprocess.Popen([sys.executable, "-m", "services.bench.bus", "--echo"], cwd=repo,  # noqa: ASYNC220
                            env={**env, "MF_ZENOH_MODE": "client", "MF_ZENOH_CONNECT": endpoint})
    config = BusConfig(cell=cell, mode="client", connect=(endpoint,))
    keys = Keys(cell)
    try:
        # Wait for the condition, not a time: the router listens (a loaded machine starts it slowly).
        port, deadline = int(endpoint.rsplit(":", 1)[1]), time.monotonic() + 30
        while not await tcp_open("127.0.0.1", port, 0.5):
            if time.monotonic() > deadline or router.poll() is not None:
                raise RuntimeError(f"the bench's router never listened on {endpoint}")
            await asyncio.sleep(0.05)
        tcp = config.replace(shm_pool_bytes=0)
        raw = await asyncio.to_thread(zenoh.open, tcp.to_zenoh())
        raw_shm = await asyncio.to_thread(zenoh.open, config.to_zenoh())
        shm_pool = SharedMemory()
        async with open_bus(config, service="bench", alive=False) as bus, \
                open_bus(tcp, service="bench-tcp", alive=False) as bus_tcp:
            deadline = time.monotonic() + 20
            while ECHO not in await bus.alive(0.5):
                if time.monotonic() > deadline or echo.poll() is not None:
                    raise RuntimeError("the bench echo process did not come up")
                await asyncio.sleep(0.1)
            small, large = small_ping(), large_frame()
            small_bytes, large_bytes = encode(small), encode(large)
            got, cpu_small = await _interleaved({
                "raw": _RawPinger(raw, keys, "small", small_bytes),
                "aio": _AioPinger(raw, keys, "small", small_bytes),
                "aio_wait_for": _AioPinger(raw, keys, "small", small_bytes, wait_for=True),
                "bus": _BusPinger(bus, keys, "small", small)}, n_small)
            raw_small, aio_small, aio_wf_small, bus_small = (
                _percentiles(got[k]) for k in ("raw", "aio", "aio_wait_for", "bus"))
            bus_shm_pinger = _BusPinger(bus, keys, "shmlarge", large)
            got, _ = await _interleaved({
                "raw": _RawPinger(raw, keys, "large", large_bytes),
                "aio": _AioPinger(raw, keys, "large", large_bytes),
                "bus": _BusPinger(bus_tcp, keys, "large", large),
                "bus_shm": bus_shm_pinger,
                "raw_shm": _RawPinger(raw_shm, keys, "shmlarge", large_bytes, shm_pool)}, n_large)
            raw_large, aio_large, bus_large, bus_shm_large, raw_shm_large = (
                _percentiles(got[k]) for k in ("raw", "aio", "bus", "bus_shm", "raw_shm"))
            shared_in = bus_shm_pinger.shared
            raw_rate, bus_rate = await _throughputs(bus, raw, keys, n_flood)
            sent_shm = bus.shm.sent if bus.shm is not None else 0
        raw.close()
        raw_shm.close()
        shm_pool.close()
    finally:
        for proc in (echo, router):
            proc.terminate()
        for proc in (echo, router):
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
    return {
        "small_bytes": len(encode(small)), "large_bytes": len(encode(large)),
        "raw_p50_us": round(raw_small[0], 1), "raw_p99_us": round(raw_small[1], 1),
        "bus_p50_us": round(bus_small[0], 1), "bus_p99_us": round(bus_small[1], 1),
        "overhead_ratio_p50": round(bus_small[0] / raw_small[0], 3),
        "raw_asyncio_p50_us": round(aio_small[0], 1), "raw_asyncio_p99_us": round(aio_small[1], 1),
        "overhead_ratio_p50_vs_raw_asyncio": round(bus_small[0] / aio_small[0], 3),
        "raw_asyncio_wait_for_p50_us": round(aio_wf_small[0], 1),
        "overhead_ratio_p50_vs_raw_asyncio_wait_for": round(bus_small[0] / aio_wf_small[0], 3),
        "raw_cpu_us_per_rt": round(cpu_small["raw"], 1), "raw_asyncio_cpu_us_per_rt": round(cpu_small["aio"], 1),
        "bus_cpu_us_per_rt": round(cpu_small["bus"], 1),
        "cpu_ratio_vs_raw_asyncio": round(cpu_small["bus"] / cpu_small["aio"], 3),
        "raw_msgs_per_s": round(raw_rate), "bus_msgs_per_s": round(bus_rate),
        "raw_p50_us_300kb": round(raw_large[0], 1), "raw_p99_us_300kb": round(raw_large[1], 1),
        "bus_p50_us_300kb": round(bus_large[0], 1), "bus_p99_us_300kb": round(bus_large[1], 1),
        "overhead_ratio_p50_300kb": round(bus_large[0] / raw_large[0], 3),
        "raw_asyncio_p50_us_300kb": round(aio_large[0], 1),
        "bus_p50_us_300kb_shm": round(bus_shm_large[0], 1), "bus_p99_us_300kb_shm": round(bus_shm_large[1], 1),
        "raw_shm_p50_us_300kb": round(raw_shm_large[0], 1),
        "ratio_300kb_shm_vs_raw_tcp": round(bus_shm_large[0] / raw_large[0], 3),
        "bus_shm_frames_sent": sent_shm, "bus_shm_frames_received": shared_in,
        "round_trips_small": n_small, "round_trips_large": n_large, "flood_messages": n_flood,
    }


def measure(quick: bool = False) -> dict:
    """Figures of one side-by-side run (see the module docstring), on the loop services run on."""
    with asyncio.Runner(loop_factory=loop_factory()) as runner:
        figures = runner.run(_measure(quick))
    figures["event_loop"] = os.environ.get("MF_EVENT_LOOP", "") or ("uvloop" if loop_factory() else "asyncio")
    return figures


if __name__ == "__main__":
    if sys.argv[1:] == ["--echo"]:
        sys.exit(run(_echo_main))
    import json
    print(json.dumps(measure(quick="--quick" in sys.argv)))
