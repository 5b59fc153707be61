"""A sequence trial (issue 16) through the trial protocol: every act decided, planned in a chain from
where the last ended, executed without a reset in between, each act judged by where its object rests.

Cognition here is a scripted stand-in answering one Decision per act (its sequence dynamics are
engineer F1's, cognition/sequence*.py): it pins down the protocol, not the fields. The first tests use
stand-ins for everything (cheap); the last runs the real planner service and the real twin physics
(demonstrator and robot, no rendering) with perfect perception: a two-act sequence end to end.
"""

import asyncio
import dataclasses

import numpy as np
import pytest

from bus.fake import FakeNetwork, open_fake_bus
from bus.messages import (Ack, Decision, DemoDone, ObjectRest, Outcome, PlanReply, PlanRequest, PlayDemo, Reset,
                          SceneQuery, Stage, Trajectory, TrialStart, TrialStarted)
from services.protocol.experiments import preset
from services.protocol.sequence import SequenceRecord
from services.protocol.trial import Timeouts, Trial
from tests.scenes import scene_message_of
from twin.scenario import default, loads

FAST = Timeouts(quiet=0.1, settle_max=2.0)


def decision(act: int, obj: str | None, goal: str, grip: str, transport: str, complete: bool = True) -> Decision:
    return Decision(t=1.0 + act, goal=goal, grip=grip, transport=transport, chain=f"{grip}-{transport}",
                    t_goal=1.0, t_grip=1.0, t_transport=1.0, t_chain=1.0, complete=complete, incarnation="one",
                    act=act, object=obj)


def script(scenario, **changes) -> list[Decision]:
    """The scripted cognition: the demonstrated acts (what learned fields would decide), `changes` per act."""
    out = []
    for k, a in enumerate(scenario.sequence):
        kw = dict(obj=a.object, goal=a.goal, grip=a.grip, transport=a.transport) | changes.get(f"act{k}", {})
        out.append(decision(k, **kw))
    return out


class Cell:
    """Twin, tracking, scripted cognition and planner stand-ins; `calls` records the requests."""

    PLANNER = True  # a stand-in planner too (PhysicalCell: the real one)

    def __init__(self, bus, decisions, plan_fails_at: int | None = None, misplace_at: int | None = None):
        self.bus, self.decisions, self.calls = bus, decisions, []
        self.plan_fails_at, self.misplace_at = plan_fails_at, misplace_at
        self.requests: list[PlanRequest] = []
        self.executed: list[Trajectory] = []
        self.rests: dict[str, str | None] = {}
        k = bus.keys
        bus.serve(k.twin_stage, Stage, self.stage)
        bus.serve(k.twin_reset, Reset, self.ack("reset"))
        bus.serve(k.tracking_trial, TrialStart, self.tracking)
        bus.serve(k.cognition_trial, TrialStart, self.cognition)
        bus.serve(k.twin_demo, PlayDemo, self.demo)
        if self.PLANNER:
            bus.serve(k.planner_plan, PlanRequest, self.plan)
        bus.serve(k.twin_execute, Trajectory, self.execute)
        bus.serve(k.tracking_scene_query, SceneQuery, self.scene)

    def ack(self, name):
        async def handler(req):
            self.calls.append(name)
            if name == "reset":
                self.rests = {o.color: None for o in self.scenario.objects}
            return Ack()
        return handler

    async def stage(self, req: Stage):
        self.scenario = loads(req.scenario)
        self.calls.append("stage")
        return Ack()

    async def tracking(self, req: TrialStart):
        self.calls.append(f"tracking:acts={req.acts}")
        return Ack()

    async def cognition(self, req: TrialStart):
        self.calls.append(f"cognition:acts={req.acts}")
        return TrialStarted(trial=req.trial, links="naive", incarnation="one")

    async def scene(self, req):
        return scene_message_of(self.scenario)

    async def demo(self, req):
        self.calls.append("demo")
        for ev in self.evidence():
            await self.bus.publish(self.bus.keys.tracking_evidence, ev)
        for d in self.decisions:
            await self.bus.publish(self.bus.keys.cognition_decision, d)
        return DemoDone(t=20.0, duration=14.0, placed_at="high", frames=140)

    def evidence(self) -> list:
        """What vision saw, per act: the demonstrated labels, hidden after the grasp where occluded."""
        from bus.messages import Evidence

        out = []
        for k, a in enumerate(self.scenario.sequence):
            hidden = a.occlusion == "after-grasp"
            out.append(Evidence(t=1.0 + k, index=k, grip=a.grip, grip_confidence=0.9, grip_visible=True,
                                transport=None if hidden else a.transport, transport_confidence=0.9,
                                transport_visible=not hidden, goal=None if hidden else a.goal, goal_confidence=0.9,
                                goal_visible=not hidden, color=a.object, color_confidence=1.0, hand=None,
                                object=None, act=k))
        return out

    async def plan(self, req: PlanRequest):
        self.requests.append(req)
        k = len(self.requests) - 1
        self.calls.append(f"plan:{req.object} {req.grip}+{req.transport}->{req.goal}")
        if k == self.plan_fails_at:
            return PlanReply(t=req.t, ok=False, reason="no FG transport path", telemetry={})
        q = np.tile(np.asarray(req.start, float), (2, 1))
        q[1, 0] += 0.1 * (k + 1)  # each plan ends somewhere else: the next must start there
        return PlanReply(t=req.t, ok=True, reason="ok", telemetry={"plan_ms": 1.0},
                         trajectory=Trajectory(times=np.array([0.0, 1.0]), q=q, grip=req.grip))

    async def execute(self, req: Trajectory):
        self.executed.append(req)
        self.calls.append(f"execute:{req.object}:{'resume' if req.resume else 'reset'}")
        k = len(self.executed) - 1
        goal = self.requests[k].goal
        self.rests[req.object] = None if k == self.misplace_at else goal
        objects = {c: ObjectRest(placed_at=g, position=[0.0, 0.0, 0.0], upright=True) for c, g in self.rests.items()}
        return Outcome(t=30.0 + k, placed_at=self.rests[req.object], object_position=np.zeros(3), upright=True,
                       collisions=0, contacts=[], duration=5.0, max_tracking_error=0.01, objects=objects)


