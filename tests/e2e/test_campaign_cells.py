"""`mirrorfield campaign` over cells on a real bus: killed and resumed it loses nothing, and one cell or two
give the same per-world results. The cells are stand-ins (tests/e2e/fake_cell.py) whose answers depend only
on the world and the experiment; the real stack's campaign is in tests/e2e/test_stack.py."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import zenoh

from bus.config import BusConfig
from tests.bus.bus_testing import free_port

pytestmark = pytest.mark.timeout(300)
ARGS = ["--worlds", "2", "--seed", "5", "--experiments", "copy-means,goal-override", "--no-stack", "--json"]


@pytest.fixture(scope="module")
def cells(tmp_path_factory):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(BusConfig(mode="router", listen=(endpoint,)).to_zenoh())
    env = {**os.environ, "MF_ZENOH_MODE": "client", "MF_ZENOH_CONNECT": endpoint, "MF_FAKE_DELAY": "0.4",
           "MF_RERUN": "off"}
    env.pop("MF_ZENOH_CONFIG", None)
    procs = [subprocess.Popen([sys.executable, "-m", "tests.e2e.fake_cell"], env={**env, "MF_CELL": c})
             for c in ("cellA", "cellB")]
    try:
        yield env
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)
        router.close()


def rows(out):
    lines = [json.loads(x) for x in (out / "trials.jsonl").read_text().splitlines()]
    return [r for r in lines if "robot" in r and r["experiment"] != "train"]


def key(r):
    return (r["world"], r["experiment"], r["robot"], r["success"], r["class"], r["reason"])


def campaign(env, out, *extra, timeout=240):
    return subprocess.run([sys.executable, "-m", "services.cli", "campaign", *ARGS, "--out", str(out), *extra],
                          env=env, capture_output=True, text=True, timeout=timeout)


def test_a_killed_campaign_resumes_and_matches_an_uninterrupted_one_on_one_cell(cells, tmp_path):
    one = campaign(cells, tmp_path / "one", "--cells", "cellA")
    assert one.returncode == 0, one.stderr
    summary = json.loads(one.stdout.strip().splitlines()[-1])
    cm = summary["table"]["copy-means"]
    assert set(cm) == {"goal-directed", "via-point"} and cm["goal-directed"]["trials"] == 2
    assert {"success", "trials", "wilson_low"} <= set(cm["via-point"]) and "scene_error_cm_p95" in summary
    assert (tmp_path / "one" / "summary.png").stat().st_size > 10_000

    out = tmp_path / "two"
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "campaign", *ARGS, "--out", str(out)],
                            env=cells, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    log = out / "trials.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not log.exists() or len(rows(out)) < 2):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(10)
    partial = rows(out)
    assert 2 <= len(partial) < 8, "the kill should land mid-campaign"
    resumed = campaign(cells, out)
    assert resumed.returncode == 0, resumed.stderr
    assert "cellA, cellB" in resumed.stderr  # spread over both cells
    final = rows(out)
    assert sorted(map(key, final)) == sorted(map(key, rows(tmp_path / "one")))  # nothing lost, nothing twice
    assert {r["cell"] for r in final} == {"cellA", "cellB"}
    assert [key(r) for r in final[:len(partial)]] == [key(r) for r in partial]  # what was done was kept
    assert json.loads(resumed.stdout.strip().splitlines()[-1])["table"] == summary["table"]


def test_without_any_cell_and_no_stack_it_fails_with_one_line(cells, tmp_path):
    env = {**cells, "MF_ZENOH_CONNECT": f"tcp/127.0.0.1:{free_port()}"}  # a router nobody runs
    proc = campaign(env, tmp_path / "none", timeout=120)
    assert proc.returncode == 1 and "mirrorfield campaign:" in proc.stderr
