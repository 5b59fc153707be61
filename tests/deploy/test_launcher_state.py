"""The launcher's process identity: a recorded start time that the wall clock cannot move."""

import os
import subprocess
import sys

import psutil
import pytest

from deploy.launcher import state

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc start ticks")


@pytest.fixture
def sleeper():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], start_new_session=True)
    yield proc
    proc.kill()
    proc.wait()


def test_a_wall_clock_step_does_not_make_a_recorded_process_a_stranger(sleeper, monkeypatch):
    recorded = state.start_time(sleeper.pid)
    before = psutil.Process(sleeper.pid).create_time()
    real = psutil._pslinux.boot_time
    # /proc/stat's btime is whole seconds of (wall clock - uptime): an NTP nudge across a second boundary
    # moves it by one, and with it every psutil create_time (the cause of the flaky launcher test)
    monkeypatch.setattr(psutil._pslinux, "boot_time", lambda: real() - 1.0)
    assert psutil.Process(sleeper.pid).create_time() == pytest.approx(before - 1.0)
    assert state.is_running(sleeper.pid, recorded)
    assert state.group_members(sleeper.pid, recorded) == [sleeper.pid]
    assert state.leftovers({"services": {"router": {"pgid": sleeper.pid, "create_time": recorded}}}) == {
        "router": [sleeper.pid]}


def test_another_start_time_is_another_process(sleeper):
    recorded = state.start_time(sleeper.pid)
    tick = 1.0 / os.sysconf("SC_CLK_TCK")
    assert not state.is_running(sleeper.pid, recorded + tick)  # a recycled pid is never ours
    assert state.group_members(sleeper.pid, recorded + tick) == []  # started after the leader we recorded
    assert state.start_time(sleeper.pid) == recorded  # exact, every time


def test_a_gone_process_is_not_running():
    assert not state.is_running(2**22 + 1, 0.0) and not state.is_running(None, None)
