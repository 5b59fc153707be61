"""The local launcher: runs deploy/compose.yaml (or any compose file) as local processes, one per service.

    compose = compose.load(path, env)          parse + interpolate + validate
    code = asyncio.run(Launcher(compose, names, run_dir, state_file).up())

Start order follows depends_on (each service starts once its dependencies are started, healthy or
completed, per `condition`); health is the service's liveliness token or its healthcheck; logs go to
`<run dir>/logs/<service>.log` and to the console prefixed; restart policies (no, always, on-failure[:N])
are honoured with exponential backoff; SIGINT, SIGTERM or SIGHUP stop every service in reverse
dependency order (stop signal to its process group, SIGKILL after stop_grace_period), so no process is
left behind. The state file lets `down` and `status` work from another shell; the control socket
(deploy/launcher/control.py, named in the state file) lets `stop`, `start`, `restart` and `up SERVICE`
change single services of the running stack.

Modules of deploy/launcher/: compose (the file), values (interpolation, durations), health
(probes, liveliness), proc (one supervised service), logs, state, control, cli; stack (this module).
Exceptions (deploy.launcher.errors): LaunchError > ComposeError, StackError.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import sys
import time
from pathlib import Path
from typing import IO

import psutil

from deploy.launcher import state as launcher_state
from deploy.launcher.compose import Compose
from deploy.launcher.control import ControlError, ControlServer, socket_path
from deploy.launcher.health import AliveSet
from deploy.launcher.logs import LogSink, Rotation
from deploy.launcher.proc import ServiceRunner


class Launcher:
    """Runs the services `names` of `compose` until a stop signal (or until all of them have ended)."""

    def __init__(self, compose: Compose, names: tuple[str, ...], run_dir: Path, state_file: Path,
                 console: IO[str] | None = sys.stdout, colour: bool | None = None,
                 wait_timeout: float = 120.0) -> None:
        self.compose = compose
        self.names = names
        self.run_dir = Path(run_dir)
        self.state_file = Path(state_file)
        self.wait_timeout = wait_timeout
        self.logs = LogSink(self.run_dir / "logs", list(names), console, colour, Rotation.from_env())
        self.phase = "starting"
        self.started_at = time.time()
        self._stop = asyncio.Event()
        self._changed = asyncio.Event()  # a control request started or stopped something
        self.runners: dict[str, ServiceRunner] = {}
        self.tasks: dict[str, asyncio.Task] = {}
        self.stopped_on_request: set[str] = set()
        self.control_server = ControlServer(socket_path(self.state_file), self.control)

    # -- state file
    def _state(self) -> dict:
        me = psutil.Process()
        return {"project": self.compose.name, "phase": self.phase, "started_at": self.started_at,
                "run_dir": str(self.run_dir), "project_dir": str(self.compose.project_dir),
                "supervisor": {"pid": me.pid, "create_time": launcher_state.start_time(me.pid)},
                "selected": list(self.names), "compose": self.compose.data,
                "control": str(self.control_server.path),
                "services": {n: r.snapshot() for n, r in self.runners.items()}}

    def _save(self) -> None:
        launcher_state.write(self.state_file, self._state())

    def _set_phase(self, phase: str) -> None:
        self.phase = phase
        self._save()

    # -- lifecycle
    def request_stop(self) -> None:
        """First SIGINT/SIGTERM: a clean stop. A second one while stopping: SIGKILL every group now."""
        if self._stop.is_set():
            self.logs.event("launcher", "second stop signal: killing every process group")
            for runner in self.runners.values():
                runner.kill()
        self._stop.set()

    async def up(self) -> int:
        """Start everything, wait until healthy, run until stopped; exit status 0 on a clean stop."""
        loop = asyncio.get_running_loop()
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            loop.add_signal_handler(signum, self.request_stop)
        alive = self.alive = AliveSet(self.compose.bus_env())
        for name in self.names:
            self._start_runner(name)
        tasks = self.tasks
        await self.control_server.start()
        self._save()
        code = 0
        try:
            code = await self._until_healthy(alive)
            if code == 0:
                self._set_phase("healthy")
                self.logs.event("launcher", f"{self.compose.name}: {len(self.names)} services up in "
                                f"{time.time() - self.started_at:.1f} s; logs in {self.run_dir / 'logs'}")
                await self._until_stop_or_all_done(tasks)
                if not self._stop.is_set():  # every service ended by itself, as `docker compose up` ends
                    code = 0 if all(r.exit_code == 0 for r in self.runners.values()) else 1
        finally:
            self._set_phase("stopping")
            await self.control_server.close()
            await self._stop_all(tasks)
            await alive.aclose()
            self.logs.event("launcher", f"{self.compose.name}: stopped")
            self.logs.close()
            for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                loop.remove_signal_handler(signum)
            with contextlib.suppress(FileNotFoundError):
                self.state_file.unlink()
        return code

    async def _until_healthy(self, alive: AliveSet) -> int:
        deadline = time.monotonic() + self.wait_timeout
        while not self._stop.is_set():
            if all(r.ready for r in self.runners.values()):
                return 0
            failed = [n for n, r in self.runners.items() if r.completed.is_set() and r.exit_code != 0]
            if failed:
                self.logs.event("launcher", f"not up: {', '.join(failed)} exited and will not restart")
                self._set_phase("failed")
                return 1
            if time.monotonic() >= deadline:
                late = [n for n, r in self.runners.items() if not r.ready]
                why = f" (liveliness: {alive.error})" if alive.error else ""
                self.logs.event("launcher", f"not healthy within {self.wait_timeout:g} s: {', '.join(late)}{why}")
                self._set_phase("failed")
                return 1
            await asyncio.sleep(0.05)
        return 130

    async def _until_stop_or_all_done(self, tasks: dict[str, asyncio.Task]) -> None:
        """Until a stop signal, or until every service has ended by itself (one stopped on request keeps
        the stack up: `start` may bring it back, as with docker compose)."""
        while not self._stop.is_set():
            if all(t.done() for t in tasks.values()) and not self.stopped_on_request:
                return
            self._changed.clear()
            waits = {asyncio.ensure_future(self._stop.wait()), asyncio.ensure_future(self._changed.wait())}
            pending = [t for t in tasks.values() if not t.done()]
            if pending:
                waits.add(asyncio.ensure_future(asyncio.wait(pending)))
            done, rest = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
            for fut in rest:
                fut.cancel()

    # -- control requests (deploy/launcher/control.py)
    def _start_runner(self, name: str, restarts: int = 0) -> None:
        runner = ServiceRunner(self.compose.services[name], self.logs, self.alive, self.compose.settings.backoff,
                               self._save)
        runner.restarts = restarts
        self.runners[name] = runner
        self.tasks[name] = asyncio.get_running_loop().create_task(runner.run(self.runners), name=f"service {name}")
        self.stopped_on_request.discard(name)
        self._changed.set()

    def _running(self, name: str) -> bool:
        task = self.tasks.get(name)
        return task is not None and not task.done()

    async def _stop_one(self, name: str) -> None:
        self.stopped_on_request.add(name)
        await self.runners[name].stop()
        with contextlib.suppress(Exception, asyncio.CancelledError):
            await self.tasks[name]
        self.logs.event(name, "stopped on request")
        self._changed.set()
        self._save()

    async def control(self, op: str, services: list[str], no_deps: bool) -> dict[str, str]:
        """One control request: stop / start / restart services of the stack, or `up` services (with
        their dependencies unless `no_deps`) into it. Returns what happened to each service."""
        if self.phase == "stopping" or self._stop.is_set():
            raise ControlError("Failed", f"{self.compose.name} is stopping")
        unknown = [n for n in services if n not in self.compose.services]
        if unknown:
            raise ControlError("UnknownService", f"no service {', '.join(map(repr, unknown))} in "
                               f"{self.compose.name} (services: {', '.join(self.compose.services)})")
        if op == "up":
            wanted = set(services) if no_deps else set(self.compose.select(services))
            names = [n for n in self.compose.start_order() if n in wanted]
            self.names = tuple(n for n in self.compose.start_order() if n in set(self.names) | wanted)
        else:
            outside = [n for n in services if n not in self.names]
            if outside:
                raise ControlError("NotInStack", f"{', '.join(outside)} not part of the running stack "
                                   f"(running: {', '.join(self.names)}); `mirrorfield up --no-deps "
                                   f"{' '.join(outside)}` adds it")
            names = [n for n in self.names if n in set(services)]
        done: dict[str, str] = {}
        if op in ("stop", "restart"):
            for name in reversed(names):  # dependents first
                if self._running(name):
                    await self._stop_one(name)
                    done[name] = "stopped"
                else:
                    done[name] = "was not running"
        if op in ("start", "restart", "up"):
            for name in names:
                if self._running(name):
                    done[name] = "already running"
                    continue
                previous = self.runners.get(name)
                self._start_runner(name, previous.restarts if previous else 0)
                done[name] = "restarted" if op == "restart" else "started"
            self._save()
        return done

    async def _stop_all(self, tasks: dict[str, asyncio.Task]) -> None:
        """Stop dependents before what they depend on (reverse start order, one layer at a time)."""
        remaining = list(self.names)
        while remaining:
            needed = {d.service for n in remaining for d in self.compose.services[n].depends_on}
            layer = [n for n in remaining if n not in needed] or remaining
            await asyncio.gather(*(self.runners[n].stop() for n in layer))
            results = await asyncio.gather(*(tasks[n] for n in layer), return_exceptions=True)
            for name, result in zip(layer, results):
                if isinstance(result, BaseException) and not isinstance(result, asyncio.CancelledError):
                    self.logs.event(name, f"supervision failed: {type(result).__name__}: {result}")
            remaining = [n for n in remaining if n not in layer]


def new_run_dir(project: str, base: Path | None = None) -> Path:
    """`var/runs/<project>-<UTC time>` (a fresh directory per `up`)."""
    base = Path(base or os.environ.get("MF_RUNS_DIR") or launcher_state.DEFAULT_RUNS_DIR)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    path = base / f"{project}-{stamp}"
    n = 1
    while path.exists():
        n += 1
        path = base / f"{project}-{stamp}-{n}"
    path.mkdir(parents=True)
    return path