async def run_with(cell_kw, scenario, decisions=None):
    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        cell = Cell(sb, script(scenario) if decisions is None else decisions, **cell_kw)
        rec = await Trial(tb, timeouts=FAST).run("sequence-train", scenario, weights="naive")
    return cell, rec


def sequence_scenario(name="sequence-infer"):
    return preset(name, default())[-1]


@pytest.mark.asyncio
async def test_a_sequence_runs_every_act_in_a_chain_and_judges_each():
    sc = sequence_scenario()
    cell, rec = await run_with({}, sc)
    assert cell.calls == ["stage", "reset", "tracking:acts=2", "cognition:acts=2", "demo",
                          "plan:red PG+AT->high", "reset", "execute:red:reset",
                          "plan:blue FG+BT->low", "execute:blue:resume"]
    assert isinstance(rec, SequenceRecord) and rec.success
    r0, r1 = cell.requests
    assert r0.placed == {} and r1.placed == {"red": "high"}  # act 0's object is an obstacle on its target
    assert np.allclose(r1.start, cell.executed[0].q[-1])  # act 1 starts where act 0 ended
    report = rec.report()
    assert [a["success"] for a in report["acts"]] == [True, True] and report["outcome"]["success"]
    assert report["acts"][1]["shown"]["occlusion"] == "after-grasp"
    assert report["acts"][1]["outcome"]["placed"] == {"red": "high", "blue": "low"}
    # what vision saw, per act: act 0 in full, act 1 its grasp only
    assert report["observed"] == report["acts"][0]["observed"] == {"grip": "PG", "transport": "AT", "goal": "high"}
    assert report["acts"][1]["observed"] == {"grip": "FG", "transport": None, "goal": None}


@pytest.mark.asyncio
async def test_an_act_that_misplaces_its_object_fails_and_the_next_is_not_tried():
    cell, rec = await run_with({"misplace_at": 0}, sequence_scenario())
    assert [a.success for a in rec.acts] == [False, False] and not rec.success
    assert rec.acts[1].why == "not tried: an earlier act failed" and rec.acts[1].plan is None
    assert [c for c in cell.calls if c.startswith("execute")] == ["execute:red:reset"]


