"""The trial's protocol on the in-memory bus: the order of its requests, what it reads back, NoLinks.

The services here are stand-ins that answer from what they are asked (never from the experiment), so
the test pins down the protocol of services/protocol/trial.py, not the robot's behaviour (tests/e2e/test_stack.py).
"""

import asyncio

import numpy as np
import pytest

from bus.fake import FakeNetwork, open_fake_bus
from bus.messages import (Ack, Decision, DemoDone, Evidence, Outcome, PlanReply, PlanRequest, PlayDemo, Reinforcement,
                          Reset, SceneQuery, Stage, Trajectory, TrialEvent, TrialStart, TrialStarted)
from cognition import errors as cognition_errors
from services.protocol.trial import NoLinks, ServiceFault, Trial, Timeouts, UnreadableLinks
from tests.scenes import scene_message_of
from twin.scenario import default

FAST = Timeouts(quiet=0.1, settle_max=2.0)


class Stack:
    """Twin, tracking, cognition and planner stand-ins recording each request in `calls`."""

    def __init__(self, bus, links: bool | str = True):
        self.bus, self.links, self.calls = bus, links, []
        self.incarnation = "one"  # what cognition's decisions say
        self.during_demo = None  # called while the demonstration plays (a fault injected there)
        self.preempt = None  # the request that preempts the execution ("reset", ...), if any
        k = bus.keys
        bus.serve(k.twin_stage, Stage, self.ack("stage"))
        bus.serve(k.twin_reset, Reset, self.ack("reset"))
        bus.serve(k.tracking_trial, TrialStart, self.ack("tracking"))
        bus.serve(k.cognition_trial, TrialStart, self.cognition)
        bus.serve(k.twin_demo, PlayDemo, self.demo)
        bus.serve(k.planner_plan, PlanRequest, self.plan)
        bus.serve(k.twin_execute, Trajectory, self.execute)
        bus.serve(k.tracking_scene_query, SceneQuery, self.scene)

    async def scene(self, req):  # tracking's estimate (a perfect one: the default world)
        return scene_message_of(default())

    def ack(self, name):
        async def handler(req):
            self.calls.append(name)
            return Ack()
        return handler

    async def cognition(self, req: TrialStart):
        self.calls.append(f"cognition:{req.weights}")
        if self.links == "unreadable" and (req.weights == "links" or req.persist):
            raise cognition_errors.UnreadableLinks("links.npz: cannot read weights (File is not a zip file)")
        if req.weights == "links" and not self.links:
            raise cognition_errors.NoLinks("no links persisted")
        self.links = self.links or req.persist  # a persisting trial (train) leaves links behind
        return TrialStarted(trial=req.trial, links="naive", incarnation="one")

    async def demo(self, req):
        self.calls.append("demo")
        k = self.bus.keys
        await self.bus.publish(k.tracking_evidence, Evidence(
            t=1.0, index=3, grip="FG", grip_confidence=0.9, grip_visible=True, transport=None,
            transport_confidence=0.0, transport_visible=False, goal=None, goal_confidence=0.0, goal_visible=False,
            color="red", color_confidence=1.0, hand=None, object=None))
        await self.bus.publish(k.cognition_decision, Decision(
            t=1.4, goal="low", grip="FG", transport="BT", chain="FG-BT", t_goal=1.4, t_grip=1.2, t_transport=1.3,
            t_chain=1.25, complete=True, incarnation=self.incarnation))
        if self.during_demo is not None:
            await self.during_demo()
        return DemoDone(t=2.0, duration=1.5, placed_at="low", frames=20)

    async def plan(self, req: PlanRequest):
        self.calls.append(f"plan:{req.grip}+{req.transport}->{req.goal}:{req.reinforce}")
        traj = Trajectory(times=np.array([0.0, 1.0]), q=np.zeros((2, 6)), grip=req.grip)
        k = self.bus.keys  # R(t) before the reply, as services/nodes/planner.py publishes it
        await self.bus.publish(k.planner_reinforcement, Reinforcement(t=req.t, r=1.0, goal=req.goal))
        await self.bus.publish(k.planner_reinforcement, Reinforcement(t=req.t + 0.5, r=0.0, goal=req.goal))
        return PlanReply(t=req.t, ok=True, reason="ok", trajectory=traj, telemetry={"plan_ms": 12.0})

    async def execute(self, req):
        self.calls.append("execute")
        return Outcome(t=9.0, placed_at="low", object_position=np.zeros(3), upright=True, collisions=0,
                       contacts=[], duration=5.0, max_tracking_error=0.01, preempted=self.preempt is not None,
                       preempted_by=self.preempt or "")


