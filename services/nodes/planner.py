"""The planner service: covert planning on request (planner/plan), R(t) for cognition, plan telemetry.

`PlannerService` is the logic (no bus): `plan(PlanRequest) -> Answer` runs planner.act.plan_act on the
request's perceived scene (tracking's Scene, turned into planner.workspace.Workspace by
`workspace_from_scene`; the planner never reads a scenario) and returns the PlanReply (the twin-ready
Trajectory or a reason a person can read),
the reinforcement to publish and the telemetry. R(t) (Reinforcement on planner/reinforcement, sim time):
when a reinforced plan reaches the goal posture, r = 1 at the request's t and r = 0 at t + the learning
window (cognition.trials.TrialTiming.learning, 0.5 s), so cognition learns over that window; a failed
plan publishes r = 0 at t with the reason as its note. A malformed request (unknown goal, a start posture
outside the joint limits, a scene without the object or the bridge) fails the request: the bus answers
ErrorReply naming the field. A goal whose target was not perceived is a failed plan (R = 0), not an error.
An act of a sequence (issue 16: PlanRequest.object names the object among Scene.objects, .placed the
objects earlier acts put down) is planned on `act_workspace_from_scene`: the other objects are obstacles,
and the request's start is where the last act ended (planner/chain.py).

The posture network is built once and cached (MF_PLANNER_CACHE, default var/planner); MF_PLANNER_NODES
(default 3000) sets its size. Planning runs in a worker thread so the bus stays responsive.

Acts already planned are remembered (PlanMemo, the last MF_PLANNER_MEMO requests, default 32; 0 turns
it off): plan_act is a pure function of the workspace, the start posture, grip, transport and goal (and
of the network, fixed for the service's life), so a request that repeats all of them exactly gets the
same PlanResult without planning again. The paper's protocol asks for the same act on the same perceived
scene again and again (PG + AT to high in train, copy-means and goal-override), and a campaign plays that
protocol in every world. The reply says so: telemetry `memo` true, `plan_ms` this request's own time,
`planned_ms` what planning it took when it was computed.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import sys
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from bus.messages import PlanReply, PlanRequest, PlanTelemetry, Reinforcement, Scene, Trajectory
from cognition.trials import TrialTiming
from planner import network, robot
from planner.act import PlanResult, plan_act
from planner.errors import PlannerInputError
from planner.workspace import Bridge, Target, Workspace

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlannerConfig:
    cache_dir: str = "var/planner"
    nodes: int = 3000
    learning_window: float = TrialTiming.learning  # s of sim time R stays 1 after a successful plan
    memo: int = 32  # acts remembered (PlanMemo); 0: plan every request anew

    @staticmethod
    def from_env(env: Mapping[str, str] | None = None) -> "PlannerConfig":
        env = os.environ if env is None else env
        numbers = {}
        for key, default in (("MF_PLANNER_NODES", "3000"), ("MF_PLANNER_MEMO", "32")):
            try:
                numbers[key] = int(env.get(key, default))
            except ValueError:
                raise ValueError(f"{key}: expected an integer, got {env.get(key)!r}") from None
        if numbers["MF_PLANNER_MEMO"] < 0:
            raise ValueError(f"MF_PLANNER_MEMO: expected 0 or more, got {numbers['MF_PLANNER_MEMO']}")
        return PlannerConfig(env.get("MF_PLANNER_CACHE", PlannerConfig.cache_dir), numbers["MF_PLANNER_NODES"],
                             memo=numbers["MF_PLANNER_MEMO"])


class PlanMemo:
    """The last `size` PlanResults by their exact inputs (least recently used goes first).

    The key is the inputs' exact values: the Workspace's repr (frozen dataclasses of floats, whose repr
    round-trips), the start posture's bytes, grip, transport and goal; a scene that differs in any bit
    is planned anew. Hits and misses are counted."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[tuple, PlanResult] = OrderedDict()
        self.hits = self.misses = 0

    @staticmethod
    def key(ws: Workspace, start: np.ndarray, grip: str, transport: str, goal: str) -> tuple:
        return repr(ws), np.asarray(start, float).tobytes(), grip, transport, goal

    def get(self, key: tuple) -> PlanResult | None:
        found = self._items.get(key)
        if found is None:
            self.misses += 1
            return None
        self._items.move_to_end(key)
        self.hits += 1
        return found

    def put(self, key: tuple, result: PlanResult) -> None:
        if self.size <= 0:
            return
        self._items[key] = result
        self._items.move_to_end(key)
        while len(self._items) > self.size:
            self._items.popitem(last=False)