@pytest.mark.asyncio
async def test_an_act_without_a_complete_decision_or_an_object_is_not_executed():
    sc = sequence_scenario()
    cell, rec = await run_with({}, sc, script(sc, act1=dict(complete=False)))
    assert rec.acts[0].success and not rec.acts[1].success
    assert rec.acts[1].why == "no complete decision for this act"
    cell, rec = await run_with({}, sc, script(sc, act1=dict(obj=None)))
    assert rec.acts[1].why == "the decision names no object"
    cell, rec = await run_with({}, sc, script(sc)[:1])  # act 1 never decided
    assert rec.acts[1].decision is None and rec.acts[1].why == "no complete decision for this act"


@pytest.mark.asyncio
async def test_a_wrong_object_or_goal_is_judged_from_where_the_objects_rest():
    sc = sequence_scenario()
    # the robot moves the objects in the other order (blue first): neither act's object is where it was shown
    swapped = script(sc, act0=dict(obj="blue", goal="low", grip="FG", transport="BT"),
                     act1=dict(obj="red", goal="high", grip="PG", transport="AT"))
    cell, rec = await run_with({}, sc, swapped)
    assert [r.object for r in cell.requests] == ["blue"]  # act 0 moved blue to low: red is not on high
    assert not rec.acts[0].success and not rec.success
    assert rec.report()["acts"][0]["outcome"]["placed"] == {"red": None, "blue": "low"}


@pytest.mark.asyncio
async def test_an_object_vision_did_not_see_is_a_failed_plan_not_a_crash():
    sc = sequence_scenario()
    cell, rec = await run_with({}, sc, script(sc, act1=dict(obj="green")))
    assert rec.acts[0].success and not rec.acts[1].success
    assert rec.acts[1].why == "no plan: perception: the green object was not seen (objects seen: blue, red)"
    assert len(cell.requests) == 1  # the planner was not asked


@pytest.mark.asyncio
async def test_a_failed_plan_names_the_act_and_stops_the_sequence():
    cell, rec = await run_with({"plan_fails_at": 1}, sequence_scenario())
    assert rec.acts[0].success and not rec.acts[1].success
    assert rec.acts[1].why == "no plan: no FG transport path"
    assert [c for c in cell.calls if c.startswith("execute")] == ["execute:red:reset"]


def test_single_act_trials_are_unchanged():
    assert len(default().sequence) == 1
    assert all(len(s.sequence) == 1 for s in preset("train", default()))


# ---------------------------------------------------------------- the real planner and physics


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    from planner import network, robot

    return network.load_or_build(robot.load_or_default(), network.NetworkParams(),
                                 tmp_path_factory.mktemp("network-cache"))


class PhysicalCell(Cell):
    """Cell with the real twin physics (twin.sim.TwinSim: demonstrator and robot, no cameras)."""

    PLANNER = False

    async def stage(self, req: Stage):
        from twin.sim import TwinSim

        self.scenario = loads(req.scenario)
        self.sim = TwinSim(self.scenario)
        return Ack()

    def ack(self, name):
        async def handler(req):
            if name == "reset":
                self.sim.reset()
            return Ack()
        return handler

    async def demo(self, req):
        from services.nodes.twin import _rests

        sim = self.sim
        sim.start_demonstration()
        while not sim.activity().done:
            sim.advance(0.1)
        sim.finish()
        sim.advance(0.3)
        for d in self.decisions:
            await self.bus.publish(self.bus.keys.cognition_decision, d)
        return DemoDone(t=sim.t, duration=sim.t, placed_at=sim.placed_at(), frames=0,
                        objects=_rests(sim.world.rests(), sim.t))

    async def execute(self, req: Trajectory):
        from services.nodes.twin import _rests
        from twin import execution

        sim = self.sim
        traj = execution.Trajectory(times=req.times, q=req.q, grip=req.grip, t_close=req.t_close,
                                    t_open=req.t_open, close_s=req.close_s, open_s=req.open_s,
                                    interpolation=req.interpolation)
        sim.start_execution(traj, req.object, req.resume)
        while not sim.activity().done:
            sim.advance(0.1)
        sim.finish()
        o = sim.last_outcome
        return Outcome(t=sim.t, placed_at=o.placed_at, object_position=np.array(o.object_position),
                       upright=o.upright, collisions=o.collisions, contacts=list(o.contacts), duration=o.duration,
                       max_tracking_error=o.max_tracking_error, objects=_rests(o.objects, sim.t))


