"""Helpers for the launcher tests: free ports, an isolated environment, the CLI as a subprocess, pids."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import psutil

HERE = Path(__file__).resolve().parent
TEST_COMPOSE = HERE / "compose.test.yaml"
REPO = HERE.parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def isolated_env(tmp: Path) -> dict[str, str]:
    """The environment of one test stack: its own ports, cell and state directory."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MF_", "MFT_"))}
    env.update(MFT_ROUTER_PORT=str(free_port()), MFT_RERUN_PORT=str(free_port()),
               MFT_CELL=f"lt{uuid.uuid4().hex[:8]}", MF_STATE_DIR=str(tmp / "state"))
    return env


def mf(env: dict[str, str], *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run `mirrorfield ARGS` (the test compose file unless -f is among ARGS)."""
    extra = [] if "-f" in args else ["-f", str(TEST_COMPOSE)]
    return subprocess.run([sys.executable, "-m", "services.cli", args[0], *extra, *args[1:]], env=env,
                          cwd=REPO, capture_output=True, text=True, timeout=timeout)


def state_file(env: dict[str, str], project: str = "mftest") -> Path:
    return Path(env["MF_STATE_DIR"]) / f"{project}.json"


def read_state(env: dict[str, str]) -> dict | None:
    try:
        return json.loads(state_file(env).read_text())
    except FileNotFoundError:
        return None


def wait_for(predicate, timeout: float, what: str, period: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def running(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def stack_pids(state: dict) -> set[int]:
    """The supervisor, every service process and all their descendants, now."""
    roots = [state["supervisor"]["pid"]] + [s["pid"] for s in state["services"].values() if s.get("pid")]
    pids = set()
    for pid in roots:
        try:
            proc = psutil.Process(pid)
            pids.add(pid)
            pids.update(c.pid for c in proc.children(recursive=True))
        except psutil.NoSuchProcess:
            pass
    return pids
