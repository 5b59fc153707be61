"""Record and replay, and the bus tools, through real service processes with NO twin running.

The stack is deploy/compose.yaml's router, rerun, tracking and cognition (`up -d --no-deps`: no camera, no
twin). The shipped fixture tests/e2e/data/demo_pg_at_high.mcap (made by tests/e2e/make_replay_fixture.py:
a live demonstration of PG + AT to the high target, the twin unpaced, JPEG frames at 640 x 480) is replayed
into them: its camera frames and infos and the twin's state go out; tracking and cognition, alive, make
evidence and decisions anew, which must equal the recorded ones exactly (same labels, same model times),
twice in a row and at two speeds (the tests run in file order on one stack: the first replay finds cognition
as fresh as the recording did). `call`, `topic pub`, `topic echo` and `record` are tried on the same stack.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from bus.bag import read
from bus.config import BusConfig
from bus.errors import BadMessage, BusConfigError
from bus.inbox import Queue
from bus.messages import Decision, Evidence, decode
from bus.session import open_bus
from services.commands import demo
from services.commands.topic import pub_message

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]
REPO = Path(__file__).resolve().parents[2]
FIXTURE = Path(__file__).resolve().parent / "data" / "demo_pg_at_high.mcap"
STACK = "router,rerun,tracking,cognition"


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    run_dir = Path(tmp_path_factory.mktemp("replay")) / "run"
    run_dir.mkdir()
    env = demo.stack_env(run_dir, paced=False)
    env["MF_CELL"] = f"replay{uuid.uuid4().hex[:6]}"  # a cell of its own: nothing else can leak in
    # No twin to calibrate from: tracking takes the recorded cameras' parameters (the explicit test option)
    # and declares itself alive once it has them, so the recorded CameraInfo is announced while `up` waits.
    env["MF_TRACKING_TRUE_CAMERAS"] = "1"
    up = subprocess.Popen([sys.executable, "-m", "services.cli", "up", "-d", "--only", STACK, "--no-deps",
                           "--run-dir", str(run_dir), "--wait-timeout", "180"], env=env, cwd=REPO,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    asyncio.run(announce_recorded_cameras(env, up))
    out, err = up.communicate(timeout=300)
    try:
        assert up.returncode == 0, out + err
        state = json.loads(next((run_dir / "launcher").glob("*.json")).read_text())
        assert set(state["selected"]) == set(STACK.split(","))  # --no-deps: no camera, no twin
        yield {"env": env, "run_dir": run_dir}
    finally:
        demo.down(env)


async def announce_recorded_cameras(env, up: subprocess.Popen) -> None:
    """Publish the recording's CameraInfo (as the absent camera service would) until `up` has returned."""
    from bus.keys import Keys
    from bus.messages import CameraInfo

    _, records = read(FIXTURE)
    infos = {r.key.rsplit("/", 1)[1]: decode(CameraInfo, r.payload) for r in records if "/camera/info/" in r.key}
    keys = Keys(env["MF_CELL"])
    config = BusConfig(cell=env["MF_CELL"], mode="client",
                       connect=(f"tcp/127.0.0.1:{env['MF_ROUTER_PORT']}",))
    while up.poll() is None:
        try:
            async with open_bus(config, service="camera-stand-in", alive=False) as bus:
                while up.poll() is None:
                    for camera, info in infos.items():
                        await bus.publish(keys.camera_info(camera), info)
                    await asyncio.sleep(0.5)
        except Exception:  # noqa: BLE001 - the router is not up yet: try again
            await asyncio.sleep(0.5)


