"""End to end: train and the paper's three experiments through the whole stack, one process per service.

Decisions come from cognition's fields, feasibility from the planner's geometry, outcomes from the twin's
physics; the test only reads what the bus and the recording say. The via-point imitator runs on the same
observations (the paper's comparison) and must fail experiments 2 and 3 for its own reasons.
"""

import asyncio
import json
import subprocess
import sys

import pytest
import rerun.chunk

from bus.session import open_bus
from services.commands import demo
from services.telemetry.sink import Telemetry, TelemetryConfig
from twin.scenario import default

pytestmark = [pytest.mark.slow, pytest.mark.render, pytest.mark.timeout(1500)]
SERVICES = {"twin", "camera", "tracking", "cognition", "planner", "trial"}


@pytest.fixture(scope="module")
def rows(stack):
    tele = Telemetry(TelemetryConfig.from_env(), "trial")
    try:
        found = asyncio.run(demo.protocol(default(), telemetry=tele))
    finally:
        tele.close()
    return {r["robot"]["experiment"]: r for r in found}


@pytest.mark.asyncio
async def test_every_service_is_alive_in_its_own_process(stack):
    async with open_bus(service="e2e-probe", alive=False) as bus:
        assert SERVICES <= await bus.alive(2.0)
    state = json.loads(next((stack["run_dir"] / "launcher").glob("*.json")).read_text())
    pids = [s["pid"] for s in state["services"].values()] if isinstance(state.get("services"), dict) else []
    assert len(set(pids)) == len(pids)


def test_train_learns_both_links_from_a_naive_model_and_persists_them(rows, stack):
    trials = rows["train"]["records"]
    seen = [(r.decision.goal, r.decision.grip, r.decision.transport) for r in trials]
    assert seen == [("high", "PG", "AT"), ("low", "FG", "BT")]
    assert all(r.success for r in trials)
    assert (stack["run_dir"] / "cognition" / "links.npz").exists()


def test_copy_means_copies_pg_at_to_the_high_target(rows):
    r = rows["copy-means"]["robot"]
    assert r["observed"] == {"grip": "PG", "transport": "AT", "goal": "high"}
    assert (r["decision"]["goal"], r["decision"]["grip"], r["decision"]["transport"]) == ("high", "PG", "AT")
    assert r["outcome"] == {"placed_at": "high", "collisions": 0, "success": True}


def test_infer_goal_places_low_from_the_grasp_alone(rows):
    r = rows["infer-goal"]["robot"]
    assert r["observed"] == {"grip": "FG", "transport": None, "goal": None}
    assert (r["decision"]["goal"], r["decision"]["grip"], r["decision"]["transport"]) == ("low", "FG", "BT")
    assert r["outcome"] == {"placed_at": "low", "collisions": 0, "success": True}


def test_goal_override_chooses_pg_at_for_the_goal_the_human_reached_with_fg(rows):
    r = rows["goal-override"]["robot"]
    assert r["observed"]["grip"] == "FG" and r["observed"]["goal"] == "high"
    assert (r["decision"]["goal"], r["decision"]["grip"], r["decision"]["transport"]) == ("high", "PG", "AT")
    assert r["outcome"] == {"placed_at": "high", "collisions": 0, "success": True}


def test_goal_override_publishes_no_complete_decision_before_the_goal_is_taken_in(rows):
    # issue 12's race: vision names the goal from the carried object's heading and holds it pending until
    # then; cognition holds the means until it is not, so the Decision stream never holds a complete
    # decision for the goal the grasp alone suggests (FG + BT + low), before or after the goal is seen
    obs = rows["goal-override"]["records"][0].observation
    goal_seen = next(ev.t for _, ev in obs.evidence if ev.goal_visible and ev.goal is not None)
    assert any(ev.goal_pending for _, ev in obs.evidence if ev.t < goal_seen)
    done = [(d.t, (d.goal, d.grip, d.transport)) for _, d in obs.decisions if d.complete]
    assert done and {labels for _, labels in done} == {("high", "PG", "AT")}, done
    assert done[0][0] >= goal_seen - 1e-6, (done[0], goal_seen)


def test_infer_goal_leaks_no_goal_evidence_and_still_decides_from_the_grasp(rows):
    obs = rows["infer-goal"]["records"][0].observation
    assert not any(ev.goal is not None for _, ev in obs.evidence)
    done = [(d.goal, d.grip, d.transport) for _, d in obs.decisions if d.complete]
    assert done and set(done) == {("low", "FG", "BT")}, done