@pytest.mark.asyncio
async def test_a_two_act_sequence_end_to_end_through_the_planner_and_the_physics(net):
    from services.nodes.planner import PlannerConfig, PlannerService
    from services.nodes.planner import serve as serve_planner

    sc = sequence_scenario()
    network = FakeNetwork()
    async with open_fake_bus(network, service="stack") as sb, open_fake_bus(network, service="planner") as pb, \
            open_fake_bus(network, service="trial") as tb:
        PhysicalCell(sb, script(sc))
        planner = asyncio.create_task(serve_planner(pb, PlannerService(PlannerConfig(), net=net)))
        try:
            await asyncio.sleep(0)
            rec = await Trial(tb, timeouts=dataclasses.replace(FAST, plan=120.0)).run(
                "sequence-infer", sc, weights="naive")
        finally:
            planner.cancel()
            await asyncio.gather(planner, return_exceptions=True)
    # the demonstrator played both acts: red on high, blue on low
    assert {c: r.placed_at for c, r in rec.demo.objects.items()} == {"red": "high", "blue": "low"}
    rows = rec.report()["acts"]
    assert [a.plan is not None and a.plan.ok for a in rec.acts] == [True, True], rows
    assert rec.success, rows
    assert rows[1]["outcome"]["placed"] == {"red": "high", "blue": "low"}
    assert rows[0]["outcome"]["collisions"] == 0 and rows[1]["outcome"]["collisions"] == 0


# ---------------------------------------------------------------- the via-point imitator's view, per act


def evidence_of(scenario, dt: float = 0.1):
    """The Evidence a perfect tracker would publish for `scenario`'s sequence (the demonstrator's truth):
    each act's hand and object tracks, hidden after the grasp where the act is occluded."""
    from bus.messages import Evidence
    from twin import demo_sequence

    sp = demo_sequence.plan(scenario)
    out = []
    for i, t in enumerate(np.arange(0.0, sp.duration, dt)):
        k, u = sp.local(float(t))
        p, a = sp.plans[k], scenario.sequence[k]
        held = [s for s in p.segments if s.holding]
        grasped, released = held[0].t0, held[-1].t1
        obj = p.object_pose(min(max(u, grasped), released - 1e-6))[:3, 3]
        hidden = a.occlusion == "after-grasp" and u >= p.grasp_time
        seen = u >= p.grasp_time
        out.append(Evidence(t=float(t), index=i, grip=a.grip if seen else None, grip_confidence=1.0 if seen else 0.0,
                            grip_visible=seen, transport=None, transport_confidence=0.0, transport_visible=False,
                            goal=None, goal_confidence=0.0, goal_visible=False, color=a.object, color_confidence=1.0,
                            hand=None if hidden else [float(v) for v in p.hand_pose(u)[:3, 3]],
                            object=None if hidden else [float(v) for v in obj], act=k))
    return out


def test_the_imitator_sees_each_act_apart_and_nothing_to_follow_where_hidden():
    from services.protocol.sequence import seen_paths
    from twin import layout

    sc = sequence_scenario("sequence-infer")
    (c0, p0), (c1, p1) = seen_paths(evidence_of(sc), 2)
    assert (c0, c1) == ("red", "blue")
    assert p0.complete and p0.grip == "PG"
    high = layout.place_position(sc, "high")
    assert np.linalg.norm(np.subtract(p0.end, high)) < 0.03  # act 0's copy ends on the high target
    assert not p1.complete and "no path to follow" in p1.missing
    # shown in full, both acts have a path
    full = preset("sequence-train", default())[0]
    assert all(p.complete for _, p in seen_paths(evidence_of(full), 2))