@dataclass
class Answer:
    reply: PlanReply
    reinforcement: list[Reinforcement] = field(default_factory=list)
    telemetry: PlanTelemetry | None = None


def _need(value, n: int, what: str) -> tuple[float, ...]:
    if value is None or len(value) != n:
        raise PlannerInputError(f"scene.{what}: expected {n} numbers (m), got {value!r}")
    return tuple(float(v) for v in value)


def workspace_from_scene(scene: Scene) -> Workspace:
    """The planner's Workspace from tracking's Scene (PlannerInputError naming a missing or bad field).

    Sizes the Scene leaves out fall back to nothing: without the object's position and size, the deck
    and both pillars there is nothing to plan on, and the request fails naming the field."""
    obj = _need(scene.object_position, 3, "object_position (the object was not seen)")
    size = _need(scene.object_size, 3, "object_size")
    deck = _need(scene.deck, 2, "deck")
    pillars = {side: _need(scene.pillars.get(side), 4, f"pillars.{side}") for side in ("left", "right")}
    targets = {}
    for name, t in scene.targets.items():
        x, y, h = _need(t, 3, f"targets.{name}")
        targets[name] = Target((x, y), h, _need(scene.target_sizes.get(name), 2, f"target_sizes.{name}"))
    return Workspace(object_position=obj[:2], object_size=size,
                     bridge=Bridge(deck, pillars, float(scene.bar_height), float(scene.bar_top), bool(scene.bar)),
                     targets=targets)


def act_workspace_from_scene(scene: Scene, moving: str, placed: dict[str, str]) -> Workspace:
    """The Workspace of one act of a sequence (issue 16): object `moving` (a colour of scene.objects)
    from where it was seen, every other object seen as an obstacle where it stands or, when an earlier
    act put it down (`placed`), on its target (planner.chain.act_workspace)."""
    from planner.chain import act_workspace

    return act_workspace(*chain_inputs(scene, moving), dict(placed), moving)


def chain_inputs(scene: Scene, moving: str) -> tuple[Workspace, dict]:
    """(base workspace, colour -> (start x, y), size) of the act moving `moving` (planner.chain)."""
    if moving not in scene.objects:
        seen = ", ".join(sorted(scene.objects)) or "none"
        raise PlannerInputError(f"scene.objects: the {moving} object was not seen (objects seen: {seen})")
    objects = {}
    for color, centre in scene.objects.items():
        c = _need(centre, 3, f"objects.{color}")
        objects[color] = (c[:2], _need(scene.object_sizes.get(color), 3, f"object_sizes.{color}"))
    base = workspace_from_scene(replace(scene, object_position=list(scene.objects[moving]),
                                        object_size=list(objects[moving][1])))
    return base, objects


def trajectory_message(result: PlanResult, t: float) -> Trajectory:
    traj = result.trajectory
    return Trajectory(t=t, times=traj.times, q=traj.q, grip=traj.grip, t_close=traj.close_at,
                      t_open=traj.open_at, close_s=traj.close_s, open_s=traj.open_s, interpolation="min-jerk")


