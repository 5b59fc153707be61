"""`mirrorfield up` in the foreground: Ctrl-C stops every process group; a stack that cannot come up exits 1."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.deploy.launcher_helpers import REPO, TEST_COMPOSE, read_state, running, stack_pids, wait_for

pytestmark = pytest.mark.slow


def start_up(env, tmp_path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "services.cli", "up", "-f", str(TEST_COMPOSE), "--run-dir",
                             str(tmp_path / "run"), "--wait-timeout", "30", *args], env=env, cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_ctrl_c_stops_every_process_group_and_only_the_chosen_services_ran(env, tmp_path):
    proc = start_up(env, tmp_path, "--only", "steady")
    try:
        state = wait_for(lambda: (s := read_state(env)) and s["phase"] == "healthy" and s, 30, "healthy stack")
        assert state["selected"] == ["router", "steady"]  # --only brings the dependencies along
        pids = stack_pids(state)
        assert len(pids) >= 4  # launcher, router, steady and its child
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "steady   | steady: up (start 1)" in out  # the console shows service output, prefixed
    assert not [pid for pid in pids if running(pid)]
    assert read_state(env) is None


def test_up_fails_and_cleans_up_when_a_no_restart_service_dies_before_healthy(env, tmp_path):
    proc = start_up(env, tmp_path, "--only", "broken")
    out, _ = proc.communicate(timeout=40)
    assert proc.returncode == 1, out
    assert "not up: broken exited and will not restart" in out
    assert (tmp_path / "run" / "broken.starts").read_text() == "1"
    router_pids = [int(p) for p in (tmp_path / "run" / "router.pids").read_text().split()]
    assert not [pid for pid in router_pids if running(pid)]


def test_up_refuses_a_second_stack_of_the_same_project(env, tmp_path):
    proc = start_up(env, tmp_path, "--only", "router")
    try:
        wait_for(lambda: (s := read_state(env)) and s["phase"] == "healthy", 30, "healthy stack")
        second = subprocess.run([sys.executable, "-m", "services.cli", "up", "-f", str(TEST_COMPOSE)], env=env,
                                cwd=REPO, capture_output=True, text=True, timeout=30)
        assert second.returncode == 1 and "already up" in second.stderr
        down = subprocess.run([sys.executable, "-m", "services.cli", "down", "-f", str(TEST_COMPOSE)], env=env,
                              cwd=REPO, capture_output=True, text=True, timeout=30)
        assert down.returncode == 0, down.stderr
        assert proc.wait(timeout=20) == 0  # `down` from another shell stops a foreground `up`
    finally:
        if proc.poll() is None:
            proc.kill()


def test_down_ends_what_a_killed_launcher_left_behind(env, tmp_path):
    up = subprocess.run([sys.executable, "-m", "services.cli", "up", "-d", "-f", str(TEST_COMPOSE), "--only",
                         "steady", "--run-dir", str(tmp_path / "run")], env=env, cwd=REPO,
                        capture_output=True, text=True, timeout=40)
    assert up.returncode == 0, up.stdout + up.stderr
    state = read_state(env)
    pids = stack_pids(state)
    os.kill(state["supervisor"]["pid"], signal.SIGKILL)  # no clean-up from the launcher itself
    wait_for(lambda: not running(state["supervisor"]["pid"]), 5, "the launcher to die")
    status = subprocess.run([sys.executable, "-m", "services.cli", "status", "-f", str(TEST_COMPOSE)], env=env,
                            cwd=REPO, capture_output=True, text=True, timeout=30)
    assert status.returncode == 1 and "GONE" in status.stdout
    down = subprocess.run([sys.executable, "-m", "services.cli", "down", "-f", str(TEST_COMPOSE)], env=env,
                          cwd=REPO, capture_output=True, text=True, timeout=30)
    assert down.returncode == 0 and "killed what the launcher left: router, steady" in down.stdout, down
    assert not [pid for pid in pids if running(pid)]


def run_until_healthy(env, tmp_path, only: str):
    proc = start_up(env, tmp_path, "--only", only)
    state = wait_for(lambda: (s := read_state(env)) and s["phase"] == "healthy" and s, 30, "healthy stack")
    log = tmp_path / "run" / "logs" / f"{only}.log"  # SIGTERM is ignored once it says so
    wait_for(lambda: log.exists() and "ready" in log.read_text(), 10, f"{only} to ignore SIGTERM")
    return proc, stack_pids(state)


def test_a_process_that_ignores_sigterm_is_killed_after_its_grace_period(env, tmp_path):
    proc, pids = run_until_healthy(env, tmp_path, "stubborn")
    try:
        start = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        took = time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "did not stop in 1.5 s: SIGKILL" in out
    assert took >= 1.5
    assert not [pid for pid in pids if running(pid)]


def test_a_second_ctrl_c_kills_at_once(env, tmp_path):
    proc, pids = run_until_healthy(env, tmp_path, "mulish")
    try:
        proc.send_signal(signal.SIGINT)
        time.sleep(1.0)
        assert proc.poll() is None  # still waiting out mulish's 60 s grace period
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "second stop signal: killing every process group" in out
    assert not [pid for pid in pids if running(pid)]
