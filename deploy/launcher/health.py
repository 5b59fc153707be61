"""Health checks of compose services: liveliness (the service's token is alive), a TCP port probe, or a command.

A compose `healthcheck.test` of the form `["CMD", "python", "-m", "deploy.probe", KIND, ARG]` means the
same inside docker (deploy/probe.py runs it) and here, where the launcher evaluates it in-process:

    deploy.probe tcp HOST:PORT     healthy while HOST:PORT accepts a TCP connection (router, rerun hub)
    deploy.probe alive SERVICE     healthy while a liveliness token mf/<cell>/health/SERVICE/<pid>/<zid> is
                                   alive; the launcher requires the pid of the process it started (a token
                                   of the same name from another process does not count, and is reported
                                   as a duplicate)

Any other test (`CMD ...`, `CMD-SHELL ...`, a string) runs as a command: healthy when it exits 0 in time.
`["NONE"]` or `disable: true` turns the check off.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
from dataclasses import dataclass
from typing import Any

from deploy.launcher.errors import ComposeError
from deploy.launcher.values import parse_duration

PROBE_MODULE = "deploy.probe"
KINDS = ("tcp", "alive", "cmd")


@dataclass(frozen=True)
class Healthcheck:
    """One service's check. Timing as compose: `interval` between checks once healthy, `timeout` per
    check, `retries` consecutive failures to become unhealthy, failures during `start_period` not
    counted. `start_interval` is the period until the first success: compose's default is 5 s; ours
    is 0.2 s because the in-process probes cost microseconds and start-up time is what a user waits on."""

    kind: str
    target: tuple[str, ...]
    interval: float = 30.0
    timeout: float = 30.0
    retries: int = 3
    start_period: float = 0.0
    start_interval: float = 0.2

    @property
    def describe(self) -> str:
        if self.kind == "tcp":
            return f"tcp {self.target[0]}:{self.target[1]}"
        return f"{self.kind} {' '.join(self.target)}"


def parse_healthcheck(spec: Any, where: str) -> Healthcheck | None:
    """A Healthcheck from a compose `healthcheck` mapping (None when absent or disabled)."""
    if spec is None:
        return None
    if not isinstance(spec, dict):
        raise ComposeError(f"{where}: must be a mapping with a 'test'")
    unknown = set(spec) - {"test", "interval", "timeout", "retries", "start_period", "start_interval", "disable"}
    if unknown:
        raise ComposeError(f"{where}: unknown key {sorted(unknown)[0]!r}")
    if spec.get("disable") is True:
        return None
    test = spec.get("test")
    if isinstance(test, str):
        test = ["CMD-SHELL", test]
    if not isinstance(test, list) or not test or not all(isinstance(t, str) for t in test):
        raise ComposeError(f"{where}.test: must be a string or a list like ['CMD', 'prog', 'arg']")
    if test == ["NONE"]:
        return None
    kind, target = _classify(test, f"{where}.test")
    retries = spec.get("retries", 3)
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 1:
        raise ComposeError(f"{where}.retries: {retries!r} must be an integer >= 1")
    times = {key: parse_duration(spec[key], f"{where}.{key}")
             for key in ("interval", "timeout", "start_period", "start_interval") if key in spec}
    return Healthcheck(kind, target, retries=retries, **times)


def _classify(test: list[str], where: str) -> tuple[str, tuple[str, ...]]:
    head, argv = test[0], test[1:]
    if head == "CMD-SHELL":
        if len(argv) != 1:
            raise ComposeError(f"{where}: CMD-SHELL takes one command string")
        return "cmd", ("/bin/sh", "-c", argv[0])
    if head != "CMD" or not argv:
        raise ComposeError(f"{where}: must start with 'CMD' or 'CMD-SHELL' (or be ['NONE'])")
    if PROBE_MODULE in argv and argv.index(PROBE_MODULE) > 0 and argv[argv.index(PROBE_MODULE) - 1] == "-m":
        kind, *args = argv[argv.index(PROBE_MODULE) + 1:] or [""]
        if kind == "tcp" and len(args) == 1:
            host, _, port = args[0].rpartition(":")
            if host and port.isdigit() and 0 < int(port) < 65536:
                return "tcp", (host, port)
        if kind == "alive" and len(args) == 1 and args[0]:
            return "alive", (args[0],)
        raise ComposeError(f"{where}: deploy.probe takes 'tcp HOST:PORT' or 'alive SERVICE', got {args!r}"
                           if kind in ("tcp", "alive") else f"{where}: unknown deploy.probe kind {kind!r}")
    return "cmd", tuple(argv)


async def tcp_open(host: str, port: int, timeout: float) -> bool:
    """Whether host:port accepts a TCP connection within `timeout` s."""
    try:
        _, writer = await asyncio.wait_for(asyncio.open_connection(host, port), timeout)
    except (OSError, asyncio.TimeoutError):
        return False
    writer.close()
    with contextlib.suppress(Exception):
        await writer.wait_closed()
    return True


async def command_ok(argv: tuple[str, ...], timeout: float, cwd: str, env: dict[str, str]) -> bool:
    """Whether a check command exits 0 within `timeout` s (its process group is killed otherwise)."""
    try:
        proc = await asyncio.create_subprocess_exec(*argv, cwd=cwd, env=env, start_new_session=True,
                                                    stdout=asyncio.subprocess.DEVNULL,
                                                    stderr=asyncio.subprocess.DEVNULL)
    except OSError:
        return False
    try:
        return await asyncio.wait_for(proc.wait(), timeout) == 0
    except asyncio.TimeoutError:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        await proc.wait()
        return False


async def check(hc: Healthcheck, alive: AliveSet, cwd: str, env: dict[str, str], pid: int | None = None) -> bool:
    """One evaluation of a healthcheck; an alive check holds only for a token of process `pid` (when given)."""
    if hc.kind == "tcp":
        return await tcp_open(hc.target[0], int(hc.target[1]), hc.timeout)
    if hc.kind == "alive":
        return alive.holds(hc.target[0], pid)
    return await command_ok(hc.target, hc.timeout, cwd, env)


def token_holds(members: dict, service: str, pid: int | None) -> bool:
    """Whether `members` (service -> bus.health.Incarnations) has a token of `service` held by `pid`
    (by any process when pid is None)."""
    return any(pid is None or inc.pid == pid for inc in members.get(service, ()))


async def alive_now(bus_env: dict[str, str], timeout: float = 1.0) -> dict:
    """The services alive in the cell now (one liveliness query): service -> the Incarnations (pid, zenoh
    id) holding its tokens, for `status` and deploy/probe.py. Raises bus.errors.BusError when no router
    answers."""
    from bus.config import BusConfig
    from bus.session import open_bus

    config = BusConfig.from_env(bus_env).client_of_router("observer")  # read-only identity with credentials
    config = config.replace(connect_timeout_s=min(config.connect_timeout_s, timeout))
    async with open_bus(config, service="status", alive=False) as bus:
        return await bus.members(timeout)


class AliveSet:
    """The services alive in one cell, kept current by a liveliness watch on the launcher's own bus.

    The bus is opened lazily (the router it connects to is itself a service of the stack) and reopened
    after a failure; until it is open nothing is alive."""

    def __init__(self, bus_env: dict[str, str]) -> None:
        self._bus_env = bus_env
        self._alive: set[str] = set()
        self._live = None  # the liveliness watch while the bus is open (it knows each token's process)
        self._task: asyncio.Task | None = None
        self._changed = asyncio.Event()
        self.error: str | None = None

    def __contains__(self, service: str) -> bool:
        self._ensure()
        return service in self._alive

    def incarnations(self, service: str) -> set:
        """The processes (bus.health.Incarnation) holding `service`'s tokens now."""
        self._ensure()
        return set() if self._live is None else self._live.incarnations(service)

    def holds(self, service: str, pid: int | None) -> bool:
        """Whether a token of `service` is held by process `pid` (any process when pid is None)."""
        return token_holds({service: self.incarnations(service)}, service, pid)

    async def wait_change(self, timeout: float) -> None:
        """Return at the next change of the alive set, or after `timeout` s."""
        self._ensure()
        event = self._changed
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(event.wait(), timeout)

    def _update(self, service: str, alive: bool) -> None:
        (self._alive.add if alive else self._alive.discard)(service)
        self._wake()

    def _wake(self) -> None:
        self._changed.set()
        self._changed = asyncio.Event()

    def _ensure(self) -> None:
        if self._task is None or self._task.done():
            self._task = asyncio.get_running_loop().create_task(self._watch(), name="liveliness")

    async def _watch(self) -> None:
        from bus.config import BusConfig  # zenoh loads only when a check needs it
        from bus.session import open_bus

        async with contextlib.AsyncExitStack() as stack:
            try:
                config = BusConfig.from_env(self._bus_env)
                bus = await stack.enter_async_context(open_bus(config, service="launcher", alive=False))
            except Exception as exc:  # the router may not listen yet: the next check retries
                self.error = str(exc)
                await asyncio.sleep(0.5)
                return
            self.error = None
            watch = bus.watch_alive()
            stack.callback(watch.close)
            self._live = watch
            watch.on_token = self._wake  # a second token of a name, or one of two gone: checks look again
            try:
                async for service, alive in watch:
                    self._update(service, alive)
            finally:
                self._live = None

    async def aclose(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