class PlannerService:
    def __init__(self, config: PlannerConfig = PlannerConfig(), net: network.PostureNetwork | None = None):
        self.config = config
        self.model = robot.load_or_default()
        self.net = net or network.load_or_build(self.model, network.NetworkParams(nodes=config.nodes),
                                                config.cache_dir)
        self.net.frames(self.model)  # the per-network work of the first query, done at start-up
        self.net.neighbours()
        self.plans = 0
        self.memo = PlanMemo(config.memo)

    def plan(self, req: PlanRequest) -> Answer:
        t0 = time.perf_counter()
        ws = (workspace_from_scene(req.scene) if req.object is None
              else act_workspace_from_scene(req.scene, req.object, req.placed))
        memo = False
        if req.goal not in ws.targets and req.goal in ("high", "low"):
            result = PlanResult(False, f"target {req.goal} was not perceived (its marker was not seen)",
                                telemetry={"plan_ms": 0.0})
        else:
            key = PlanMemo.key(ws, req.start, req.grip, req.transport, req.goal)
            result = self.memo.get(key)
            memo = result is not None
            if result is None:  # bad input raises PlannerInputError here (never remembered)
                if req.object is None:
                    result = plan_act(self.model, self.net, ws, np.asarray(req.start, float), req.grip,
                                      req.transport, req.goal)
                else:  # an act of a sequence: the depart from the last act's end first (planner.chain)
                    from planner.chain import ChainAct, plan_resumed

                    result = plan_resumed(self.model, self.net, *chain_inputs(req.scene, req.object),
                                          dict(req.placed), ChainAct(req.object, req.grip, req.transport,
                                                                     req.goal), np.asarray(req.start, float))
                self.memo.put(key, result)
        self.plans += 1
        tele = {k: v for k, v in result.telemetry.items() if isinstance(v, (int, float, str, bool))}
        tele.update(memo=memo, planned_ms=float(tele.get("plan_ms", 0.0)),
                    plan_ms=1e3 * (time.perf_counter() - t0) if memo else float(tele.get("plan_ms", 0.0)))
        reply = PlanReply(t=req.t, ok=result.ok, reason=result.reason,
                          trajectory=trajectory_message(result, req.t) if result.ok else None, telemetry=tele)
        r: list[Reinforcement] = []
        if req.reinforce:
            if result.ok:
                r = [Reinforcement(t=req.t, r=1.0, goal=req.goal, note="plan reaches the goal posture"),
                     Reinforcement(t=req.t + self.config.learning_window, r=0.0, goal=req.goal, note="window over")]
            else:
                r = [Reinforcement(t=req.t, r=0.0, goal=req.goal, note=result.reason)]
        path = result.phases["transport"].path if result.ok else np.zeros((0, 6))
        telemetry = PlanTelemetry(t=req.t, grip=req.grip, transport=req.transport, goal=req.goal, ok=result.ok,
                                  reason=result.reason, network_size=int(result.telemetry.get("network_size", 0)),
                                  wavefront_reach=int(result.telemetry.get("wavefront_reach", 0)),
                                  plan_ms=float(tele["plan_ms"]), path=np.asarray(path, float))
        return Answer(reply, r, telemetry)


async def serve(bus, service: PlannerService, recording=None) -> None:
    """Answer planner/plan until cancelled; publish R(t) and telemetry after each plan (and log them to
    Rerun through services/telemetry/recording.py when `recording` is a services.telemetry.sink.Telemetry)."""
    keys = bus.keys
    lock = asyncio.Lock()  # one plan at a time: the network and the CPU are shared
    if recording is not None:
        from services.telemetry import recording as rec

        rec.log_plan(recording, 0.0, nodes_xyz=rec.hand_path(service.net.nodes), static=True)

    async def handle(req: PlanRequest) -> PlanReply:
        async with lock:
            work = asyncio.ensure_future(asyncio.to_thread(service.plan, req))
            try:
                answer = await asyncio.shield(work)
            except asyncio.CancelledError:  # the caller gave up (bus.server): a thread cannot be stopped,
                with contextlib.suppress(Exception):  # so the lock is held until it has finished
                    await work
                raise
        for msg in answer.reinforcement:
            await bus.publish(keys.planner_reinforcement, msg)
        if answer.telemetry is not None:
            await bus.publish(keys.planner_telemetry, answer.telemetry)
        if recording is not None:
            for msg in answer.reinforcement:
                rec.log_reinforcement(recording, msg)
            if answer.telemetry is not None:
                rec.log_plan_telemetry(recording, answer.telemetry)
        log.info("plan %s+%s -> %s: %s (%.0f ms)", req.grip, req.transport, req.goal, answer.reply.reason,
                 answer.reply.telemetry.get("plan_ms", float("nan")))
        return answer.reply

    server = bus.serve(keys.planner_plan, PlanRequest, handle)
    try:
        await asyncio.Event().wait()
    finally:
        server.close()


async def main() -> None:
    from bus.session import open_bus

    from services.telemetry.sink import Telemetry

    service = PlannerService(PlannerConfig.from_env())
    log.info("posture network: %d nodes", service.net.size)
    with Telemetry.from_env("planner") as telemetry:
        async with open_bus(service="planner") as bus:
            await serve(bus, service, telemetry)


if __name__ == "__main__":
    from bus.process import run

    sys.exit(run(main))
