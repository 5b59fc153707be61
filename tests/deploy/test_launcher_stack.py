"""The launcher on a small real stack (router, rerun hub, tiny bus services), brought up with `up -d`.

The tests of this module share one stack and run in file order; the last one takes it down.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from deploy.launcher.health import alive_now
from tests.deploy.launcher_helpers import (isolated_env, mf, read_state, running, stack_pids, state_file,
                                   wait_for)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stack")
    env = isolated_env(tmp)
    run_dir = tmp / "run"
    up = mf(env, "up", "-d", "--run-dir", str(run_dir), "--wait-timeout", "40")
    log = (run_dir / "console.log").read_text() if (run_dir / "console.log").exists() else ""
    assert up.returncode == 0, f"up -d failed:\n{up.stdout}\n{up.stderr}\n{log}"
    yield {"env": env, "run_dir": run_dir, "up": up}
    state = read_state(env)
    mf(env, "down", "--timeout", "20")
    if state is not None:  # whatever a failed test left behind
        for pid in stack_pids(state):
            if running(pid):
                os.kill(pid, signal.SIGKILL)


# How long a restart may take before a test fails: only a bound on failure, each wait ends as soon as its
# condition holds. A SIGKILLed service's restart is end_group (its child's SIGTERM), the backoff (<= 1 s),
# a Python start with zenoh and the first health check: ~2 s idle, past 15 s on a 2-core machine at load 20
# (what made these tests fail in a loaded full run).
RESTART_WINDOW_S = 90.0


async def token_gone_after_sigkill(env: dict[str, str], service: str, pid: int) -> float:
    """SIGKILL `pid` and return the seconds until `service`'s token is reported gone, watched from one
    session opened beforehand (so the figure is zenoh's, not a new session's start-up under load)."""
    from bus.config import BusConfig
    from bus.session import open_bus

    async with open_bus(BusConfig.from_env(env), service="watcher", alive=False) as bus:
        watch = bus.watch_alive()
        try:
            async with asyncio.timeout(RESTART_WINDOW_S):
                async for name, alive in watch:  # starts with those alive now
                    if name == service and alive:
                        break
                os.kill(pid, signal.SIGKILL)
                killed = time.monotonic()
                async for name, alive in watch:
                    if name == service and not alive:
                        return time.monotonic() - killed
        finally:
            watch.close()
    raise AssertionError(f"the watch ended before {service}'s token went")


def bus_env(stack) -> dict[str, str]:
    env = stack["env"]
    return {"MF_CELL": env["MFT_CELL"], "MF_ZENOH_MODE": "client",
            "MF_ZENOH_CONNECT": f"tcp/127.0.0.1:{env['MFT_ROUTER_PORT']}"}


def status_json(stack) -> tuple[int, dict]:
    result = mf(stack["env"], "status", "--json")
    return result.returncode, json.loads(result.stdout)


def test_up_detached_brings_the_stack_to_healthy(stack):
    code, report = status_json(stack)
    assert code == 0, report
    assert report["phase"] == "healthy" and report["launcher_running"]
    assert set(report["services"]) == {"router", "rerun", "steady", "flaky", "fragile"}
    for name, row in report["services"].items():
        assert row["process"] == "running" and row["health"] == "alive", (name, row)
    assert "steady" in stack["up"].stdout  # up -d ends by printing the status table


def test_up_detached_prints_each_service_once_as_it_becomes_healthy(stack):
    rows = [line.split() for line in stack["up"].stderr.splitlines() if line.startswith("  ")]
    names = [row[0] for row in rows]
    assert sorted(names) == sorted({"router", "rerun", "steady", "flaky", "fragile"}), stack["up"].stderr
    assert all(row[1] == "healthy" for row in rows), stack["up"].stderr  # each has a healthcheck
    assert names.index("router") < names.index("steady")  # steady waits for a healthy router
    assert rows[-1][-1] == "(5/5)" and [float(r[2]) for r in rows] == sorted(float(r[2]) for r in rows)


def test_alive_probe_command_sees_a_service_through_the_router(stack):
    env = {**stack["env"], **bus_env(stack)}
    probe = [sys.executable, "-m", "deploy.probe", "alive"]
    assert subprocess.run([*probe, "steady"], env=env, capture_output=True, timeout=30).returncode == 0
    missing = subprocess.run([*probe, "nobody"], env=env, capture_output=True, text=True, timeout=30)
    assert missing.returncode == 1 and "nobody is not alive" in missing.stderr


def test_a_second_token_of_a_services_name_is_a_duplicate_for_status_probe_and_launcher(stack):
    from bus.config import BusConfig
    from bus.session import open_bus

    env = {**stack["env"], **bus_env(stack)}
    steady_pid = read_state(stack["env"])["services"]["steady"]["pid"]

    async def spoof():
        async with open_bus(BusConfig.from_env(bus_env(stack)), service="spoofer", alive=False) as bus:
            bus.declare_alive("steady")  # another process claims the name
            found = await asyncio.to_thread(wait_for, lambda: len(asyncio.run(alive_now(bus_env(stack)))
                                                               .get("steady", ())) == 2, 10, "the second token")
            code, report = await asyncio.to_thread(status_json, stack)
            probe = await asyncio.to_thread(subprocess.run, [sys.executable, "-m", "deploy.probe", "alive", "steady"],
                                            env=env, capture_output=True, text=True, timeout=30)
            return found, code, report, probe

    found, code, report, probe = asyncio.run(spoof())
    assert found
    row = report["services"]["steady"]
    assert code == 1 and not row["ok"] and row["duplicates"] == [os.getpid()] and "DUPLICATE" in row["health"]
    assert all(r["ok"] for name, r in report["services"].items() if name != "steady")
    assert probe.returncode == 1 and "DUPLICATE" in probe.stderr
    log = stack["run_dir"] / "logs" / "steady.log"
    wait_for(lambda: f"held by pid {os.getpid()}" in log.read_text(), 15, "the launcher to report the duplicate")
    assert f"only pid {steady_pid} counts" in log.read_text()
    wait_for(lambda: status_json(stack)[0] == 0, 15, "status to be clean once the spoofer is gone")


def test_the_launcher_counts_only_the_token_of_the_pid_it_started():
    from bus.health import Incarnation
    from deploy.launcher.health import token_holds

    members = {"steady": {Incarnation("steady", 4242, "aa")}}
    assert token_holds(members, "steady", 4242) and token_holds(members, "steady", None)
    assert not token_holds(members, "steady", 1234)  # a token of that name from another process
    assert not token_holds(members, "flaky", None)


def test_dependencies_start_first(stack):
    log = (stack["run_dir"] / "console.log").read_text()
    lines = log.splitlines()
    at = {name: next(i for i, line in enumerate(lines) if line.startswith(f"{name:<8} | ") and "started pid" in line)
          for name in ("router", "steady", "fragile")}
    router_healthy = next(i for i, line in enumerate(lines) if line.startswith("router") and "healthy" in line)
    steady_healthy = next(i for i, line in enumerate(lines) if line.startswith("steady") and "healthy" in line)
    assert at["router"] < router_healthy < at["steady"] < steady_healthy < at["fragile"]


def test_service_failing_at_start_is_restarted_on_failure(stack):
    assert (stack["run_dir"] / "flaky.starts").read_text() == "2"
    assert read_state(stack["env"])["services"]["flaky"]["restarts"] == 1


def test_logs_are_kept_per_service_and_shown_prefixed(stack):
    own = (stack["run_dir"] / "logs" / "flaky.log").read_text()
    assert "flaky: failing on purpose (start 1)" in own and "exited with 3; restarting" in own
    assert "flaky: up (start 2)" in own
    console = (stack["run_dir"] / "console.log").read_text()
    assert "flaky    | flaky: failing on purpose (start 1)" in console
    assert "steady   | steady: up (start 1)" in console


def test_rerun_hub_records_into_the_run_directory(stack):
    assert (stack["run_dir"] / "run.rrd").exists()


def test_sigkilled_on_failure_service_is_restarted_and_its_group_ended(stack):
    env = stack["env"]
    before = read_state(env)["services"]["steady"]
    child = int([line for line in (stack["run_dir"] / "steady.pids").read_text().split("\n")
                 if line.startswith("child")][-1].split()[1])
    assert running(child)
    os.kill(before["pid"], signal.SIGKILL)
    after = wait_for(lambda: (s := read_state(env)["services"]["steady"])["pid"] != before["pid"]
                     and s["healthy"] and s, RESTART_WINDOW_S, "steady to come back")
    assert after["restarts"] == before["restarts"] + 1
    assert not running(child), "the killed leader's child survived in its process group"
    assert "steady" in asyncio.run(alive_now(bus_env(stack)))


def test_sigkilled_service_leaves_the_alive_set_and_status_reports_it_down(stack):
    env = stack["env"]
    pid = read_state(env)["services"]["fragile"]["pid"]
    assert "fragile" in asyncio.run(alive_now(bus_env(stack)))
    assert asyncio.run(token_gone_after_sigkill(bus_env(stack), "fragile", pid)) < 3.0
    wait_for(lambda: "fragile" not in asyncio.run(alive_now(bus_env(stack), timeout=0.5)), RESTART_WINDOW_S,
             "fragile to leave the alive set of a fresh session too")
    code, report = status_json(stack)
    assert code == 1
    assert report["services"]["fragile"]["health"] == "down"
    assert report["services"]["fragile"]["process"] == f"exited {-signal.SIGKILL}"
    assert all(row["ok"] for name, row in report["services"].items() if name != "fragile")
    text = mf(env, "status")
    assert text.returncode == 1 and "fragile" in text.stdout and "down" in text.stdout


def test_restart_no_service_is_not_restarted(stack):
    time.sleep(1.5)  # longer than the test stack's largest restart delay (1 s)
    fragile = read_state(stack["env"])["services"]["fragile"]
    assert fragile["state"] == "exited" and fragile["restarts"] == 0
    assert (stack["run_dir"] / "fragile.starts").read_text() == "1"


def test_always_restarts_the_router_and_services_come_back_on_the_bus(stack):
    env = stack["env"]
    before = read_state(env)["services"]["router"]
    os.kill(before["pid"], signal.SIGKILL)
    after = wait_for(lambda: (s := read_state(env)["services"]["router"])["pid"] != before["pid"]
                     and s["healthy"] and s, RESTART_WINDOW_S, "the router to come back")
    assert after["restarts"] == before["restarts"] + 1
    # zenoh clients reconnect to the new router and declare their tokens again
    wait_for(lambda: {"steady", "flaky"} <= set(asyncio.run(alive_now(bus_env(stack), timeout=0.5))), RESTART_WINDOW_S,
             "steady and flaky to be alive through the new router")


def test_down_leaves_no_process_behind(stack):
    env = stack["env"]
    pids = stack_pids(read_state(env))
    assert len(pids) >= 6  # launcher, router, rerun wrapper + binary, steady + child, flaky
    down = mf(env, "down")
    assert down.returncode == 0, down.stderr
    left = [pid for pid in pids if running(pid)]
    assert not left, f"still running after down: {left}"
    assert not state_file(env).exists()
    assert mf(env, "status").returncode == 1
