"""The trial path plans on what tracking perceived, never on the scenario (issue 11).

The trial runs on the in-memory bus with the real PlannerService; the twin, tracking and cognition are
stand-ins. Tracking reports a world that differs from the staged scenario (everything 3 cm further
along x and the object 4 cm to the side): the plan must grasp where tracking saw the object and place
where it saw the target, and the planner's request must hold no scenario at all.
"""

import asyncio
import dataclasses

import numpy as np
import pytest

from bus.fake import FakeNetwork, open_fake_bus
from bus.messages import (Ack, Decision, DemoDone, Outcome, PlanRequest, PlayDemo, Reset, Scene, SceneQuery, Stage,
                          Trajectory, TrialStart, TrialStarted)
from planner.kinematics import fk
from services.nodes.planner import PlannerConfig, PlannerService
from services.nodes.planner import serve as serve_planner
from services.protocol.trial import Timeouts, Trial
from tests.scenes import scene_message_of
from twin.scenario import default

FAST = Timeouts(quiet=0.1, settle_max=2.0)


def _seen_world():
    """The world tracking reports: not the staged scenario."""
    s = default()
    moved = dataclasses.replace(
        s, object=dataclasses.replace(s.object, position=(s.object.position[0] + 0.03, s.object.position[1] + 0.04)),
        bridge=dataclasses.replace(s.bridge, position=(s.bridge.position[0] + 0.03, s.bridge.position[1])),
        targets={g: dataclasses.replace(t, position=(t.position[0] + 0.03, t.position[1])) for g, t in s.targets.items()})
    return moved


class StandIns:
    def __init__(self, bus, scene: Scene):
        self.bus, self.scene, self.requests, self.executed = bus, scene, [], []
        k = bus.keys
        for key, typ in ((k.twin_stage, Stage), (k.twin_reset, Reset), (k.tracking_trial, TrialStart)):
            bus.serve(key, typ, self.ack)
        bus.serve(k.cognition_trial, TrialStart, self.cognition)
        bus.serve(k.twin_demo, PlayDemo, self.demo)
        bus.serve(k.twin_execute, Trajectory, self.execute)
        bus.serve(k.tracking_scene_query, SceneQuery, self.query)

    async def ack(self, req):
        return Ack()

    async def cognition(self, req: TrialStart):
        return TrialStarted(trial=req.trial, links="naive", incarnation="one")

    async def query(self, req):
        return self.scene

    async def demo(self, req):
        k = self.bus.keys
        await self.bus.publish(k.tracking_scene, self.scene)
        await self.bus.publish(k.cognition_decision, Decision(
            t=1.4, goal="low", grip="FG", transport="BT", chain="FG-BT", t_goal=1.4, t_grip=1.2, t_transport=1.3,
            t_chain=1.25, complete=True, incarnation="one"))
        return DemoDone(t=2.0, duration=1.5, placed_at="low", frames=20)

    async def execute(self, req: Trajectory):
        self.executed.append(req)
        return Outcome(t=9.0, placed_at="low", object_position=np.zeros(3), upright=True, collisions=0,
                       contacts=[], duration=5.0, max_tracking_error=0.01)


