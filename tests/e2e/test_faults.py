"""Faults mid-trial are named: SIGKILL of each service (and of the router) during a trial, with the real stack.

One stack for the module (the launcher restarts what is killed: restart on-failure / always). Each cycle
starts a trial, waits until the demonstration is playing (a TrialEvent, not a sleep), SIGKILLs one
service's process and expects the trial to fail at once with ServiceFault naming that service and the
step, never a report with null fields; then it waits until the launcher has the service back and it
answers again (the restart-to-answering time is printed: `pytest -s` shows it). A router restart is
blamed on the router, not on whichever token zenoh reported gone first.
"""

import asyncio
import json
import os
import signal
import time
from pathlib import Path

import pytest

from bus.messages import Ack, Reset, TrialEvent, TrialStart, TrialStarted
from bus.session import open_bus
from services.commands import demo
from services.protocol.trial import ServiceFault, Trial
from twin.scenario import default

pytestmark = [pytest.mark.slow, pytest.mark.render, pytest.mark.timeout(600)]
STEP = "playing the demonstration"


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    run_dir = Path(tmp_path_factory.mktemp("faults")) / "run"
    run_dir.mkdir()
    env = demo.stack_env(run_dir, paced=False)
    saved = dict(os.environ)
    os.environ.update(env)
    try:
        demo.up(run_dir, env)
        yield {"run_dir": run_dir, "env": env}
    finally:
        demo.down(env)
        os.environ.clear()
        os.environ.update(saved)


def state(stack) -> dict:
    return json.loads((stack["run_dir"] / "launcher" / "mirrorfield.json").read_text())


async def until(predicate, timeout: float, what: str, period: float = 0.1):
    """`predicate()`'s value once truthy (async predicates awaited); AssertionError after `timeout` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        value = await value if asyncio.iscoroutine(value) else value
        if value:
            return value
        await asyncio.sleep(period)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


async def answers(bus, service: str) -> bool:
    """Whether `service` answers a request of its own now (its token alone for those without a queryable)."""
    k = bus.keys
    probe = {"twin": (k.twin_reset, Reset(), Ack),
             "cognition": (k.cognition_trial, TrialStart(trial=0, experiment="probe"), TrialStarted),
             "tracking": (k.tracking_trial, TrialStart(trial=0, experiment="probe"), Ack)}.get(service)
    try:
        if service not in await bus.alive(0.5):
            return False
        if probe is not None:
            await bus.request(*probe, timeout=2.0)
        return True
    except Exception:  # noqa: BLE001 - not answering yet, whatever the reason
        return False


# Killed in this order: each cycle needs the services killed before it back. The twin is last: its
# restart (SAPIEN scene, shader compilation) is the slowest, so for it only the launcher's restart is
# awaited (CI time); `mirrorfield bench soak` and the note give its restart-to-answering time.
SERVICES = ["cognition", "tracking", "camera", "planner", "router", "twin"]


@pytest.mark.asyncio
async def test_a_service_killed_mid_trial_fails_the_trial_naming_it_and_the_step(stack):
    restart_s = {}
    async with open_bus(service="fault-test", alive=False) as bus:
        trial = Trial(bus)
        await trial.ready(120.0)
        for victim in SERVICES:
            await trial.ready(60.0)  # every service alive (after a router restart too)
            events = bus.subscribe(bus.keys.trial_events, TrialEvent)
            run = asyncio.create_task(trial.run("copy-means", default(), weights="naive"))
            async for ev in events:  # the demonstration is playing: every service takes part now
                if ev.phase == "demonstration":
                    break
            events.close()
            pid = state(stack)["services"][victim]["pid"]
            os.kill(pid, signal.SIGKILL)
            killed = time.monotonic()
            with pytest.raises(ServiceFault) as info:
                await asyncio.wait_for(run, 30.0)
            assert (info.value.service, info.value.step) == (victim, STEP), str(info.value)
            assert f"{victim} died" in str(info.value)
            assert time.monotonic() - killed < 10.0  # named at once, not after the step's own timeout
            await until(lambda v=victim, p=pid: state(stack)["services"][v]["pid"] not in (None, p), 60.0,
                        f"the launcher to restart {victim}")
            if victim == "router":  # every client reconnects through the new router
                await until(lambda: answers(bus, "twin"), 60.0, "the stack to come back through the new router")
            elif victim != SERVICES[-1]:
                await until(lambda v=victim: answers(bus, v), 60.0, f"{victim} to answer again")
            restart_s[victim] = round(time.monotonic() - killed, 2)
    print(f"\nrestart-to-answering after SIGKILL (s; the twin: until restarted): {restart_s}")
    assert set(restart_s) == set(SERVICES)