def mf(env, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.cli", *args], env=env, cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


def recorded(key_end: str, cls):
    _, records = read(FIXTURE)
    return [decode(cls, r.payload) for r in records if r.key.endswith(key_end)]


async def replay_and_collect(env, *replay_args: str) -> tuple[subprocess.CompletedProcess, list, list]:
    """Replay the fixture with the CLI while this process collects the live decisions and evidence."""
    config = BusConfig.from_env(env)
    want_evidence = len(recorded("evidence", Evidence))  # one per stereo pair of the demonstration
    async with open_bus(config, service="replay-test", alive=False) as bus:
        decisions = bus.subscribe(bus.keys.cognition_decision, Decision, Queue(10_000))
        evidence = bus.subscribe(bus.keys.tracking_evidence, Evidence, Queue(10_000))
        proc = await asyncio.to_thread(mf, env, "replay", str(FIXTURE), *replay_args)
        got_d, got_e = [], []
        # the replay returns once tracking has acked the last frame; the rest is on its way: wait for it
        with contextlib.suppress(asyncio.TimeoutError):  # (a shortfall shows in the comparisons)
            while len(got_e) < want_evidence:
                got_e.append(await evidence.recv(timeout=30))
            while not (got_d and got_d[-1].complete):  # the decisions end with the complete one
                got_d.append(await decisions.recv(timeout=30))
    return proc, got_d, got_e


def test_the_fixture_is_one_small_demonstration():
    meta, records = read(FIXTURE)
    assert FIXTURE.stat().st_size < 3_000_000
    assert meta["cell"] == "fixture" and "camera/**" in meta["keys"]
    assert not any("/twin/frame/" in r.key for r in records)
    times = [r.sim_time for r in records]
    assert times == sorted(times)
    final = recorded("cognition/decision", Decision)[-1]
    assert (final.goal, final.grip, final.transport, final.complete) == ("high", "PG", "AT", True)


REGENERATE = ("if tracking or cognition changed on purpose, regenerate the fixture: "
              "`.venv/bin/python -m tests.e2e.make_replay_fixture` (about a minute)")


def test_replaying_into_tracking_and_cognition_gives_the_recorded_decisions(stack):
    proc, decisions, evidence = asyncio.run(replay_and_collect(stack["env"], "--speed", "0", "--trial-start",
                                                               "naive"))
    assert proc.returncode == 0, proc.stderr
    assert "not replaying the recorded keys of cognition, tracking" in proc.stderr
    assert "paced by the acks of tracking" in proc.stderr
    stack["first"] = (decisions, evidence)
    final = decisions[-1] if decisions else None
    assert final is not None and (final.goal, final.grip, final.transport, final.complete) == ("high", "PG", "AT", True)
    assert without_incarnation(decisions) == without_incarnation(recorded("cognition/decision", Decision)), (
        "decisions differ from the recording; " + REGENERATE)
    assert evidence == recorded("evidence", Evidence), "evidence differs from the recording; " + REGENERATE


def without_incarnation(decisions: list[Decision]) -> list[Decision]:
    """Decisions less `incarnation`, which names the cognition process that made them."""
    return [dataclasses.replace(d, incarnation="") for d in decisions]


def without_trial_number(decisions: list[Decision]) -> list[Decision]:
    """Decisions less `trial`, cognition's count of observations since it started (the first replay runs on a
    fresh cognition, as the recording did, so there it matches too), and less `incarnation`."""
    return [dataclasses.replace(d, trial=0, incarnation="") for d in decisions]


def test_a_second_replay_paced_in_sim_time_decides_the_same_again(stack):
    proc, decisions, evidence = asyncio.run(replay_and_collect(stack["env"], "--speed", "8", "--trial-start",
                                                               "naive"))
    assert proc.returncode == 0, proc.stderr
    first_decisions, first_evidence = stack["first"]
    assert evidence == first_evidence
    assert without_trial_number(decisions) == without_trial_number(first_decisions)


def test_record_writes_what_the_live_services_publish(stack, tmp_path):
    out = tmp_path / "live.mcap"
    recorder = subprocess.Popen([sys.executable, "-m", "services.cli", "record", "-o", str(out), "tracking/evidence",
                                 "cognition/decision"], env=stack["env"], cwd=REPO, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        assert "recording" in recorder.stderr.readline()  # its subscriptions are declared
        # all the replay's evidence and decisions have been seen here, so they were sent to the recorder too
        proc, decisions, _ = asyncio.run(replay_and_collect(stack["env"], "--speed", "0", "--trial-start", "naive"))
        assert proc.returncode == 0, proc.stderr
    finally:
        recorder.send_signal(signal.SIGINT)  # it writes what is still on its way, then the footer
        _, err = recorder.communicate(timeout=30)
    assert recorder.returncode == 0, err
    _, records = read(out)
    keys = {r.key.split("/", 2)[2] for r in records}
    assert keys == {"tracking/evidence", "cognition/decision"}
    assert [decode(Evidence, r.payload) for r in records if r.key.endswith("evidence")] == stack["first"][1]
    assert {r.type for r in records} == {"Evidence", "Decision"}
    assert [decode(Decision, r.payload) for r in records if r.key.endswith("decision")] == decisions
    assert without_trial_number(decisions) == without_trial_number(stack["first"][0])


def test_call_prints_the_reply_of_a_queryable(stack):
    out = mf(stack["env"], "call", "tracking/scene_query", "--out-json")
    assert out.returncode == 0, out.stderr
    reply = json.loads(out.stdout.splitlines()[-1])
    assert reply["type"] == "Scene" and set(reply["reply"]["targets"]) == {"high", "low"}


@pytest.mark.parametrize("args, code, kind, error", [
    (["cognition/trial", "--json", '{"trial": 9, "experiment": "x", "weights": "links"}'], 1, "no-links",
     "NoLinks"),
    (["twin/reset"], 1, "timeout", "BusTimeout"),  # no twin: nobody answers
    (["cognition/trial", "--json", '{"trial": -1, "experiment": "x"}'], 2, "bad-request", "BadRequest"),
    (["cognition/trial", "--json", "[1]"], 2, "bad-request", "BadRequest"),
    (["cognition/decision"], 2, "bad-request", "BadRequest"),
], ids=["remote-error", "no-queryable", "invalid-field", "not-an-object", "a-stream"])
def test_call_fails_with_a_typed_error(stack, args, code, kind, error):
    out = mf(stack["env"], "call", *args, "--out-json", "--timeout", "3")
    assert out.returncode == code, out.stdout + out.stderr
    got = json.loads(out.stdout.splitlines()[-1])["error"]
    assert (got["kind"], got["error"]) == (kind, error) and f"{kind} ({error})" in out.stderr


def test_topic_pub_reaches_cognition_and_echo_decodes_by_the_key_type(stack):
    env = stack["env"]
    echo = subprocess.Popen([sys.executable, "-m", "services.cli", "topic", "echo", "cognition/decision", "--count",
                             "1", "--json", "--duration", "60"], env=env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    scene = {"t": 100.0, "bridge_position": [0.55, 0.0], "bar_height": 0.16, "bar_top": 0.2,
             "targets": {"high": [0.55, 0.22, 0.12], "low": [0.62, 0.22, 0.0]}, "object_position": None,
             "object_color": None, "markers_seen": 4}
    try:
        for _ in range(30):  # until echo (whose subscription we cannot see) has caught one of them
            pub = mf(env, "topic", "pub", "tracking/scene", "--json", json.dumps(scene))
            assert pub.returncode == 0 and "published 1 Scene" in pub.stdout, pub.stderr
            try:
                echo.wait(timeout=1.0)
                break
            except subprocess.TimeoutExpired:
                continue
    finally:
        if echo.poll() is None:
            echo.kill()
        out, err = echo.communicate(timeout=10)
    line = json.loads(out.splitlines()[0])
    assert line["type"] == "Decision" and line["source"] == "cognition"
    assert line["message"]["t"] == pytest.approx(100.0) and line["message"]["goal"] is None


@pytest.mark.parametrize("key, data, says", [
    ("tracking/scene", '{"bar_height": 0.1}', "missing field(s)"),
    ("tracking/scene", '{"bar_height": "high", "t": 0, "bridge_position": [0, 0], "bar_top": 0, "targets": {}, '
                       '"object_position": null, "object_color": null, "markers_seen": 0}',
     "Scene.bar_height: expected a float"),
    ("tracking/scene", "{not json", "not JSON"),
    ("twin/stage", "{}", "use `mirrorfield call"),
    ("no/such/key", "{}", "no message type is registered"),
    ("camera/frame/*", "{}", "not a wildcard"),
], ids=["missing-field", "wrong-type", "not-json", "a-queryable", "unknown-key", "wildcard"])
def test_topic_pub_validates_before_sending(key, data, says):
    with pytest.raises((BadMessage, BusConfigError)) as info:
        pub_message(key, "c0", data, None)
    assert says in str(info.value)


def test_topic_pub_of_an_invalid_message_exits_2_without_connecting():
    env = {k: v for k, v in os.environ.items() if not k.startswith("MF_")}
    env["MF_ZENOH_CONNECT"] = "tcp/127.0.0.1:1"  # nothing listens: an invalid message never gets that far
    out = mf(env, "topic", "pub", "tracking/scene", "--json", '{"bar_height": 0.1}', timeout=60)
    assert out.returncode == 2 and "invalid" in out.stderr and "missing field(s)" in out.stderr, out.stderr
