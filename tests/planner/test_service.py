"""The planner service on the in-memory fake bus: plan replies, R(t) for cognition, telemetry."""

import asyncio

import numpy as np
import pytest

from bus.errors import RemoteError
from bus.fake import FakeNetwork, open_fake_bus
from bus.messages import PlanReply, PlanRequest, PlanTelemetry, Reinforcement
from planner.robot import HOME
from services.nodes.planner import PlannerConfig, PlannerService, serve, workspace_from_scene
from tests.scenes import scene_message_of
from planner.workspace import PERCEPTION_MARGINS
from twin import layout
from twin.scenario import default

SCENE = scene_message_of(default())  # what a perfect tracker publishes


@pytest.fixture(scope="module")
def service(net, tmp_path_factory):
    return PlannerService(PlannerConfig(cache_dir=str(tmp_path_factory.mktemp("cache"))), net=net)


async def _exchange(service, req: PlanRequest):
    network = FakeNetwork()
    async with open_fake_bus(network, service="planner") as pbus, open_fake_bus(network, service="trial") as cbus:
        r_in = cbus.subscribe(cbus.keys.planner_reinforcement, Reinforcement)
        t_in = cbus.subscribe(cbus.keys.planner_telemetry, PlanTelemetry)
        task = asyncio.create_task(serve(pbus, service))
        try:
            await asyncio.sleep(0)
            reply = await cbus.request(cbus.keys.planner_plan, req, PlanReply, timeout=120)
            tele = await t_in.recv(timeout=5)
            rs = []
            while True:
                try:
                    rs.append(await r_in.recv(timeout=0.2))
                except Exception:
                    break
            return reply, rs, tele
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)


@pytest.mark.asyncio
async def test_a_successful_plan_replies_with_a_trajectory_and_reinforces_over_the_window(service):
    req = PlanRequest(t=3.0, start=HOME, scene=SCENE, goal="high", grip="PG", transport="AT")
    reply, rs, tele = await _exchange(service, req)
    assert reply.ok and reply.reason == "ok"
    traj = reply.trajectory
    assert traj.grip == "PG" and traj.interpolation == "min-jerk" and traj.q.shape[1] == 6
    assert 0 < traj.t_close < traj.t_open < traj.times[-1]
    assert [(r.t, r.r) for r in rs] == [(3.0, 1.0), (3.5, 0.0)]
    assert tele.ok and tele.network_size >= 3000 and tele.wavefront_reach > 0 and tele.path.shape[1] == 6
    assert reply.telemetry["plan_ms"] > 0


@pytest.mark.asyncio
async def test_a_failed_plan_is_a_reason_and_r_zero(service):
    req = PlanRequest(t=1.0, start=HOME, scene=SCENE, goal="low", grip="PG", transport="BT")
    reply, rs, tele = await _exchange(service, req)
    assert not reply.ok and reply.trajectory is None
    assert "no collision-free place posture for PG at target low" in reply.reason
    assert [(r.t, r.r) for r in rs] == [(1.0, 0.0)] and "PG at target low" in rs[0].note
    assert not tele.ok and tele.path.shape == (0, 6)


@pytest.mark.asyncio
async def test_no_reinforcement_when_not_asked(service):
    req = PlanRequest(t=1.0, start=HOME, scene=SCENE, goal="low", grip="PG", transport="BT", reinforce=False)
    _, rs, _ = await _exchange(service, req)
    assert rs == []


@pytest.mark.asyncio
async def test_a_malformed_request_is_an_error_reply_naming_it(service):
    req = PlanRequest(t=0.0, start=np.array([0, 2.0, 0, 0, 0, 0]), scene=SCENE, goal="high", grip="PG",
                      transport="AT")
    with pytest.raises(RemoteError, match="A2"):
        await _exchange(service, req)
    unseen = scene_message_of(default(), object_position=None)
    req = PlanRequest(t=0.0, start=HOME, scene=unseen, goal="high", grip="PG", transport="AT")
    with pytest.raises(RemoteError, match="object_position"):
        await _exchange(service, req)


@pytest.mark.asyncio
async def test_a_goal_whose_target_was_not_perceived_is_a_failed_plan(service):
    scene = scene_message_of(default())
    hidden = scene_message_of(default(), targets={"low": scene.targets["low"]},
                              target_sizes={"low": scene.target_sizes["low"]})
    req = PlanRequest(t=2.0, start=HOME, scene=hidden, goal="high", grip="PG", transport="AT")
    reply, rs, _ = await _exchange(service, req)
    assert not reply.ok and "target high was not perceived" in reply.reason
    assert [(r.t, r.r) for r in rs] == [(2.0, 0.0)]


def test_the_workspace_is_the_perceived_scene_grown_by_the_margin():
    ws = workspace_from_scene(SCENE)
    truth = layout.workspace_of(default())
    assert ws.object_position == truth.object_position and ws.object_size == truth.object_size
    assert ws.bridge == truth.bridge and ws.targets == truth.targets
    assert ws.margins == PERCEPTION_MARGINS  # perception error: the planner keeps its distance


@pytest.mark.parametrize("field, value, match", [
    ("deck", [], "scene.deck"),
    ("pillars", {"left": [0.5, 0.18, 0.62, 0.22]}, "pillars.right"),
    ("object_size", None, "object_size"),
    ("target_sizes", {}, "target_sizes.high"),
], ids=["no deck", "one pillar", "no object size", "no target sizes"])
def test_a_scene_missing_what_the_planner_needs_is_refused_naming_the_field(field, value, match):
    from planner.errors import PlannerInputError

    with pytest.raises(PlannerInputError, match=match):
        workspace_from_scene(scene_message_of(default(), **{field: value}))
