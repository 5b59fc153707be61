"""The campaign's quick form on the real stack: `mirrorfield campaign --worlds 1 --seed 1 --json`, copy-means only.

The campaign finds no cell on its (private) bus, starts a local stack with its trial service, runs one
randomized world (the goal-directed robot and the via-point imitator), writes its files and takes the
stack down. The full quick form (20 worlds, every experiment) is `mirrorfield campaign --worlds 20 --seed 1
--json`; its figures are in the issue's note, not in CI.
"""

import json
import os
import subprocess
import sys

import pytest

from tests.bus.bus_testing import free_port

pytestmark = [pytest.mark.slow, pytest.mark.render, pytest.mark.timeout(600)]


def test_the_quick_form_runs_a_world_on_a_local_stack_and_takes_it_down(tmp_path):
    router, rerun = free_port(), free_port()
    env = {**os.environ, "MF_ROUTER_PORT": str(router), "MF_RERUN_PORT": str(rerun),
           "MF_ZENOH_MODE": "client", "MF_ZENOH_CONNECT": f"tcp/127.0.0.1:{free_port()}"}  # no cell there
    env.pop("MF_ZENOH_CONFIG", None)
    out = tmp_path / "campaign"
    proc = subprocess.run([sys.executable, "-m", "services.cli", "campaign", "--worlds", "1", "--seed", "1",
                           "--experiments", "copy-means", "--out", str(out), "--json"],
                          env=env, capture_output=True, text=True, timeout=540)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "starting a local stack" in proc.stderr and "campaign" in proc.stderr  # the progress bar
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    robot = summary["table"]["copy-means"]["goal-directed"]
    assert (robot["success"], robot["trials"]) == (1, 1) and 0.0 < robot["wilson_low"] < 1.0
    assert summary["table"]["copy-means"]["via-point"]["trials"] == 1
    assert summary["scene_error_cm_p95"] is not None and summary["scene_error_cm_p95"] < 2.0
    rows = [json.loads(x) for x in (out / "trials.jsonl").read_text().splitlines()]
    world = next(r for r in rows if r.get("kind") == "world")
    assert world["world"] == 0 and "[render]" in world["scenario"]  # a drawn world, not the default
    vp = next(r for r in rows if r.get("robot") == "via-point")
    assert vp["facts"]["copied"]["via_points"] > 10  # the imitator followed the tracked hand path
    assert (out / "summary.png").exists() and (out / "failures.json").exists()