def test_with_the_robots_bridge_the_grasp_decides_at_once_and_without_it_the_means_wait(rows):
    # vision sees the human's bridge (Evidence.demonstrator_bar): the robot's own in experiment 2, so the
    # grasp decides within a few frames of sim time (issue 15's latency); the bar removed in experiment 3
    infer, override = (rows[n]["records"][0].observation for n in ("infer-goal", "goal-override"))
    first = next(ev for _, ev in infer.evidence if ev.grip_visible and ev.grip is not None)
    assert first.demonstrator_bar is True
    decided = next(d for _, d in infer.decisions if d.complete)
    assert decided.t - first.t <= 0.3 + 1e-6, (first.t, decided.t)
    grips = [ev for _, ev in override.evidence if ev.grip_visible and ev.grip is not None]
    assert grips and all(ev.demonstrator_bar is False for ev in grips)


def test_the_viapoint_imitator_succeeds_only_where_there_is_something_feasible_to_copy(rows):
    vp = {name: rows[name]["viapoint"] for name in ("copy-means", "infer-goal", "goal-override")}
    assert vp["copy-means"]["outcome"]["success"] and vp["copy-means"]["copied"]["via_points"] > 10
    assert not vp["infer-goal"]["outcome"]["success"] and vp["infer-goal"]["why"].startswith("nothing to follow")
    assert vp["infer-goal"]["copied"]["via_points"] == 0  # the robot did not move
    assert vp["goal-override"]["copied"]["grip"] == "FG" and not vp["goal-override"]["outcome"]["success"]
    assert vp["goal-override"]["why"].startswith("collided") and "bar" in vp["goal-override"]["why"]


def test_the_experiment_command_prints_the_contract_json(rows, stack):
    proc = subprocess.run([sys.executable, "-m", "services.cli", "experiment", "infer-goal", "--json"],
                          env=stack["env"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert set(report) == {"experiment", "observed", "decision", "outcome", "wall_s"}
    assert report["decision"]["goal"] == "low" and report["outcome"]["success"]
    # Progress on stderr: the trial's phases as the trial announced them, each with an ETA.
    progress = [line for line in proc.stderr.splitlines() if line.startswith("[infer-goal 1/1] ")]
    for phase in ("start:", "demonstration", "decision: low FG+BT", "executed:", "result:"):
        assert any(phase in line for line in progress), (phase, proc.stderr)
    assert all(line.endswith(" s)") and "(ETA " in line for line in progress), proc.stderr


def test_the_campaigns_quick_form_runs_a_randomized_world_on_this_cell(rows, stack, tmp_path):
    """`mirrorfield campaign --worlds 1 --seed 1 --json`, copy-means only, through this stack's trial service
    (the full quick form, 20 worlds and every experiment, is in the issue's note, not in CI)."""
    out = tmp_path / "campaign"
    proc = subprocess.run([sys.executable, "-m", "services.cli", "campaign", "--worlds", "1", "--seed", "1",
                           "--experiments", "copy-means", "--out", str(out), "--no-stack", "--json"],
                          env=stack["env"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    cell = stack["env"].get("MF_CELL") or "cell0"  # the stack's own cell (a developer may export MF_CELL)
    assert f"1 cell(s): {cell}" in proc.stderr and "campaign:" in proc.stderr  # the progress bar
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    robot = summary["table"]["copy-means"]["goal-directed"]
    assert (robot["success"], robot["trials"]) == (1, 1) and 0.0 < robot["wilson_low"] < 1.0
    assert summary["table"]["copy-means"]["via-point"]["trials"] == 1
    assert summary["scene_error_cm_p95"] is not None and summary["scene_error_cm_p95"] < 2.0
    lines = [json.loads(x) for x in (out / "trials.jsonl").read_text().splitlines()]
    world = next(r for r in lines if r.get("kind") == "world")
    assert world["world"] == 0 and "[render]" in world["scenario"]  # a drawn world, not the default
    vp = next(r for r in lines if r.get("robot") == "via-point")
    assert vp["facts"]["copied"]["via_points"] > 10  # the imitator followed the tracked hand path
    assert (out / "summary.png").exists() and (out / "failures.json").exists()


def test_the_saved_recording_holds_every_service_part(rows, stack):
    demo.down(stack["env"])  # the hub writes the rest of run.rrd as it stops
    paths = {chunk.entity_path for chunk in rerun.chunk.RrdReader(stack["run_dir"] / "run.rrd").stream()}
    expected = {"/camera/left/image", "/camera/right/image", "/cognition/fields/PFC", "/cognition/fields/F5_G",
                "/cognition/decision", "/planner/R", "/world/plan/transport", "/world/robot/joints/A1",
                "/world/object", "/world/scene", "/trial/events"}
    assert expected <= paths, sorted(expected - paths)