@pytest.mark.asyncio
async def test_the_planner_plans_on_the_perceived_scene_and_gets_no_scenario(model, net):
    seen = scene_message_of(_seen_world())
    service = PlannerService(PlannerConfig(), net=net)
    got: list[PlanRequest] = []
    original = service.plan

    def spy(req):
        got.append(req)
        return original(req)

    service.plan = spy
    network = FakeNetwork()
    async with open_fake_bus(network, service="stack") as sb, open_fake_bus(network, service="planner") as pb, \
            open_fake_bus(network, service="trial") as tb:
        stand = StandIns(sb, seen)
        planner = asyncio.create_task(serve_planner(pb, service))
        try:
            await asyncio.sleep(0)
            staged = default().with_demonstration(grip="FG", transport="BT", goal="low", occlusion="after-grasp")
            rec = await Trial(tb, timeouts=FAST).run("infer-goal", staged, weights="links")
        finally:
            planner.cancel()
            await asyncio.gather(planner, return_exceptions=True)
    assert rec.plan is not None and rec.plan.ok, rec.plan
    (req,) = got
    assert "scenario" not in {f.name for f in dataclasses.fields(PlanRequest)}
    assert req.scene == seen  # exactly what tracking published, nothing of the staged scenario
    # the executed trajectory grasps where tracking saw the object and places on the target it saw
    traj = stand.executed[0]
    closed = traj.q[np.searchsorted(traj.times, traj.t_close)]
    opened = traj.q[np.searchsorted(traj.times, traj.t_open)]
    held = model.grasp["FG"]  # T_F<-G: G's origin is the held object's centre
    grasp = (fk(model, closed[None])[0, -1] @ held)[:3, 3]
    place = (fk(model, opened[None])[0, -1] @ held)[:3, 3]
    assert np.linalg.norm(grasp[:2] - np.array(seen.object_position[:2])) < 0.01
    assert np.linalg.norm(grasp[:2] - np.array(default().object.position)) > 0.04
    low = np.array(seen.targets["low"][:2])
    assert np.linalg.norm(place[:2] - low) < 0.03  # on the seen target (its centre or a point near it)


class Blind(StandIns):
    """Tracking that never estimated a scene (the markers were not seen): nothing published, the
    query answered with an error, as services/nodes/tracking.py does."""

    async def query(self, req):
        raise RuntimeError("no scene estimated yet (no stereo pair with the markers in view)")

    async def demo(self, req):
        await self.bus.publish(self.bus.keys.cognition_decision, Decision(
            t=1.4, goal="low", grip="FG", transport="BT", chain="FG-BT", t_goal=1.4, t_grip=1.2, t_transport=1.3,
            t_chain=1.25, complete=True, incarnation="one"))
        return DemoDone(t=2.0, duration=1.5, placed_at="low", frames=20)


@pytest.mark.asyncio
async def test_without_a_perceived_scene_the_robot_does_not_plan_and_says_why():
    asked = []
    network = FakeNetwork()
    async with open_fake_bus(network, service="stack") as sb, open_fake_bus(network, service="trial") as tb:
        Blind(sb, scene_message_of(default()))
        sb.serve(sb.keys.planner_plan, PlanRequest, lambda req: asked.append(req))
        rec = await Trial(tb, timeouts=FAST).run("infer-goal", default(), weights="links")
    assert asked == [] and rec.plan is not None and not rec.plan.ok
    assert rec.plan.reason.startswith("perception:") and "no scene estimated" in rec.plan.reason
    assert rec.outcome is None and not rec.success


class Demonstrating(StandIns):
    """Stand-ins whose tracking also reports the demonstrator's hand path in the seen world (a PG + AT to
    the high target, full view), as services/nodes/tracking.py publishes Evidence."""

    def __init__(self, bus, scene: Scene, evidence):
        super().__init__(bus, scene)
        self.evidence = evidence

    async def demo(self, req):
        k = self.bus.keys
        await self.bus.publish(k.tracking_scene, self.scene)
        for ev in self.evidence:
            await self.bus.publish(k.tracking_evidence, ev)
        await self.bus.publish(k.cognition_decision, Decision(
            t=1.4, goal="high", grip="PG", transport="AT", chain="PG-AT", t_goal=1.4, t_grip=1.2, t_transport=1.3,
            t_chain=1.25, complete=True, incarnation="one"))
        return DemoDone(t=2.0, duration=1.5, placed_at="high", frames=len(self.evidence))

    async def execute(self, req: Trajectory):
        self.executed.append(req)
        return Outcome(t=9.0, placed_at="high", object_position=np.zeros(3), upright=True, collisions=0,
                       contacts=[], duration=5.0, max_tracking_error=0.01)


