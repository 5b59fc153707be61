"""The state file of a running stack: who supervises it and every service's pid and process group.

`up` (foreground or detached) rewrites it atomically on every change, so `down` and `status` work from
another shell; it lives at `<state dir>/<project>.json` (default state dir: var/launcher in the
repository, or MF_STATE_DIR). A pid counts as ours only while its process start time matches the one
recorded, so a recycled pid is never signalled.

The start time recorded (`create_time` in the file) is `start_time(pid)`: seconds after boot, from the
kernel's per-process start tick count, which never changes. Not psutil's create_time(): that adds the
boot time in whole seconds from /proc/stat, which moves by one second whenever NTP or the hypervisor
nudges the wall clock across a second boundary, so a process recorded by one launcher could look 1 s
younger or older to `down` a moment later and be left running (the flaky
test_down_ends_what_a_killed_launcher_left_behind: "the router is gone" was the router not recognised).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import time
from pathlib import Path
from typing import Any

import psutil

from bus.files import write_atomic
from deploy.launcher.errors import StackError

REPO = Path(__file__).resolve().parents[2]
DEFAULT_STATE_DIR = REPO / "var" / "launcher"
DEFAULT_RUNS_DIR = REPO / "var" / "runs"


def state_dir(explicit: str | Path | None = None) -> Path:
    return Path(explicit or os.environ.get("MF_STATE_DIR") or DEFAULT_STATE_DIR)


def state_path(project: str, directory: str | Path | None = None) -> Path:
    return state_dir(directory) / f"{project}.json"


def write(path: Path, state: dict[str, Any]) -> None:
    """Replace the state file atomically and durably (bus.files: readers never see half a file)."""
    write_atomic(path, json.dumps(state, indent=1, default=str))


def read(path: Path) -> dict[str, Any] | None:
    """The state, or None when there is no file; StackError when it is unreadable."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise StackError(f"state file {path} is unreadable ({exc}); remove it if no stack runs") from exc


_CLOCK_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def start_time(pid: int) -> float:
    """When process `pid` started, in seconds after boot (OSError / psutil.Error when it is gone).

    Linux: field 22 of /proc/<pid>/stat in clock ticks, exact and immune to wall-clock changes; the same
    process always gives the same value. Elsewhere: psutil's create_time (wall clock)."""
    if os.path.exists("/proc/self/stat"):
        with open(f"/proc/{int(pid)}/stat", "rb") as fh:
            data = fh.read()
        fields = data[data.rindex(b")") + 2:].split()  # after "pid (comm) ": field 3 (state) onwards
        return int(fields[22 - 3]) / _CLOCK_TICKS
    return psutil.Process(pid).create_time()


def is_running(pid: int | None, create_time: float | None) -> bool:
    """Whether `pid` is alive (not a zombie) and is the process that was recorded (`start_time` then)."""
    if not pid:
        return False
    try:
        proc = psutil.Process(pid)
        if proc.status() == psutil.STATUS_ZOMBIE:
            return False
        return create_time is None or abs(start_time(pid) - create_time) < 1e-6
    except (psutil.Error, OSError, ValueError, IndexError):
        return False


def group_members(pgid: int, since: float | None) -> list[int]:
    """Live processes of group `pgid` started no earlier than `since` (the leader's `start_time`)."""
    members = []
    for proc in psutil.process_iter(["status"]):
        with contextlib.suppress(psutil.Error, OSError, ValueError, IndexError):
            if proc.info["status"] == psutil.STATUS_ZOMBIE or os.getpgid(proc.pid) != pgid:
                continue
            if since is None or start_time(proc.pid) >= since - 1e-6:
                members.append(proc.pid)
    return members


def recorded_groups(state: dict[str, Any]) -> dict[str, tuple[int, float | None]]:
    """service -> (pgid, leader start time) for every service the state records a process for."""
    return {name: (svc["pgid"], svc.get("create_time")) for name, svc in state.get("services", {}).items()
            if svc.get("pgid")}


def leftovers(state: dict[str, Any]) -> dict[str, list[int]]:
    """service -> pids still alive in its recorded process group."""
    out = {}
    for name, (pgid, since) in recorded_groups(state).items():
        members = group_members(pgid, since)
        if members:
            out[name] = members
    return out


def kill_leftovers(state: dict[str, Any], sig: int = signal.SIGKILL) -> None:
    for pgid, since in recorded_groups(state).values():
        if group_members(pgid, since):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pgid, sig)


def stop_stack(path: Path, timeout: float) -> list[str]:
    """`down`: SIGTERM the supervisor (which stops every service in reverse dependency order), wait up
    to `timeout` s; then SIGKILL any recorded process group still alive. Returns what was killed that way;
    StackError if a process survives even that."""
    state = read(path)
    if state is None:
        return []
    sup = state.get("supervisor", {})
    if is_running(sup.get("pid"), sup.get("create_time")):
        os.kill(sup["pid"], signal.SIGTERM)
        deadline = time.monotonic() + timeout
        while is_running(sup.get("pid"), sup.get("create_time")) and time.monotonic() < deadline:
            time.sleep(0.05)
        if is_running(sup.get("pid"), sup.get("create_time")):
            os.kill(sup["pid"], signal.SIGKILL)
        state = read(path) or state
    forced = sorted(leftovers(state))
    kill_leftovers(state)
    deadline = time.monotonic() + 5.0
    while leftovers(state) and time.monotonic() < deadline:
        time.sleep(0.05)
    survivors = leftovers(state)
    if survivors:
        raise StackError(f"processes survived SIGKILL: {survivors}")
    with contextlib.suppress(FileNotFoundError):
        Path(path).unlink()
    return forced
