"""One compose service as a supervised local process: its own process group, logs, restarts, health, stop.

A service's process group plays the part of its container: when the leader exits (crash or stop), what
is left of the group is ended too (SIGTERM, then SIGKILL after the grace period), so a restart never
leaves a stray child behind. Processes are started with subprocess (fork + exec at once), never by a
bare fork, so nothing inherits a zenoh session (PLATFORM.md).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import psutil

from deploy.launcher.compose import Backoff, Service
from deploy.launcher.health import AliveSet, check
from deploy.launcher.logs import LogSink
from deploy.launcher.state import start_time


def resolve_program(argv: tuple[str, ...]) -> list[str]:
    """argv with its program found: `python` is this interpreter; others are looked up next to it
    (the virtual environment's bin: mirrorfield, rerun), then on PATH."""
    program = argv[0]
    if program in ("python", "python3"):
        return [sys.executable, *argv[1:]]
    if "/" not in program:
        beside = Path(sys.executable).parent / program
        found = str(beside) if beside.is_file() and os.access(beside, os.X_OK) else shutil.which(program)
        if found:
            return [found, *argv[1:]]
    return list(argv)


def group_alive(pgid: int) -> bool:
    """Whether any process (zombies aside) is still in process group `pgid`."""
    for proc in psutil.process_iter(["status"]):
        with contextlib.suppress(psutil.Error, OSError):
            if proc.info["status"] != psutil.STATUS_ZOMBIE and os.getpgid(proc.pid) == pgid:
                return True
    return False


async def end_group(pgid: int, sig: int, grace: float) -> None:
    """Send `sig` to the group, wait up to `grace` s for it to empty, then SIGKILL what is left."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)
    deadline = time.monotonic() + grace
    while group_alive(pgid):
        if time.monotonic() >= deadline:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pgid, signal.SIGKILL)
            return
        await asyncio.sleep(0.05)


ZOMBIE_GRACE_S = 1.0  # a leader left a zombie this long has no waiter: asyncio's child watcher missed its exit
STATUS_LOST = 255
"""The exit code reported for a process that is gone (reaped) while its returncode never reached the loop."""


async def wait_exit(proc: asyncio.subprocess.Process, timeout: float | None = None) -> int | None:
    """The exit status once the process itself has exited (None after `timeout` s). Not proc.wait():
    on Python 3.11 that also waits until every holder of the output pipe (a child) has closed it.

    asyncio's child watcher (a thread blocked in waitpid) reaps the process and sets its returncode. Two
    ways that was seen to fail in loaded CI runs, each handled after ZOMBIE_GRACE_S: the process stays a
    zombie (nobody waiting for it): it is reaped here and its status taken from that; or the process is
    gone (reaped) but its returncode never arrives (a killed camera's exit never noticed, the launcher
    waiting for ever): STATUS_LOST is returned, so the restart policy still runs."""
    deadline = None if timeout is None else time.monotonic() + timeout
    zombie_since: float | None = None
    gone_since: float | None = None
    next_look = time.monotonic() + 0.5
    while proc.returncode is None:
        now = time.monotonic()
        if deadline is not None and now >= deadline:
            return None
        if now >= next_look:
            next_look = now + 0.5
            status = _status(proc.pid)
            zombie_since = (zombie_since or now) if status == "zombie" else None
            gone_since = (gone_since or now) if status == "gone" else None
            if zombie_since is not None and now - zombie_since >= ZOMBIE_GRACE_S:
                code = _reap(proc.pid)
                if code is not None:
                    return code
            if gone_since is not None and now - gone_since >= ZOMBIE_GRACE_S and proc.returncode is None:
                return STATUS_LOST
        await asyncio.sleep(0.02)
    return proc.returncode


def _status(pid: int) -> str:
    """"zombie", "gone" (no such process: reaped) or "alive"."""
    try:
        return "zombie" if psutil.Process(pid).status() == psutil.STATUS_ZOMBIE else "alive"
    except psutil.NoSuchProcess:
        return "gone"
    except psutil.Error:
        return "alive"


def _reap(pid: int) -> int | None:
    """Reap exited child `pid` (its exit code, negative for a signal), or None if it is not ours to reap."""
    try:
        done, status = os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:  # the watcher got there first: its returncode is on its way
        return None
    return os.waitstatus_to_exitcode(status) if done == pid else None


class ServiceRunner:
    """Runs one service until stop(): waits for its dependencies, starts it, restarts it per policy."""

    def __init__(self, service: Service, logs: LogSink, alive: AliveSet, backoff: Backoff,
                 on_change: Callable[[], None]) -> None:
        self.service = service
        self.logs = logs
        self.alive = alive
        self.backoff = backoff
        self.on_change = on_change
        self.state = "waiting"  # waiting | running | restarting | exited | stopped
        self.pid: int | None = None
        self.create_time: float | None = None
        self.exit_code: int | None = None
        self.restarts = 0
        self.healthy: bool | None = None  # None: no healthcheck
        self.started = asyncio.Event()
        self.became_healthy = asyncio.Event()
        self.completed = asyncio.Event()  # the process exited and will not run again
        self._stopping = asyncio.Event()
        self._proc: asyncio.subprocess.Process | None = None

    # -- what the state file and status show
    def snapshot(self) -> dict:
        return {"state": self.state, "pid": self.pid, "pgid": self.pid, "create_time": self.create_time,
                "exit_code": self.exit_code, "restarts": self.restarts, "healthy": self.healthy}

    @property
    def ready(self) -> bool:
        """Started and, with a healthcheck, healthy; or finished with exit 0 and no restart due."""
        if self.completed.is_set():
            return self.exit_code == 0
        return self.state == "running" and self.healthy is not False

    def _set(self, **changes) -> None:
        for key, value in changes.items():
            setattr(self, key, value)
        self.on_change()

    # -- the supervision loop
    async def run(self, deps: dict[str, ServiceRunner]) -> None:
        for dep in self.service.depends_on:
            runner = deps.get(dep.service)
            if runner is None:  # not selected: it runs elsewhere (compose `required: false`, or `up --no-deps`)
                continue
            event = {"service_started": runner.started, "service_healthy": runner.became_healthy,
                     "service_completed_successfully": runner.completed}[dep.condition]
            if not await self._until(event.wait()):
                return
            if dep.condition == "service_completed_successfully" and runner.exit_code != 0:
                self.logs.event(self.service.name, f"not started: {dep.service} exited {runner.exit_code}")
                self._set(state="exited")
                self.completed.set()
                return
        failures = 0
        while not self._stopping.is_set():
            began = time.monotonic()
            code = await self._run_once()
            if self._stopping.is_set():
                break
            if time.monotonic() - began >= self.backoff.reset_after:
                failures = 0
            if not self.service.restart.should_restart(code, self.restarts):
                self.logs.event(self.service.name, f"exited with {code}; restart policy "
                                f"'{self.service.restart.mode}': not restarted")
                self._set(state="exited")
                self.completed.set()
                return
            delay = self.backoff.delay(failures)
            failures += 1
            self.logs.event(self.service.name, f"exited with {code}; restarting in {delay:.1f} s")
            self._set(state="restarting")
            if not await self._until(asyncio.sleep(delay)):
                break
            self._set(restarts=self.restarts + 1)
        self._set(state="stopped")

    async def _until(self, aw) -> bool:
        """Await `aw` unless stop() comes first; True when `aw` finished."""
        task = asyncio.ensure_future(aw)
        stop = asyncio.ensure_future(self._stopping.wait())
        await asyncio.wait({task, stop}, return_when=asyncio.FIRST_COMPLETED)
        for t in (task, stop):
            if not t.done():
                t.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await t
        return task.done() and not task.cancelled()

    async def _run_once(self) -> int:
        """Start the process, pump its output and check its health until it exits; its exit code
        (negative: the signal that killed it; 127: it could not be started)."""
        svc = self.service
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **svc.env}
        argv = resolve_program(svc.command)
        try:
            proc = await asyncio.create_subprocess_exec(
                *argv, cwd=str(svc.working_dir), env=env, start_new_session=True, stdin=asyncio.subprocess.DEVNULL,
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT)
        except OSError as exc:
            self.logs.event(svc.name, f"cannot start {argv[0]!r}: {exc}")
            self._set(exit_code=127)
            return 127
        self._proc = proc
        with contextlib.suppress(psutil.Error, OSError):
            self.create_time = start_time(proc.pid)  # seconds after boot: never moves (deploy/launcher/state.py)
        self.logs.begin(svc.name, proc.pid, self.restarts)
        self._set(state="running", pid=proc.pid, exit_code=None,
                  healthy=None if svc.healthcheck is None else False)
        self.started.set()
        health = asyncio.ensure_future(self._health_loop(env))
        pump = asyncio.ensure_future(self.logs.pump(svc.name, proc.stdout))
        code = await wait_exit(proc)
        health.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await health
        # The leader is gone: end the rest of its group, as docker ends a container with its main process
        # (a child still holding the output pipe would otherwise keep the service half alive).
        await end_group(proc.pid, svc.stop_signal, svc.stop_grace_period)
        try:
            await asyncio.wait_for(pump, 2.0)
        except asyncio.TimeoutError:  # a grandchild that left the group still holds the pipe
            self.logs.event(svc.name, "output still open after the process group ended; not read further")
        self._proc = None
        self._set(exit_code=code, healthy=None if svc.healthcheck is None else False)
        return code

    async def _health_loop(self, env: dict[str, str]) -> None:
        hc = self.service.healthcheck
        if hc is None:
            return
        began = time.monotonic()
        failures = 0
        reported: frozenset = frozenset()  # the other processes last reported as holding our name
        while not self._stopping.is_set():
            ok = await check(hc, self.alive, str(self.service.working_dir), env, pid=self.pid)
            if self._stopping.is_set():  # going down on purpose: not news
                return
            if hc.kind == "alive":
                others = frozenset(i for i in self.alive.incarnations(hc.target[0]) if i.pid != self.pid)
                if others and others != reported:
                    self.logs.event(self.service.name, f"duplicate health token {hc.target[0]!r} held by "
                                    + ", ".join(f"pid {i.pid} (zenoh {i.zid[:8]})" for i in sorted(others))
                                    + f"; only pid {self.pid} counts")
                reported = others
            if ok:
                failures = 0
                if not self.healthy:
                    self.logs.event(self.service.name, f"healthy ({hc.describe})")
                    self._set(healthy=True)
                    self.became_healthy.set()
            elif self.healthy and time.monotonic() - began >= hc.start_period:
                failures += 1
                if failures >= hc.retries:
                    self.logs.event(self.service.name, f"unhealthy ({hc.describe})")
                    self._set(healthy=False)
            period = hc.interval if self.healthy else hc.start_interval
            if hc.kind == "alive":  # a token appearing or vanishing is news: check at once
                await self.alive.wait_change(period)
            else:
                await asyncio.sleep(period)

    def kill(self) -> None:
        """SIGKILL the process group at once (and run no more)."""
        self._stopping.set()
        if self._proc is not None and self._proc.returncode is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self._proc.pid, signal.SIGKILL)

    async def stop(self) -> None:
        """Stop for good: the stop signal to the group, SIGKILL after the grace period; idempotent."""
        self._stopping.set()
        proc = self._proc
        if proc is not None and proc.returncode is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, self.service.stop_signal)
            if await wait_exit(proc, self.service.stop_grace_period) is None:
                self.logs.event(self.service.name, f"did not stop in {self.service.stop_grace_period:g} s: SIGKILL")
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(proc.pid, signal.SIGKILL)