@pytest.mark.asyncio
async def test_no_scenario_truth_reaches_the_planner_or_the_via_point_imitator(model, net, monkeypatch):
    """The trial and its via-point copy run with every way to the scenario's truth trapped
    (tests/truth_guard.py): the goal-directed robot plans and the imitator checks its own body on what
    tracking reported, with the object's measured size, which differ from the staged scenario's."""
    from planner import follow
    from planner.collision import scene_from
    from services.nodes.planner import workspace_from_scene
    from services.protocol import viapoint
    from tests.e2e.test_viapoint import track
    from tests.truth_guard import Judged, TruthRead, no_truth

    world = _seen_world()
    world = dataclasses.replace(world, object=dataclasses.replace(world.object, size=(0.046, 0.054, 0.077)))
    shown = world.with_demonstration(grip="PG", transport="AT", goal="high")
    seen, evidence = scene_message_of(world), track(shown)  # built before the tripwire: the stand-ins' truth
    staged = default().with_demonstration(grip="PG", transport="AT", goal="high")
    followed = []
    real_follow = follow.follow_act

    def spy(model_, grip, size, *args):
        followed.append((size, args[-1]))
        return real_follow(model_, grip, size, *args)

    monkeypatch.setattr(follow, "follow_act", spy)
    trapped = no_truth(monkeypatch)
    assert "twin.scenario.default" in trapped and "twin.layout.workspace_of" in trapped
    from twin import layout as twin_layout
    from twin import scenario as twin_scenario

    with pytest.raises(TruthRead):  # the tripwire is armed
        twin_scenario.default()
    with pytest.raises(TruthRead):
        twin_layout.workspace_of(staged)
    service = PlannerService(PlannerConfig(), net=net)
    network = FakeNetwork()
    async with open_fake_bus(network, service="stack") as sb, open_fake_bus(network, service="planner") as pb, \
            open_fake_bus(network, service="trial") as tb:
        stand = Demonstrating(sb, seen, evidence)
        planner = asyncio.create_task(serve_planner(pb, service))
        try:
            await asyncio.sleep(0)
            trial = Trial(tb, timeouts=FAST)
            rec = await trial.run("copy-means", staged, weights="links")
            rec.scenario = Judged(staged)  # from here on the judge's goal only
            vp = await viapoint.imitate(trial, rec)
        finally:
            planner.cancel()
            await asyncio.gather(planner, return_exceptions=True)
    assert rec.plan is not None and rec.plan.ok, rec.plan
    assert vp.path.complete and not vp.unseen and not vp.ik, vp.why()
    assert vp.outcome is not None and len(stand.executed) == 2  # the robot's act, then the copy's
    (size, body_scene), = followed
    assert tuple(size) == tuple(seen.object_size) != tuple(staged.object.size)
    assert body_scene.key() == scene_from(workspace_from_scene(seen), object_at=None).key()
    # the copy grasps where tracking saw the object, not where the staged scenario has it
    traj = stand.executed[1]
    held = model.grasp["PG"]
    grasp = (fk(model, traj.q[np.searchsorted(traj.times, traj.t_close)][None])[0, -1] @ held)[:3, 3]
    assert np.linalg.norm(grasp[:2] - np.array(seen.object_position[:2])) < 0.015
    assert np.linalg.norm(grasp[:2] - np.array(staged.object.position)) > 0.04


@pytest.mark.asyncio
async def test_the_imitator_without_a_measured_object_does_not_copy_and_says_why(monkeypatch):
    from services.protocol import viapoint
    from tests.e2e.test_viapoint import track
    from tests.truth_guard import Judged

    shown = default().with_demonstration(grip="PG", transport="AT", goal="high")
    seen, evidence = scene_message_of(shown, object_size=None), track(shown)
    network = FakeNetwork()
    async with open_fake_bus(network, service="stack") as sb, open_fake_bus(network, service="trial") as tb:
        stand = Demonstrating(sb, seen, evidence)
        asked = []
        sb.serve(sb.keys.planner_plan, PlanRequest, lambda req: asked.append(req))
        trial = Trial(tb, timeouts=FAST)
        rec = await trial.run("copy-means", shown, weights="links")
        rec.scenario = Judged(shown)
        vp = await viapoint.imitate(trial, rec)
    assert asked == [] and not rec.plan.ok and rec.plan.reason.startswith("perception:")  # not planned on a guess
    assert "object_size" in rec.plan.reason
    assert vp.outcome is None and stand.executed == []
    assert vp.failure_class() == "perception" and "object_size" in vp.why()
