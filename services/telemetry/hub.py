"""The Rerun hub with bounded memory: `python -m services.telemetry.hub --port P --server-memory-limit L --save F`.

Why not `rerun --serve-grpc --server-memory-limit L --save F` (what compose ran before): measured with rerun
0.41, the gRPC proxy on its own keeps to its limit (a stack-like mix of scalar rows, text and small images
at ~1.2 MB/s of recording, L = 16MB: 60 -> 67.5 MiB and flat), but the --save path holds on to memory in
proportion to what it has written (0.5 MiB per MB saved for that mix, ~1.5 for a stack's many small chunks;
the same with mimalloc's purging, MIMALLOC_PURGE_DELAY=0), in the proxy's process or in a separate
`rerun --save F URL`: that is the ~0.3 MiB/s a stack's hub grew by beyond its limit. The binary has no
bound for it, so this module bounds it:

- the proxy: `rerun --serve-grpc --bind B --port P --server-memory-limit L` (no --save), the address every
  service and late viewer connects to; it is never restarted while the hub runs (a restart would cut the
  services' connections and lose what they send meanwhile);
- the saver: `rerun --save SEGMENT --bind 127.0.0.1 --port <free> <proxy url>`, a client of the proxy that
  writes everything it forwards. When its RSS passes `--saver-rss-limit` (S, at least min_saver_bytes(L):
  `auto`) it rolls: it is let finish what it was sent (its file quiet for QUIET_S), stopped, and a new
  saver starts on the next segment (F, then F's stem + `.1.rrd`, `.2.rrd`, ...). The proxy sends a new
  saver its buffered history as it does a late viewer (the last L bytes: minutes of a stack's telemetry),
  which covers what the old one had not written and what came in between; so consecutive segments overlap
  by up to L of data: the same chunks (same chunk ids) twice, which a viewer's store takes once
  (`segments()` lists the segments in order, `read_chunks()` drops the repeats). A saver that dies is
  replaced the same way.

So the hub's resident memory (this supervisor + proxy + its one saver) is bounded by L + S + HUB_OVERHEAD_MIB
(hub_bound_bytes).

Both children run in process groups of their own, so the launcher's stop signal to the hub's group reaches
this supervisor alone, which then stops them in order: it waits (up to DRAIN_S) until the saver has
written what it was sent (its file quiet for QUIET_S), stops the saver (SIGINT: it closes its file), then
the proxy. They also get SIGKILL should this supervisor die without that (PR_SET_PDEATHSIG), so nothing
outlives the hub. The proxy exiting ends the hub with exit 1 (compose restarts it: on-failure).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

log = logging.getLogger(__name__)

SAVER_BASE_MIB = 48  # a saver's RSS at start (39-45 MiB measured)
REPLAY_FACTOR = 2  # MiB a saver holds per MB it has written or been replayed: 0.5 (images, few big chunks) to
# ~1.5 (a stack's telemetry, many small chunks) measured; 2 so that a replayed buffer never starts it near S
ROLL_ROOM_MIB = 64  # what a saver may grow by, at least, after its replay, before it rolls
HUB_OVERHEAD_MIB = 110  # the proxy's own 60-75 MiB (beyond its buffer L) + this supervisor's ~15 + margin
CHECK_S = 0.5  # how often the saver's RSS is read: at <= a few MB/s of telemetry it grows < 1 MiB per check
QUIET_S = 1.0  # a saver whose file has not grown for this long has written all it was sent (services flush
# every BATCH_TICK = 2 s, services/telemetry/sink.py, so a caught-up saver is idle between their batches)
DRAIN_S = 10.0  # at stop, how long the saver may take to catch up (compose's stop_grace_period: 15 s)
ROLL_DRAIN_S = 5.0  # at a roll, how long the old saver may take to go quiet; the new one's replay of the
# proxy's buffer (L bytes: minutes of a stack's telemetry) covers whatever it still lagged by
_UNITS = {"": 1, "B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "KIB": 2**10, "MIB": 2**20, "GIB": 2**30}


def parse_bytes(text: str) -> int:
    """'64MB' -> 64_000_000, '1GiB' -> 2**30 (rerun's units, case-insensitive); ValueError naming the text."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([A-Za-z]*)\s*", str(text))
    if not m or m.group(2).upper() not in _UNITS:
        raise ValueError(f"not a memory size (e.g. 64MB, 1GiB): {text!r}")
    return int(float(m.group(1)) * _UNITS[m.group(2).upper()])


def min_saver_bytes(server_limit: str) -> int:
    """The least saver limit that cannot roll in a loop: a new saver is sent the proxy's whole buffer (up to
    the server limit L) as it connects and holds up to REPLAY_FACTOR times that, so it must start below its
    limit with room to grow: base + REPLAY_FACTOR x L + ROLL_ROOM_MIB."""
    return (SAVER_BASE_MIB + ROLL_ROOM_MIB) * 2**20 + REPLAY_FACTOR * parse_bytes(server_limit)


def saver_bytes(server_limit: str, saver_limit: str) -> int:
    """The saver limit in bytes: `auto` is min_saver_bytes; a smaller one is refused, naming both."""
    least = min_saver_bytes(server_limit)
    if str(saver_limit).strip().lower() == "auto":
        return least
    value = parse_bytes(saver_limit)
    if value < least:
        raise ValueError(f"saver limit {saver_limit!r} is below {least / 2**20:.0f} MiB, the least that a saver "
                         f"started with the proxy's {server_limit!r} buffer stays under (or give 'auto')")
    return value


def hub_bound_bytes(server_limit: str, saver_limit: str) -> int:
    """What the hub's whole resident memory stays within: L + S + HUB_OVERHEAD_MIB. The proxy holds its
    buffer L, the one saver (one at a time: a roll stops the old before the next starts) up to S; S is
    checked each CHECK_S, and a saver grows < 1 MiB in that at a stack's rates."""
    return parse_bytes(server_limit) + saver_bytes(server_limit, saver_limit) + HUB_OVERHEAD_MIB * 2**20


def segment_path(save: Path, index: int) -> Path:
    """The recording's `index`-th segment: run.rrd, run.1.rrd, run.2.rrd, ..."""
    save = Path(save)
    return save if index == 0 else save.with_name(f"{save.stem}.{index}{save.suffix}")


def segments(save: Path) -> list[Path]:
    """The segments of the recording saved at `save`, in the order they were written."""
    out, i = [], 0
    while segment_path(save, i).exists():
        out.append(segment_path(save, i))
        i += 1
    return out


def read_chunks(save: Path):
    """Every chunk of the recording (all segments), each chunk id once (segments overlap by the proxy's
    buffer). A hub-written segment has no footer: it is streamed (rerun.chunk.RrdReader)."""
    import warnings

    import rerun as rr

    seen = set()
    for path in segments(save):
        with warnings.catch_warnings():  # "no footer/manifest": a streamed file is read whole, as it must be
            warnings.filterwarnings("ignore", message="RRD file has no footer")
            reader = rr.chunk.RrdReader(path)
        for chunk in reader.stream():
            if chunk.id in seen:
                continue
            seen.add(chunk.id)
            yield chunk


def rerun_binary() -> str:
    """The rerun binary itself (the pip package's `rerun` is a Python wrapper: one process more)."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec and spec.origin:
        candidate = Path(spec.origin).parent / "rerun"
        if candidate.is_file():
            return str(candidate)
    found = shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun binary: neither the rerun_cli package nor `rerun` on PATH")
    return found


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def rss_bytes(pid: int) -> int:
    """Resident bytes of `pid` (0 once it is gone): /proc/<pid>/statm, cheap enough to read every second."""
    try:
        with open(f"/proc/{pid}/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, IndexError, ValueError):
        return 0


def _child_setup() -> None:
    """In the child before exec: a process group of its own; SIGKILL when the supervisor dies."""
    os.setsid()
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


class Hub:
    """The proxy and the rolling saver (see the module docstring)."""

    def __init__(self, binary: str, bind: str, port: int, server_limit: str, save: Path, saver_limit: str):
        self.binary, self.bind, self.port = binary, bind, port
        self.server_limit, self.save = server_limit, Path(save)
        self.saver_limit = saver_bytes(server_limit, saver_limit)  # a bad size fails here, named
        self.proxy: subprocess.Popen | None = None
        self.saver: subprocess.Popen | None = None
        self.segment = -1
        self.rolls = 0
        self._stop = threading.Event()

    @property
    def host(self) -> str:
        """Where this host reaches the proxy (a wildcard bind is reached on loopback)."""
        return "127.0.0.1" if self.bind in ("0.0.0.0", "::", "") else self.bind

    @property
    def url(self) -> str:
        return f"rerun+http://{self.host}:{self.port}/proxy"

    def _spawn(self, argv: list[str]) -> subprocess.Popen:
        return subprocess.Popen(argv, preexec_fn=_child_setup, stdin=subprocess.DEVNULL)

    def start_proxy(self) -> None:
        self.proxy = self._spawn([self.binary, "--serve-grpc", "--bind", self.bind, "--port", str(self.port),
                                  "--server-memory-limit", self.server_limit])
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:  # the saver connects only once the proxy listens
            if self.proxy.poll() is not None:
                raise RuntimeError(f"the rerun proxy exited with {self.proxy.returncode} at start")
            with contextlib.suppress(OSError), socket.create_connection((self.host, self.port), timeout=1.0):
                return
            time.sleep(0.1)
        raise RuntimeError(f"the rerun proxy did not listen on port {self.port} within 30 s")

    def start_saver(self) -> subprocess.Popen:
        """A saver on the next segment; the segment file is created empty first, so it exists at once."""
        self.segment += 1
        path = segment_path(self.save, self.segment)
        path.parent.mkdir(parents=True, exist_ok=True)
        return self._spawn([self.binary, "--save", str(path), "--bind", "127.0.0.1", "--port",
                            str(free_port()), self.url])

    def roll(self) -> None:
        """Let the saver write what it was sent (its file quiet for QUIET_S, at most ROLL_DRAIN_S), stop it,
        and start the next one on the next segment: the proxy replays its buffer (the last L bytes) to it as
        it connects, which covers whatever the old one had not written and what came in between."""
        old = self.saver
        path = segment_path(self.save, self.segment)
        watch = _Retiring(old, path)
        deadline = time.monotonic() + ROLL_DRAIN_S
        while time.monotonic() < deadline and not watch.quiet() and not self._stop.is_set():
            time.sleep(0.1)
        log.info("hub: saver at %.0f MiB: rolling from %s to the next segment", rss_bytes(old.pid) / 2**20,
                 path.name)
        _end(old, signal.SIGINT, DRAIN_S)
        self.saver = self.start_saver()
        self.rolls += 1

    def run(self) -> int:
        self.start_proxy()
        self.saver = self.start_saver()
        while not self._stop.wait(CHECK_S):
            if self.proxy.poll() is not None:
                log.error("hub: the rerun proxy exited with %s", self.proxy.returncode)
                self.shutdown()
                return 1
            if self.saver.poll() is not None:
                log.warning("hub: the saver exited with %s; starting another", self.saver.returncode)
                self.saver = self.start_saver()
            elif rss_bytes(self.saver.pid) > self.saver_limit:
                self.roll()
        self.shutdown()
        return 0

    def request_stop(self, *_args) -> None:
        self._stop.set()

    def shutdown(self) -> None:
        """Let the savers write what they were sent (their files stop growing for QUIET_S; at most DRAIN_S),
        then stop them and the proxy."""
        if self.saver is not None:
            watch = _Retiring(self.saver, segment_path(self.save, self.segment))
            deadline = time.monotonic() + DRAIN_S
            while time.monotonic() < deadline and self.saver.poll() is None and not watch.quiet():
                time.sleep(0.1)
            _end(self.saver, signal.SIGINT, DRAIN_S)
            self.saver = None
        if self.proxy is not None:
            _end(self.proxy, signal.SIGTERM, DRAIN_S)


class _Retiring:
    """A saver and its segment, watched until its file stops growing (at a roll or at stop)."""

    def __init__(self, proc: subprocess.Popen, path: Path):
        self.proc, self.path, self.since = proc, path, time.monotonic()
        self._size, self._changed = -1, time.monotonic()

    def age(self) -> float:
        return time.monotonic() - self.since

    def quiet(self) -> bool:
        """True once the file has kept its size for QUIET_S (checked at each call)."""
        size = self.path.stat().st_size if self.path.exists() else 0
        if size != self._size:
            self._size, self._changed = size, time.monotonic()
        return time.monotonic() - self._changed >= QUIET_S


def _end(proc: subprocess.Popen | None, sig: int, grace: float) -> None:
    if proc is None or proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        proc.send_signal(sig)
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        proc.wait()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.telemetry.hub", description=__doc__.splitlines()[0])
    parser.add_argument("--bind", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=9876)
    parser.add_argument("--server-memory-limit", default="512MB", help="the proxy's buffer for late viewers")
    parser.add_argument("--saver-rss-limit", default="auto",
                        help="the saver rolls to a new segment beyond this (auto: the least safe, min_saver_bytes)")
    parser.add_argument("--save", type=Path, required=True, help="the recording (first segment)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        hub = Hub(rerun_binary(), args.bind, args.port, args.server_memory_limit, args.save, args.saver_rss_limit)
    except (ValueError, FileNotFoundError) as exc:
        parser.error(str(exc))
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, hub.request_stop)
    try:
        return hub.run()
    finally:
        hub.shutdown()


if __name__ == "__main__":
    sys.exit(main())
