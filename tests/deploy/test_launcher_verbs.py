"""The compose verbs on the small real stack: ps, logs [-f], stop, start, restart, up [--no-deps] SERVICE.

Each verb runs as `mirrorfield VERB` in a subprocess against a stack brought up with `up -d`; the state file
is what the tests read to see what the supervisor did. The tests share one stack and run in file order.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.launcher.compose import load
from deploy.launcher.control import ControlError, parse_request
from deploy.launcher.logs import parse_line, stamp
from services.commands.logs import parse_since
from tests.deploy.launcher_helpers import (REPO, TEST_COMPOSE, isolated_env, mf, read_state, running, stack_pids,
                                           wait_for)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("verbs")
    env = isolated_env(tmp)
    run_dir = tmp / "run"
    up = mf(env, "up", "-d", "--run-dir", str(run_dir), "--wait-timeout", "40")
    assert up.returncode == 0, f"up -d failed:\n{up.stdout}\n{up.stderr}"
    yield {"env": env, "run_dir": run_dir}
    state = read_state(env)
    mf(env, "down", "--timeout", "20")
    if state is not None:
        for pid in stack_pids(state):
            if running(pid):
                os.kill(pid, signal.SIGKILL)


def logs(env, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.cli", "logs", "--file", str(TEST_COMPOSE), *args],
                          env=env, cwd=REPO, capture_output=True, text=True, timeout=timeout)


def service(env, name: str) -> dict:
    return read_state(env)["services"][name]


def healthy_again(env, name: str, old_pid: int) -> dict:
    return wait_for(lambda: (s := service(env, name))["pid"] != old_pid and s["state"] == "running"
                    and s["healthy"] and s, 20, f"{name} to be running and healthy again")


# ------------------------------------------------------------------------------------ pure parts

def test_log_lines_carry_a_utc_stamp_that_parses_back():
    t, text = parse_line(stamp(1797319673.77) + b"steady: up")
    assert t == pytest.approx(1797319673.77, abs=1e-3) and text == b"steady: up"
    assert parse_line(b"no stamp here") == (None, b"no stamp here")


def test_since_takes_a_duration_or_a_utc_time():
    assert parse_since("90s", 1000.0) == 910.0
    assert parse_since("1m30s", 1000.0) == 910.0
    assert parse_since("1970-01-01T00:16:40", 0.0) == 1000.0
    with pytest.raises(Exception, match="--since"):
        parse_since("yesterday", 0.0)


def test_no_deps_selects_exactly_the_named_services(env):
    compose = load(TEST_COMPOSE, env)
    assert compose.select(["fragile"]) == ("router", "steady", "fragile")
    assert compose.select(["fragile"], deps=False) == ("fragile",)


@pytest.mark.parametrize("line, why", [
    (b"not json\n", "not JSON"),
    (b"[1, 2]\n", "not a JSON object"),
    (b'{"op": "explode", "services": ["steady"]}\n', "op 'explode'"),
    (b'{"op": "stop", "services": []}\n', "non-empty list"),
    (b'{"op": "stop", "services": ["steady"], "no_deps": "yes"}\n', "no_deps"),
], ids=["not-json", "not-object", "unknown-op", "no-services", "bad-no-deps"])
def test_a_bad_control_request_is_refused_naming_what_is_wrong(line, why):
    with pytest.raises(ControlError, match=why) as info:
        parse_request(line)
    assert info.value.kind == "BadRequest"


# ------------------------------------------------------------------------------------ through the stack

def test_ps_and_its_alias_status_show_the_stack(stack):
    ps = mf(stack["env"], "ps")
    status = mf(stack["env"], "status")
    assert ps.returncode == status.returncode == 0, ps.stdout + ps.stderr
    for name in ("router", "rerun", "steady", "flaky", "fragile"):
        assert name in ps.stdout
    report = json.loads(mf(stack["env"], "ps", "--json").stdout)
    assert report["launcher_running"] and Path(read_state(stack["env"])["control"]).exists()


def test_logs_interleave_the_services_in_time_order_with_their_prefix(stack):
    out = logs(stack["env"], "flaky", "steady")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert "flaky    | flaky: failing on purpose (start 1)" in lines
    assert "steady   | steady: up (start 1)" in lines
    assert all(line.startswith(("flaky    | ", "steady   | ")) for line in lines)
    assert "\x1b[" not in out.stdout  # not a terminal: no colour
    flaky_up = lines.index("flaky    | flaky: up (start 2)")
    assert lines.index("flaky    | flaky: failing on purpose (start 1)") < flaky_up
    stamped = logs(stack["env"], "-t", "flaky").stdout.splitlines()
    times = [parse_line(line.split(" | ", 1)[1].encode())[0] for line in stamped]
    assert None not in times and times == sorted(times)


def test_logs_colour_on_request_tail_and_since(stack):
    env = stack["env"]
    coloured = logs(env, "--color", "steady").stdout
    assert "\x1b[" in coloured and "steady: up (start 1)" in coloured
    last = logs(env, "--tail", "1", "flaky").stdout.splitlines()
    assert len(last) == 1 and last[0] == logs(env, "flaky").stdout.splitlines()[-1]
    assert logs(env, "--since", "1h", "flaky").stdout == logs(env, "flaky").stdout
    assert logs(env, "--since", "2999-01-01T00:00:00", "flaky").stdout == ""


def test_logs_of_an_unknown_service_fail_naming_it(stack):
    out = logs(stack["env"], "nobody")
    assert out.returncode == 1 and "'nobody'" in out.stderr and "steady" in out.stderr


def test_restart_replaces_the_process_and_logs_follow_it(stack):
    env = stack["env"]
    before = service(env, "steady")
    follower = subprocess.Popen([sys.executable, "-m", "services.cli", "logs", "--file", str(TEST_COMPOSE), "-f",
                                 "--tail", "1", "steady"], env=env, cwd=REPO, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        # its first line (the last of the log) says it is following: from here on nothing written is missed
        assert follower.stdout.readline().startswith("steady   | ")
        out = mf(env, "restart", "steady")
        assert out.returncode == 0, out.stderr
        assert "steady: restarted" in out.stdout and "steady: healthy" in out.stdout
        after = healthy_again(env, "steady", before["pid"])
        assert not running(before["pid"])
        assert (stack["run_dir"] / "steady.starts").read_text() == "2"
        wait_for(lambda: "stopped on request" in (stack["run_dir"] / "logs" / "steady.log").read_text(), 5,
                 "the stop in steady's log")
    finally:
        follower.send_signal(signal.SIGINT)
        followed, _ = follower.communicate(timeout=30)
    assert "steady   | [launcher" in followed and "stopped on request" in followed
    assert f"started pid {after['pid']}" in followed


def test_logs_follow_stops_on_ctrl_c_even_when_started_with_sigint_ignored(stack):
    # A background job of a non-interactive shell (a script, CI) inherits SIGINT ignored; `logs -f` still
    # ends on Ctrl-C, as compose's does (it installs the handler itself).
    follower = subprocess.Popen([sys.executable, "-m", "services.cli", "logs", "--file", str(TEST_COMPOSE), "-f",
                                 "--tail", "1", "steady"], env=stack["env"], cwd=REPO, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        assert follower.stdout.readline().startswith("steady   | ")  # the last line: it is following now
        follower.send_signal(signal.SIGINT)
        follower.communicate(timeout=30)
    finally:
        if follower.poll() is None:
            follower.kill()
    assert follower.returncode == 130


def test_stop_leaves_the_service_down_and_start_brings_it_back(stack):
    env = stack["env"]
    before = service(env, "fragile")
    out = mf(env, "stop", "fragile")
    assert out.returncode == 0 and "fragile: stopped" in out.stdout, out.stderr
    assert service(env, "fragile")["state"] == "stopped" and not running(before["pid"])
    ps = json.loads(mf(env, "ps", "--json").stdout)["services"]["fragile"]
    assert ps["process"] == "stopped" and ps["ok"]  # stopped as asked: ps does not fail for it
    assert mf(env, "stop", "fragile").stdout.strip() == "fragile: was not running"
    start = mf(env, "start", "fragile")
    assert start.returncode == 0 and "fragile: started" in start.stdout, start.stderr
    healthy_again(env, "fragile", before["pid"])
    assert (stack["run_dir"] / "fragile.starts").read_text() == "2"
    assert mf(env, "ps").returncode == 0


def test_verbs_refuse_unknown_services_and_services_outside_the_stack(stack):
    env = stack["env"]
    unknown = mf(env, "stop", "nobody")
    assert unknown.returncode == 1 and "UnknownService" in unknown.stderr and "'nobody'" in unknown.stderr
    outside = mf(env, "restart", "broken")  # in the file (profile broken) but not started
    assert outside.returncode == 1 and "NotInStack" in outside.stderr and "--no-deps" in outside.stderr


def test_a_malformed_control_request_gets_an_error_and_the_launcher_carries_on(stack):
    state = read_state(stack["env"])
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(10)
        sock.connect(state["control"])
        sock.sendall(b"{oops\n")
        reply = json.loads(sock.makefile().readline())
    assert reply == {"ok": False, "error": {"kind": "BadRequest", "message": reply["error"]["message"]}}
    assert mf(stack["env"], "ps").returncode == 0


def test_up_no_deps_starts_a_service_without_its_stopped_dependency(stack):
    env = stack["env"]
    assert mf(env, "stop", "steady", "fragile").returncode == 0
    fragile = service(env, "fragile")
    out = mf(env, "up", "--no-deps", "fragile")
    assert out.returncode == 0 and "fragile: started" in out.stdout, out.stderr
    healthy_again(env, "fragile", fragile["pid"])
    assert service(env, "steady")["state"] == "stopped"  # its dependency stayed down
    steady = service(env, "steady")
    with_deps = mf(env, "up", "fragile")  # without --no-deps the dependency comes up too
    assert with_deps.returncode == 0 and "steady: started" in with_deps.stdout, with_deps.stderr
    assert "fragile: already running" in with_deps.stdout
    healthy_again(env, "steady", steady["pid"])


def test_up_adds_a_service_of_the_file_to_the_running_stack(stack):
    env = stack["env"]
    out = mf(env, "up", "--no-deps", "stubborn")
    assert out.returncode == 0 and "stubborn: started" in out.stdout, out.stderr
    state = read_state(env)
    assert "stubborn" in state["selected"] and state["services"]["stubborn"]["state"] == "running"
    assert mf(env, "stop", "stubborn", timeout=30).returncode == 0  # SIGTERM ignored: killed after 1.5 s
    assert not running(state["services"]["stubborn"]["pid"])


def test_down_after_the_verbs_leaves_nothing_behind(stack):
    env = stack["env"]
    pids = stack_pids(read_state(env))
    control = read_state(env)["control"]
    follower = subprocess.Popen([sys.executable, "-m", "services.cli", "logs", "--file", str(TEST_COMPOSE), "-f",
                                 "--tail", "0"], env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
    assert mf(env, "down").returncode == 0
    followed, _ = follower.communicate(timeout=20)  # `logs -f` ends by itself once the stack is down
    assert follower.returncode == 0 and "stopped" in followed
    assert not [pid for pid in pids if running(pid)]
    assert not Path(control).exists()
    assert mf(env, "stop", "steady").returncode == 1  # nothing to ask any more
