"""The trial service: the protocol of one trial over the bus (ARCHITECTURE.md section 2).

    1. stage the scenario on the twin, reset; tell tracking and cognition trial N begins (TrialStart:
       cognition starts naive, from the links `train` persisted, or keeps what it holds);
    2. play the demonstration (twin/demo): frames flow twin -> camera -> tracking -> evidence -> cognition;
    3. wait for cognition's decision (goal, grip, transport) once the evidence has been taken in;
    4. covert planning (planner/plan) with the decision; the planner publishes R(t), which gates learning
       in cognition (and cognition saves the links after the learning event when the trial persists them);
    5. reset the twin (object at its start, robot at HOME), execute the trajectory, collect the Outcome;
       publish each step on trial/events.
Nothing here decides anything: the decision is cognition's, feasibility the planner's geometry, the outcome
the twin's physics. `Trial` (this module) runs one trial; services/protocol/experiments.py names the experiments and
runs them; `main()` serves trial/run (RunExperiment -> ExperimentReport) for remote callers.

Errors (TrialError > NoLinks, StackNotReady): a step that cannot run names the step and the service.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass, field

from bus.errors import BusError, RemoteError
from bus.inbox import Queue
from bus.messages import (Ack, Decision, DemoDone, Evidence, Frame, Outcome, PlayDemo, Progress, Reinforcement,
                          Reset, Scene, Stage, TrialEvent, TrialStart)
from services.protocol import plan_client
from twin.scenario import Scenario, dumps

log = logging.getLogger(__name__)
SERVICES = ("twin", "camera", "tracking", "cognition", "planner")


class TrialError(RuntimeError):
    """A trial step could not run (the message names the step and what was wrong)."""


class NoLinks(TrialError):
    """Cognition has no links persisted by `train` for this cell."""


class StackNotReady(TrialError):
    """A service the protocol needs is not alive on the bus."""


@dataclass(frozen=True)
class Timeouts:
    """Wall seconds per step. The numbers cover a loaded 2-core machine: staging builds a SAPIEN scene
    (~1-3 s), a demonstration is ~6 s of sim time at 10 fps rendered at ~30 fps (well under 60 s),
    an execution ~15 s of sim time at RTF >= 2; `quiet` is how long cognition's output must be still
    after the demonstration before its decision is read (it integrates evidence in ~1 ms per frame)."""

    stage: float = 60.0
    demo: float = 180.0
    plan: float = 60.0
    execute: float = 240.0
    quiet: float = 0.5
    settle_max: float = 10.0


@dataclass
class Observation:
    """What the trial saw on the bus while the demonstration played (each item with its wall arrival)."""

    evidence: list[tuple[float, Evidence]] = field(default_factory=list)
    decisions: list[tuple[float, Decision]] = field(default_factory=list)
    frames: dict[int, float] = field(default_factory=dict)  # stereo index -> first wall arrival
    reinforcement: list[tuple[float, Reinforcement]] = field(default_factory=list)
    act_start: float | None = None  # sim time of the first demonstration Progress
    scene: Scene | None = None  # tracking's scene of this trial
    last_change: float = field(default_factory=time.perf_counter)

    def observed(self) -> dict:
        """The last visible label of each verdict (None where vision never saw it)."""
        out = {"grip": None, "transport": None, "goal": None}
        for _, ev in self.evidence:
            for k in out:
                label, visible = getattr(ev, k), getattr(ev, f"{k}_visible")
                if visible and label is not None:
                    out[k] = label
        return out

    def decision(self) -> Decision | None:
        return self.decisions[-1][1] if self.decisions else None

    def observe_to_decision_ms(self) -> float | None:
        """Wall ms from the frame in which the grasp first became classifiable to the complete decision."""
        first = next(((w, ev) for w, ev in self.evidence if ev.grip_visible and ev.grip is not None), None)
        done = next((w for w, d in self.decisions if d.complete), None)
        if first is None or done is None:
            return None
        start = self.frames.get(first[1].index, first[0])
        return 1e3 * (done - start)


@dataclass
class TrialRecord:
    """One trial: what was observed, decided, planned and what the physics did."""

    trial: int
    experiment: str
    scenario: Scenario
    observation: Observation
    decision: Decision | None = None
    plan: plan_client.PlanOutcome | None = None
    outcome: Outcome | None = None
    demo: DemoDone | None = None
    walls: dict[str, float] = field(default_factory=dict)  # step -> wall seconds

    @property
    def success(self) -> bool:
        """The object rests on the demonstrated goal and the robot touched nothing on the way."""
        o = self.outcome
        return bool(o is not None and o.placed_at == self.scenario.demonstration.goal and o.collisions == 0)

    def t_decision(self) -> float | None:
        d = self.decision
        if d is None or not d.complete:
            return None
        times = [t for t in (d.t_goal, d.t_grip, d.t_transport) if t is not None]
        start = self.observation.act_start
        return round(max(times) - start, 3) if times and start is not None else None

    def report(self) -> dict:
        """The ARCHITECTURE.md section 6 JSON object."""
        d = self.decision if self.decision is not None and self.decision.complete else None
        o = self.outcome
        return {"experiment": self.experiment,
                "observed": self.observation.observed(),
                "decision": {"goal": d.goal if d else None, "grip": d.grip if d else None,
                             "transport": d.transport if d else None, "t_decision": self.t_decision()},
                "outcome": {"placed_at": o.placed_at if o else None, "collisions": o.collisions if o else 0,
                            "success": self.success},
                "wall_s": round(sum(self.walls.values()), 2)}


class Trial:
    """Runs trials on `bus` (real or fake); `telemetry` (services.telemetry.sink.Telemetry) logs the events."""

    def __init__(self, bus, telemetry=None, timeouts: Timeouts = Timeouts()):
        self.bus, self.keys, self.tele, self.timeouts = bus, bus.keys, telemetry, timeouts
        self.count = 0
        self.sim_t = 0.0

    async def ready(self, timeout: float = 30.0, services=SERVICES) -> None:
        """Wait until every service the protocol needs is alive; StackNotReady names the missing ones."""
        deadline = time.monotonic() + timeout
        missing = set(services)
        while time.monotonic() < deadline:
            missing = set(services) - await self.bus.alive(1.0)
            if not missing:
                return
            await asyncio.sleep(0.2)
        raise StackNotReady(f"not alive on the bus after {timeout:.0f} s: {', '.join(sorted(missing))} "
                            "(is the stack up? `mirrorfield up -d`)")

    async def event(self, rec: TrialRecord, phase: str, text: str, **data) -> None:
        await self.bus.publish(self.keys.trial_events, TrialEvent(
            t=self.sim_t, trial=rec.trial, experiment=rec.experiment, phase=phase, text=text, data=data))
        log.info("[%s #%d] %s: %s", rec.experiment, rec.trial, phase, text)
        if self.tele is not None:
            self.tele.event("trial/events", f"[{rec.experiment} #{rec.trial}] {phase}: {text}", t=self.sim_t)

    async def _request(self, step: str, key: str, msg, reply_type, timeout: float):
        try:
            return await self.bus.request(key, msg, reply_type, timeout=timeout)
        except RemoteError as exc:
            raise TrialError(f"{step}: {exc}") from exc
        except BusError as exc:
            raise TrialError(f"{step}: {exc}") from exc

    async def run(self, experiment: str, scenario: Scenario, weights: str = "keep", persist: bool = False,
                  execute: bool = True) -> TrialRecord:
        """One trial of `scenario`'s demonstration; cognition takes `weights` (naive | links | keep)."""
        self.count += 1
        rec = TrialRecord(self.count, experiment, scenario, Observation())
        k, to = self.keys, self.timeouts
        wall = time.perf_counter()
        await self._request("staging the scenario on the twin", k.twin_stage, Stage(scenario=dumps(scenario)),
                            Ack, to.stage)
        await self._request("resetting the twin", k.twin_reset, Reset(), Ack, to.stage)
        start = TrialStart(trial=rec.trial, experiment=experiment, weights=weights, persist=persist)
        await self._request("starting the trial on tracking", k.tracking_trial, start, Ack, 10.0)
        try:
            await self.bus.request(k.cognition_trial, start, Ack, timeout=10.0)
        except RemoteError as exc:
            if weights == "links":
                raise NoLinks(f"cognition has no links persisted by train: {exc}") from exc
            raise TrialError(f"starting the trial on cognition: {exc}") from exc
        except BusError as exc:
            raise TrialError(f"starting the trial on cognition: {exc}") from exc
        rec.walls["stage"] = time.perf_counter() - wall
        demo = scenario.demonstration
        await self.event(rec, "start", f"{demo.grip}+{demo.transport} to {demo.goal}, bar for the human "
                         f"{'on' if demo.bar else 'off'}, occlusion {demo.occlusion}; links {weights}")

        watch = asyncio.create_task(self._watch(rec.observation))
        await asyncio.sleep(0.05)  # subscriptions declared before the first frame
        try:
            await self._observe_and_act(rec, execute)
        finally:
            watch.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await watch
        return rec

    async def _observe_and_act(self, rec: TrialRecord, execute: bool) -> None:
        k, to = self.keys, self.timeouts
        wall = time.perf_counter()
        await self.event(rec, "demonstration", "playing")
        rec.demo = await self._request("playing the demonstration", k.twin_demo, PlayDemo(), DemoDone, to.demo)
        self.sim_t = rec.demo.t
        rec.decision = await self._settled(rec.observation)
        rec.walls["demonstration"] = time.perf_counter() - wall
        d = rec.decision
        label = "none" if d is None else f"{d.goal} {d.grip}+{d.transport}" + ("" if d.complete else " (incomplete)")
        await self.event(rec, "decision", label, observed=rec.observation.observed(),
                         observe_to_decision_ms=rec.observation.observe_to_decision_ms())
        if d is not None and d.complete:
            await self._plan_and_execute(rec, d, execute)
        await self.event(rec, "result", f"placed at {rec.outcome.placed_at if rec.outcome else None}",
                         **{k_: v for k_, v in rec.report().items() if k_ != "experiment"})

    async def _plan_and_execute(self, rec: TrialRecord, d: Decision, execute: bool) -> None:
        """Covert planning with the decision (the planner publishes R(t) for cognition), then execution."""
        wall = time.perf_counter()
        try:
            rec.plan = await plan_client.plan(self.bus, rec.scenario, self.start_posture(), d.goal, d.grip,
                                              d.transport, t=self.sim_t, timeout=self.timeouts.plan, reinforce=True)
        except plan_client.PlanUnavailable as exc:
            raise TrialError(str(exc)) from exc
        rec.walls["plan"] = time.perf_counter() - wall
        await self.event(rec, "planned", rec.plan.reason, ok=rec.plan.ok, plan_ms=rec.plan.plan_ms)
        if rec.plan.ok and execute:
            rec.outcome = await self.execute(rec, rec.plan)
        await asyncio.sleep(0.1)  # R(t) published with the plan has arrived
        for _, r in rec.observation.reinforcement:
            await self.event(rec, "planned", f"R = {r.r:g} at t = {r.t:.2f} s ({r.note or r.goal})")

    async def execute(self, rec: TrialRecord, plan: "plan_client.PlanOutcome", step: str = "execute") -> Outcome:
        wall = time.perf_counter()
        await self._request("resetting the twin", self.keys.twin_reset, Reset(), Ack, self.timeouts.stage)
        if self.tele is not None:
            from services.telemetry import recording

            recording.log_plan(self.tele, self.sim_t, path_xyz=recording.hand_path(plan.trajectory.q))
        outcome = await self._request("executing on the twin", self.keys.twin_execute, plan.trajectory, Outcome,
                                      self.timeouts.execute)
        self.sim_t = outcome.t
        rec.walls[step] = time.perf_counter() - wall
        await self.event(rec, "executed", f"placed at {outcome.placed_at}, {outcome.collisions} collisions",
                         contacts=list(outcome.contacts), duration=outcome.duration)
        return outcome

    @staticmethod
    def start_posture():
        """HOME: every execution starts from a twin reset, which puts the arm there (twin.sim.reset)."""
        from twin.robot import HOME

        return HOME.copy()

    async def _settled(self, obs: Observation) -> Decision | None:
        """Cognition's decision once nothing new has arrived for `quiet` s (at most `settle_max` s)."""
        to = self.timeouts
        deadline = time.perf_counter() + to.settle_max
        while time.perf_counter() < deadline:
            if time.perf_counter() - obs.last_change >= to.quiet:
                break
            await asyncio.sleep(0.05)
        return obs.decision()

    async def _watch(self, obs: Observation) -> None:
        k = self.keys

        async def pump(key, msg_type, on):
            async for msg in self.bus.subscribe(key, msg_type, Queue(100000)):
                on(time.perf_counter(), msg)

        def evidence(w, ev):
            obs.evidence.append((w, ev))
            obs.last_change = w

        def decision(w, d):
            obs.decisions.append((w, d))
            obs.last_change = w

        def frame(w, f):
            obs.frames.setdefault(f.index, w)

        def progress(w, p):
            if p.activity == "demonstration" and obs.act_start is None:
                obs.act_start = p.t

        def scene(w, s):
            obs.scene = s

        async with asyncio.TaskGroup() as tg:
            tg.create_task(pump(k.tracking_evidence, Evidence, evidence))
            tg.create_task(pump(k.cognition_decision, Decision, decision))
            tg.create_task(pump(k.twin_frames, Frame, frame))
            tg.create_task(pump(k.twin_progress, Progress, progress))
            tg.create_task(pump(k.tracking_scene, Scene, scene))
            tg.create_task(pump(k.planner_reinforcement, Reinforcement,
                                lambda w, r: obs.reinforcement.append((w, r))))
