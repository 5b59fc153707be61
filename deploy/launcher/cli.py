"""`mirrorfield up | down | ps | stop | start | restart`: the compose stack as local processes (docs/cli.md).

    mirrorfield up [-d] [-f FILE] [--only a,b | SERVICE...] [--no-deps] [--profile P] [--run-dir DIR]
    mirrorfield down [-f FILE] [--timeout S]
    mirrorfield ps [-f FILE] [--json]              (`status` is the same command)
    mirrorfield stop | start | restart SERVICE... [-f FILE] [--no-wait]

`up` runs in the foreground until Ctrl-C; `up -d` starts the same supervisor in the background, waits
until the stack is healthy and returns. With the stack already up, `up SERVICE...` starts those services
(and, unless --no-deps, what they depend on) in it. `stop`, `start`, `restart` and `up SERVICE` on a running
stack ask its supervising launcher over its control socket (deploy/launcher/control.py), which changes the
services and rewrites the state file before it answers; `start`/`restart`/`up` then wait until the
services are healthy (--no-wait: return once started). The compose file defaults to $MF_COMPOSE_FILE or
deploy/compose.yaml; the state file to <state dir>/<project>.json ($MF_STATE_DIR or var/launcher), the one
source of truth every verb reads. `ps` exits 1 when a selected service is not running or not healthy (a
service stopped on request counts as fine: it is where it was asked to be), and when another process holds
a health token of its name (DUPLICATE: a service is healthy only through the token of the pid it started).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from deploy.launcher import control
from deploy.launcher import state as st
from deploy.launcher.stack import Launcher, new_run_dir
from deploy.launcher.compose import from_data, load
from deploy.launcher.errors import LaunchError, StackError
from deploy.launcher.health import alive_now, command_ok, tcp_open, token_holds
from deploy.launcher.progress import Announcer

DEFAULT_COMPOSE = Path(__file__).resolve().parents[1] / "compose.yaml"


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("-f", "--file", type=Path,
                        default=Path(os.environ.get("MF_COMPOSE_FILE") or DEFAULT_COMPOSE),
                        help="compose file (default: $MF_COMPOSE_FILE or deploy/compose.yaml)")
    parser.add_argument("--state-dir", help="where the state file lives (default: $MF_STATE_DIR or var/launcher)")
    if command == "up":
        parser.add_argument("services", nargs="*", metavar="SERVICE", help="services to start (as --only)")
        parser.add_argument("-d", "--detach", action="store_true", help="run in the background")
        parser.add_argument("--only", default="", help="comma-separated services (their dependencies come too)")
        parser.add_argument("--no-deps", action="store_true", help="start only the named services, not what "
                            "they depend on")
        parser.add_argument("--profile", action="append", default=None,
                            help="activate a compose profile (repeatable; default: x-mirrorfield.default_profiles)")
        parser.add_argument("--run-dir", type=Path, help="logs and recordings (default: var/runs/<project>-<time>)")
        parser.add_argument("--wait-timeout", type=float, default=120.0,
                            help="seconds to become healthy before giving up (default 120)")
        parser.add_argument("--no-color", action="store_true", help="no colours in prefixed logs")
    elif command == "down":
        parser.add_argument("--timeout", type=float, default=60.0,
                            help="seconds for the supervisor to stop everything before SIGKILL (default 60)")
    elif command in ("status", "ps"):
        parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    elif command in ("stop", "start", "restart"):
        parser.add_argument("services", nargs="+", metavar="SERVICE")
        parser.add_argument("--timeout", type=float, default=120.0,
                            help="seconds to wait for the launcher's answer (default 120)")
        if command != "stop":
            parser.add_argument("--no-wait", action="store_true", help="return once started, before healthy")
            parser.add_argument("--wait-timeout", type=float, default=120.0,
                                help="seconds to become healthy (default 120)")


def run(args: argparse.Namespace) -> int:
    try:
        return {"up": _up, "down": _down, "status": _status, "ps": _status, "stop": _control,
                "start": _control, "restart": _control}[args.command](args)
    except control.ControlError as exc:
        print(f"mirrorfield {args.command}: {exc.kind}: {exc}", file=sys.stderr)
        return 1
    except LaunchError as exc:
        print(f"mirrorfield {args.command}: {exc}", file=sys.stderr)
        return 1


def _only(args: argparse.Namespace) -> list[str]:
    return [n for n in args.only.split(",") + list(args.services) if n]


def _up(args: argparse.Namespace) -> int:
    compose = load(args.file, os.environ)
    only = _only(args)
    if args.no_deps and not only:
        raise StackError("--no-deps needs the services to start (SERVICE... or --only)")
    compose.select(only, args.profile, deps=not args.no_deps)  # a bad name fails before anything is created
    path = st.state_path(compose.name, args.state_dir)
    state = st.read(path)
    sup = (state or {}).get("supervisor", {})
    if only and state is not None and st.is_running(sup.get("pid"), sup.get("create_time")):
        return _control(argparse.Namespace(**{**vars(args), "command": "up", "services": only, "timeout": 120.0,
                                              "no_wait": False}))
    _refuse_if_up(path)
    run_dir = (args.run_dir or new_run_dir(compose.name)).resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    os.environ["MF_RUN_DIR"] = str(run_dir)  # for ${MF_RUN_DIR} in the file and for every service
    os.environ.setdefault("MF_RUN_ID", run_dir.name)
    compose = load(args.file, os.environ)
    for name in sorted(compose.missing_variables):
        print(f"mirrorfield up: warning: {name} is not set, using an empty string", file=sys.stderr)
    names = compose.select(only, args.profile, deps=not args.no_deps)
    if args.detach:
        return _detach(args, path, run_dir)
    launcher = Launcher(compose, names, run_dir, path, colour=False if args.no_color else None,
                        wait_timeout=args.wait_timeout)
    return asyncio.run(launcher.up())


def _refuse_if_up(path: Path) -> None:
    state = st.read(path)
    if state is None:
        return
    sup = state.get("supervisor", {})
    if st.is_running(sup.get("pid"), sup.get("create_time")):
        raise StackError(f"{state['project']} is already up (launcher pid {sup['pid']}); "
                         "run `mirrorfield down` first")
    # A launcher that died without cleaning up: end what it left, then start afresh.
    if st.leftovers(state):
        print(f"mirrorfield up: ending processes left by a dead launcher: {st.leftovers(state)}", file=sys.stderr)
    st.stop_stack(path, timeout=0)


def _detach(args: argparse.Namespace, path: Path, run_dir: Path) -> int:
    argv = [sys.executable, "-m", "services.cli", "up", "-f", str(Path(args.file).resolve()),
            "--run-dir", str(run_dir), "--wait-timeout", str(args.wait_timeout), "--no-color"]
    if args.state_dir:
        argv += ["--state-dir", str(Path(args.state_dir).resolve())]
    if _only(args):
        argv += ["--only", ",".join(_only(args))]
    if args.no_deps:
        argv.append("--no-deps")
    for profile in args.profile or ():
        argv += ["--profile", profile]
    log_path = run_dir / "console.log"  # what the foreground console would show
    with open(log_path, "ab") as log:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    began = time.monotonic()
    deadline = began + args.wait_timeout + 30.0
    announcer = Announcer()
    while time.monotonic() < deadline:
        code = proc.poll()
        state = st.read(path) if code is None else None
        for line in announcer.lines(state, time.monotonic() - began):
            print(line, file=sys.stderr, flush=True)
        if code is not None:
            print(f"mirrorfield up: the stack did not come up (launcher exit {code}); last lines of "
                  f"{log_path}:\n" + "".join(log_path.read_text(errors="replace").splitlines(True)[-15:]),
                  file=sys.stderr)
            return 1
        if state and state.get("phase") == "healthy" and state["supervisor"]["pid"] == proc.pid:
            print(f"{state['project']}: up (launcher pid {proc.pid}); logs in {run_dir}")
            return _status(argparse.Namespace(file=args.file, state_dir=args.state_dir, json=False))
        time.sleep(0.1)
    st.stop_stack(path, timeout=30.0)
    print("mirrorfield up: the launcher neither came up nor gave up in time; stopped it", file=sys.stderr)
    return 1


def _control(args: argparse.Namespace) -> int:
    """stop | start | restart | up SERVICE... on the running stack: ask its launcher, then (start, restart,
    up) wait until the state file shows those services running and healthy."""
    compose = load(args.file, os.environ)
    path = st.state_path(compose.name, args.state_dir)
    state = st.read(path)
    sup = (state or {}).get("supervisor", {})
    if state is None or not st.is_running(sup.get("pid"), sup.get("create_time")):
        raise StackError(f"{compose.name} is not up (`mirrorfield up -d` first)")
    done = control.request(state, args.command, list(args.services), no_deps=getattr(args, "no_deps", False),
                           timeout=args.timeout)
    for name, what in done.items():
        print(f"{name}: {what}")
    if args.command == "stop" or args.no_wait:
        return 0
    started = [n for n, what in done.items() if what in ("started", "restarted")]
    return _wait_healthy(path, started, getattr(args, "wait_timeout", 120.0))


def _wait_healthy(path: Path, names: list[str], timeout: float) -> int:
    deadline = time.monotonic() + timeout
    waiting = list(names)
    while waiting:
        state = st.read(path)
        if state is None:
            raise StackError("the stack went down while waiting for its services")
        services = state.get("services", {})
        failed = [n for n in waiting if services.get(n, {}).get("state") == "exited"]
        if failed:
            raise StackError(f"{', '.join(failed)} exited instead of becoming healthy "
                             f"(`mirrorfield logs {' '.join(failed)}`)")
        waiting = [n for n in waiting if not (services.get(n, {}).get("state") == "running"
                                              and services[n].get("healthy") is not False)]
        if waiting and time.monotonic() > deadline:
            raise StackError(f"not healthy within {timeout:g} s: {', '.join(waiting)}")
        if waiting:
            time.sleep(0.1)
    for name in names:
        print(f"{name}: healthy")
    return 0


def _down(args: argparse.Namespace) -> int:
    compose = load(args.file, os.environ)
    path = st.state_path(compose.name, args.state_dir)
    if st.read(path) is None:
        print(f"{compose.name}: not up, nothing to stop")
        return 0
    forced = st.stop_stack(path, args.timeout)
    print(f"{compose.name}: down" + (f" (killed what the launcher left: {', '.join(forced)})" if forced else ""))
    return 0


def _status(args: argparse.Namespace) -> int:
    project = load(args.file, os.environ).name
    state = st.read(st.state_path(project, args.state_dir))
    if state is None:
        if args.json:
            print(json.dumps({"project": project, "up": False, "services": {}}))
        else:
            print(f"{project}: not up")
        return 1
    report = asyncio.run(_report(state))
    sup = state.get("supervisor", {})
    launcher_ok = st.is_running(sup.get("pid"), sup.get("create_time"))
    bad = [n for n, row in report.items() if not row["ok"]]
    if args.json:
        print(json.dumps({"project": project, "up": True, "phase": state.get("phase"), "launcher_pid": sup.get("pid"),
                          "launcher_running": launcher_ok, "run_dir": state.get("run_dir"), "services": report}))
    else:
        print(f"{project}: {state.get('phase')}, launcher pid {sup.get('pid')} "
              f"{'running' if launcher_ok else 'GONE'}, run dir {state.get('run_dir')}")
        width = max([len(n) for n in report] + [len("SERVICE")])
        print(f"{'SERVICE':<{width}}  {'PROCESS':<12} {'PID':>7}  {'RESTARTS':>8}  HEALTH")
        for name, row in report.items():
            print(f"{name:<{width}}  {row['process']:<12} {row['pid'] or '-':>7}  {row['restarts']:>8}  "
                  f"{row['health']}" + (f" ({row['check']})" if row["check"] else ""))
    return 0 if launcher_ok and not bad else 1


async def _report(state: dict) -> dict[str, dict]:
    """Per service: its process (running / exited N / restarting) and its health checked now."""
    compose = from_data(state["compose"], Path(state["project_dir"]))
    checks = {n: compose.services[n].healthcheck for n in state["selected"]}
    alive: dict | None = {}
    if any(hc is not None and hc.kind == "alive" for hc in checks.values()):
        try:
            alive = await alive_now(compose.bus_env(), timeout=1.0)
        except Exception:  # no router: nothing on the bus can be alive
            alive = None
    report = {}
    for name in state["selected"]:
        svc = state["services"].get(name, {})
        running = st.is_running(svc.get("pid"), svc.get("create_time"))
        process = "running" if running else svc.get("state", "waiting")
        if not running and svc.get("state") in ("running", "exited"):
            process = f"exited {svc.get('exit_code')}" if svc.get("exit_code") is not None else "gone"
        hc = checks[name]
        pid = svc.get("pid")
        healthy = None if hc is None or not running else await _check_now(hc, alive, compose.services[name], pid)
        completed = not running and svc.get("state") == "exited" and svc.get("exit_code") == 0
        on_request = not running and svc.get("state") == "stopped"  # `mirrorfield stop`: as asked
        health = "-" if hc is None else ("alive" if healthy else "down")
        others = sorted(i.pid for i in (alive or {}).get(hc.target[0], ()) if i.pid != pid) \
            if hc is not None and hc.kind == "alive" else []
        if others:  # another process holds the same name: a stray copy or a spoofer
            health += f", DUPLICATE (pid {', '.join(map(str, others))})"
        report[name] = {"process": process, "pid": pid if running else None,
                        "restarts": svc.get("restarts", 0), "check": hc.describe if hc else "",
                        "health": health, "duplicates": others,
                        "ok": not others and (completed or on_request or (running and healthy is not False))}
    return report


async def _check_now(hc, alive: dict | None, service, pid: int | None = None) -> bool:
    if hc.kind == "alive":  # the token of the process the launcher started, not any of that name
        return alive is not None and token_holds(alive, hc.target[0], pid)
    if hc.kind == "tcp":
        return await tcp_open(hc.target[0], int(hc.target[1]), min(hc.timeout, 2.0))
    return await command_ok(hc.target, min(hc.timeout, 5.0), str(service.working_dir),
                            {**os.environ, **service.env})
