"""The stack split across three hosts (network namespaces joined by veth links), one router per host in a
mesh over mutual TLS with logins and access control, the experiments end to end, telemetry from every
host in the one recording, and a link between two hosts dropped for a few seconds mid-protocol
(train, infer-goal, goal-override: copy-means runs in test_cells.py).

    host a  router-a, rerun hub, twin, camera, tracking     (the robot cell's machine)
    host b  router-b, cognition, planner                    (the thinking machine)
    host c  router-c, `mirrorfield experiment ...`          (the operator's machine)

Routers: b connects to a; c connects to a and b. Every process uses only the README's per-host settings
(MF_ROUTER_*, MF_RERUN_*, MF_BUS_*). The a-c link goes down for DROP_S seconds while infer-goal's
demonstration plays (the twin's DemoDone reply, its frames and tracking's evidence to the trial cross
it); zenoh's lease (10 s) outlives the drop, so TCP retransmits and the protocol completes: the test
measures how long after the link comes back the trial's next step (its decision) is published.
Root only (namespaces); skipped elsewhere with the reason.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
import rerun.chunk

from services.commands import certs as certs_cmd
from tests.multihost.netns import Hosts, unavailable

REPO = Path(__file__).resolve().parents[2]
WHY = unavailable()
pytestmark = [pytest.mark.slow, pytest.mark.render, pytest.mark.timeout(900),
              pytest.mark.skipif(WHY is not None, reason=f"multi-host tests: {WHY}")]
DROP_S = 3.0
# `up` arguments per host, as in the README: b runs its router but not the hub, c only its router
PLACEMENT = {"a": ["--only", "router,rerun,twin,camera,tracking"],
             "b": ["--profile", "router", "--only", "cognition,planner"],
             "c": ["--profile", "router"]}
# copy-means is train's first trial on the same naive model, and runs in tests/multihost/test_cells.py: left
# out here to keep this test near 2 minutes of CI
EXPECTED = {"train": ("low", "FG", "BT"), "infer-goal": ("low", "FG", "BT"), "goal-override": ("high", "PG", "AT")}


def mf(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", *args]


def host_env(hosts: Hosts, host: str, tmp: Path, run_id: str, certs: Path) -> dict[str, str]:
    """The README's settings of one host (and nothing else from the MF_* space of this shell)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MF_")}
    peers = {"a": [], "b": ["a"], "c": ["a", "b"]}[host]
    hub = "127.0.0.1" if host == "a" else hosts.address("a", host)
    env.update(MF_CELL="split", MF_RUN_ID=run_id, MF_BUS_CERTS=str(certs), MF_BUS_PROTO="tls",
               MF_ROUTER_NAME=f"router-{host}", MF_ROUTER_BIND="0.0.0.0", MF_ROUTER_HOST="127.0.0.1",
               MF_ROUTER_PEERS=",".join(f"tls/{hosts.address(p, host)}:7447" for p in peers),
               MF_RERUN_BIND="0.0.0.0", MF_RERUN_HOST=hub,
               MF_STATE_DIR=str(tmp / host / "launcher"), MF_RUN_DIR=str(tmp / host / "run"),
               # the demo's unpaced twin (services/commands/demo.py stack_env)
               MF_TWIN_PACED="0", MF_TWIN_ACK_FROM="tracking", MF_TWIN_SIZE="640x480", MF_TWIN_EXEC_FPS="2",
               MF_COGNITION_WEIGHTS=str(tmp / "b" / "links.npz"))
    return env