@pytest.mark.asyncio
async def test_one_trial_runs_the_protocol_in_order_and_reports_what_came_back():
    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        stack = Stack(sb)
        events = tb.subscribe(tb.keys.trial_events, TrialEvent)
        trial = Trial(tb, timeouts=FAST)
        sc = default().with_demonstration(grip="FG", transport="BT", goal="low", occlusion="after-grasp")
        rec = await trial.run("infer-goal", sc, weights="links")
        assert stack.calls == ["stage", "reset", "tracking", "cognition:links", "demo",
                               "plan:FG+BT->low:True", "reset", "execute"]
        r = rec.report()
        assert r["observed"] == {"grip": "FG", "transport": None, "goal": None}
        assert r["decision"]["goal"] == "low" and r["outcome"] == {"placed_at": "low", "collisions": 0,
                                                                   "success": True}
        phases = []
        while "result" not in phases:
            phases.append((await asyncio.wait_for(events.__anext__(), 2.0)).phase)
        assert phases[0] == "start" and "decision" in phases
        assert phases.count("planned") == 3  # the plan, then R = 1 and R = 0 waited for (not slept for)


@pytest.mark.asyncio
async def test_links_that_cognition_does_not_have_raise_no_links():
    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        Stack(sb, links=False)
        with pytest.raises(NoLinks, match="no links persisted"):
            await Trial(tb, timeouts=FAST).run("infer-goal", default(), weights="links")


@pytest.mark.asyncio
async def test_an_experiment_on_links_runs_train_first_when_there_are_none_and_says_so():
    from services.protocol.experiments import run_experiment

    net = FakeNetwork()
    said = []
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        stack = Stack(sb, links=False)
        records = await run_experiment(Trial(tb, timeouts=FAST), "infer-goal", default(), say=said.append)
    starts = [c for c in stack.calls if c.startswith("cognition:")]
    assert starts == ["cognition:links", "cognition:naive", "cognition:keep", "cognition:links"]
    assert "running train first" in said[0]
    assert [r.experiment for r in records] == ["infer-goal"]
    assert records[0].scenario.demonstration.occlusion == "after-grasp"


@pytest.mark.asyncio
async def test_unreadable_links_are_their_own_kind_and_no_experiment_retrains_over_them():
    from services.protocol.experiments import run_experiment

    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        stack = Stack(sb, links="unreadable")
        with pytest.raises(UnreadableLinks, match="not a zip file"):
            await run_experiment(Trial(tb, timeouts=FAST), "infer-goal", default(), say=lambda _: None)
    assert [c for c in stack.calls if c.startswith("cognition:")] == ["cognition:links"]  # no train ran


@pytest.mark.asyncio
async def test_a_service_that_dies_during_the_demonstration_fails_the_trial_naming_it_and_the_step():
    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        stack = Stack(sb)
        tokens = {name: sb.declare_alive(name) for name in ("twin", "camera", "tracking", "cognition", "planner")}
        events = tb.subscribe(tb.keys.trial_events, TrialEvent)
        hold = asyncio.Event()

        async def cognition_dies():
            tokens["cognition"].close()  # what a SIGKILL does to its liveliness token
            await hold.wait()  # the twin would go on playing: the trial must not wait for it

        stack.during_demo = cognition_dies
        with pytest.raises(ServiceFault, match="playing the demonstration: cognition died") as info:
            await asyncio.wait_for(Trial(tb, timeouts=FAST).run("copy-means", default(), weights="naive"), 10.0)
        assert (info.value.service, info.value.step) == ("cognition", "playing the demonstration")
        phases = []
        while "error" not in phases:
            phases.append((await asyncio.wait_for(events.__anext__(), 2.0)).phase)
        assert "result" not in phases  # no report of a trial that did not run


@pytest.mark.asyncio
async def test_a_decision_from_another_cognition_incarnation_is_reported_as_a_restart():
    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        stack = Stack(sb)
        stack.incarnation = "two"  # cognition restarted after it acknowledged the trial (as "one")
        with pytest.raises(ServiceFault, match="cognition restarted .*one, now two"):
            await Trial(tb, timeouts=FAST).run("copy-means", default(), weights="naive")


@pytest.mark.asyncio
async def test_a_preempted_execution_fails_the_trial_instead_of_reporting_its_partial_outcome():
    from services.protocol.trial import TrialError

    net = FakeNetwork()
    async with open_fake_bus(net, service="stack") as sb, open_fake_bus(net, service="trial") as tb:
        stack = Stack(sb)
        stack.preempt = "reset"
        with pytest.raises(TrialError, match="executing on the twin: the execution was preempted by a reset"):
            await Trial(tb, timeouts=FAST).run("infer-goal", default(), weights="links")