class Events:
    """`mirrorfield topic echo KEY` on host c (as the observer), lines with their wall arrival."""

    def __init__(self, hosts: Hosts, env: dict[str, str], key: str) -> None:
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        self.proc = hosts.popen("c", mf("topic", "echo", key), env, cwd=REPO, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.lines.put((time.monotonic(), line))

    def wait(self, *words: str, timeout: float = 240.0) -> float:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                at, line = self.lines.get(timeout=1.0)
            except queue.Empty:
                continue
            if all(w in line for w in words):
                return at
        raise AssertionError(f"no trial event with {words} within {timeout} s")

    def drain(self) -> None:
        while not self.lines.empty():
            self.lines.get_nowait()

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(10)


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    tmp = Path(tmp_path_factory.mktemp("split"))
    run_id = f"split-{uuid.uuid4().hex[:6]}"
    with Hosts.triangle() as hosts:
        certs = tmp / "certs"
        certs_cmd.make(certs, {f"router-{h}": tuple(hosts.addresses(h)) for h in "abc"})
        envs = {h: host_env(hosts, h, tmp, run_id, certs) for h in "abc"}
        started = time.monotonic()
        ups = {h: hosts.popen(h, mf("up", "-d", *PLACEMENT[h], "--run-dir", envs[h]["MF_RUN_DIR"],
                                    "--wait-timeout", "300"), envs[h], cwd=REPO, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT) for h in "abc"}
        try:
            for h, proc in ups.items():
                out, _ = proc.communicate(timeout=400)
                assert proc.returncode == 0, f"host {h} did not come up:\n{out[-2000:]}"
            result = {"hosts": hosts, "envs": envs, "tmp": tmp, "up_s": time.monotonic() - started,
                      "reports": {}, "walls": {}}
            client = {**envs["c"], "MF_RERUN_URL": f"rerun+http://{hosts.address('a', 'c')}:9876/proxy"}
            observer = {**client, "MF_BUS_USER": "observer"}
            events, progress = Events(hosts, observer, "trial/events"), Events(hosts, observer, "twin/progress")
            try:
                for name in EXPECTED:
                    began = time.monotonic()
                    proc = hosts.popen("c", mf("experiment", name, "--json", "--timeout", "120"), client, cwd=REPO,
                                       text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                    if name == "infer-goal":
                        events.wait("infer-goal", "phase: 'demonstration'")
                        progress.wait("activity: 'demonstration'")  # the twin's progress crosses the a-c link
                        hosts.link_down("a", "c")
                        time.sleep(DROP_S)  # the scenario: a link gone for a few seconds
                        progress.drain()  # what arrived before the link went down
                        hosts.link_up("a", "c")
                        back = time.monotonic()
                        result["recovered_s"] = progress.wait("twin/progress") - back
                        result["decision_after_s"] = events.wait("infer-goal", "phase: 'decision'") - back
                    out, err = proc.communicate(timeout=600)
                    assert proc.returncode == 0, f"{name} on the split stack failed: {err.strip()[-1500:]}"
                    result["reports"][name] = json.loads(out.strip().splitlines()[-1])
                    result["walls"][name] = time.monotonic() - began
            finally:
                events.close()
                progress.close()
            yield result
        finally:
            for h in "cba":
                hosts.run(h, mf("down"), envs[h], cwd=REPO, timeout=120)


def test_every_experiment_succeeds_on_the_split_stack(split):
    for name, (goal, grip, transport) in EXPECTED.items():
        r = split["reports"][name]
        d = r["decision"]
        assert (d["goal"], d["grip"], d["transport"]) == (goal, grip, transport), (name, r)
        assert r["outcome"] == {"placed_at": goal, "collisions": 0, "success": True}, (name, r)
    print(f"\nsplit stack: up in {split['up_s']:.1f} s; per experiment wall s (last trial's wall_s): "
          + ", ".join(f"{n} {split['walls'][n]:.1f} ({split['reports'][n]['wall_s']})" for n in EXPECTED))


def test_the_protocol_recovers_from_a_dropped_link(split):
    print(f"\na-c link down for {DROP_S:g} s during infer-goal's demonstration: the twin's progress reached "
          f"host c again {split['recovered_s']:.2f} s after the link came back, the trial's decision "
          f"{split['decision_after_s']:.2f} s after")
    assert split["reports"]["infer-goal"]["outcome"]["success"]
    assert split["recovered_s"] < 15.0  # well before anything gives up (zenoh's lease is 10 s)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a hub's file is streamed while it is written
def test_telemetry_from_all_three_hosts_is_in_the_one_recording(split):
    rrd = split["tmp"] / "a" / "run" / "run.rrd"
    deadline = time.monotonic() + 30
    paths: set[str] = set()
    wanted = {"/world/robot/joints/A1": "a (twin)", "/tracking/verdict/grip": "a (tracking)",
              "/cognition/decision": "b (cognition)", "/planner/R": "b (planner)", "/trial/events": "c (experiment)"}
    while time.monotonic() < deadline and not set(wanted) <= paths:
        paths = {chunk.entity_path for chunk in rerun.chunk.RrdReader(rrd).stream()} if rrd.exists() else set()
        time.sleep(0.5)
    assert set(wanted) <= paths, f"missing telemetry of {[wanted[p] for p in set(wanted) - paths]}"
