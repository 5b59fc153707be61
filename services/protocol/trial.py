"""The trial service: the protocol of one trial over the bus (ARCHITECTURE.md section 2).

    1. stage the scenario on the twin, reset; tell tracking and cognition trial N begins (TrialStart:
       cognition starts naive, from the links `train` persisted, or keeps what it holds);
    2. play the demonstration (twin/demo): frames flow twin -> camera -> tracking -> evidence -> cognition;
    3. wait for cognition's decision (goal, grip, transport) once the evidence has been taken in;
    4. covert planning (planner/plan) with the decision; the planner publishes R(t), which gates learning
       in cognition (and cognition saves the links after the learning event when the trial persists them);
    5. reset the twin (object at its start, robot at HOME), execute the trajectory, collect the Outcome;
       publish each step on trial/events.
A demonstrated sequence of acts (issue 16) runs steps 2-5 per act: services/protocol/sequence.py.
Nothing here decides anything: the decision is cognition's, feasibility the planner's geometry, the outcome
the twin's physics. `Trial` (this module) runs one trial; services/protocol/experiments.py names the experiments and
runs them; `main()` serves trial/run (RunExperiment -> ExperimentReport) for remote callers.

Faults are named: while a trial runs, the liveliness of every service it needs (and of the router) is
watched; a service that dies or restarts during a step ends that step at once with ServiceFault naming
the service and the step (never a silent null report), and a Decision from another cognition incarnation
than the one that acknowledged the TrialStart is a restart too. Remote errors are told apart by their
kind (ErrorReply.kind, bus.errors.ErrorKind), not by where they happen: NoLinks and UnreadableLinks come
from cognition's kinds no-links and unreadable-links.

Errors (TrialError > NoLinks, UnreadableLinks, StackNotReady, ServiceFault): a step that cannot run names
the step and the service.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass, field

from bus.errors import BusError, ErrorKind, RemoteError
from bus.inbox import Queue
from bus.messages import (Ack, Decision, DemoDone, Evidence, Frame, Outcome, PlayDemo, Progress, Reinforcement,
                          Reset, Scene, Stage, TrialEvent, TrialStart, TrialStarted)
from services.protocol import plan_client
from twin.scenario import Scenario, dumps

log = logging.getLogger(__name__)
SERVICES = ("twin", "camera", "tracking", "cognition", "planner")


class TrialError(RuntimeError):
    """A trial step could not run (the message names the step and what was wrong)."""


class NoLinks(TrialError):
    """Cognition has no links persisted by `train` for this cell (remote kind ErrorKind.NO_LINKS)."""


class UnreadableLinks(TrialError):
    """Cognition's links file exists but cannot be read (ErrorKind.UNREADABLE_LINKS): never retrained over."""


class StackNotReady(TrialError):
    """A service the protocol needs is not alive on the bus."""


class ServiceFault(TrialError):
    """A service died or restarted while a step ran; `service` and `step` name them."""

    def __init__(self, service: str, step: str, what: str = "died") -> None:
        super().__init__(f"{step}: {service} {what} during this step")
        self.service, self.step = service, step


# Remote error kinds the trial acts on: ErrorReply.kind -> the TrialError raised for it.
KINDS: dict[ErrorKind, type[TrialError]] = {ErrorKind.NO_LINKS: NoLinks, ErrorKind.UNREADABLE_LINKS: UnreadableLinks}


# How long after a service's token goes the router's may follow in the same burst (a client session learns of
# a lost router by its link closing, and zenoh then drops every token at once: measured in ms, not seconds).
ROUTER_BURST_S = 1.0


class Monitor:
    """The liveliness of `services` during one trial: `fault` resolves to the first one that vanishes.

    A service is watched from the moment the liveliness watch reports it alive (the watch starts with the
    tokens alive now), so no one-off liveliness query (which a loaded machine can answer late or partly)
    decides what is watched; a service never seen alive (the router of a fake bus) is never blamed.
    A router that goes away takes every token with it: a loss while the router's own token is gone (or
    no liveliness answer comes at all) is blamed on the router, not on whichever token zenoh reported first.
    """

    def __init__(self, bus, services: set[str]) -> None:
        self.bus, self.services = bus, set(services)
        self.seen: set[str] = set()  # the watched services reported alive during this trial
        self.fault: asyncio.Future[tuple[str, str]] = asyncio.get_running_loop().create_future()
        self._watch = bus.watch_alive()
        self._task = asyncio.create_task(self._run())

    async def missing(self) -> str | None:
        """The watched service that is not alive now (the router first: without it none is), or None."""
        try:
            now = await self.bus.alive(0.5)
        except BusError:
            now = set()
        routers = self.bus.routers()
        if not now and routers:  # linked to a router that answered late (a loaded machine): ask again
            with contextlib.suppress(BusError):
                now = await self.bus.alive(2.0)
        if not now and "router" in self.seen and not routers:
            return "router"  # no answer at all, and no router linked (or none to count): no router to give one
        if not now and routers:
            return None  # a linked router that does not answer in time names no one
        gone = self.seen - now - ({"router"} if now else set())  # an answer came: a router gave it
        return None if not gone else "router" if "router" in gone else sorted(gone)[0]

    async def _run(self) -> None:
        async for service, alive in self._watch:
            if service not in self.services:
                continue
            if alive:
                self.seen.add(service)
            elif service in self.seen and not self.fault.done():
                blamed = service
                if "router" in self.seen and service != "router" and await self._router_lost():
                    blamed = "router"
                if not self.fault.done():
                    self.fault.set_result((blamed, "died"))

    async def _router_lost(self, within: float = ROUTER_BURST_S) -> bool:
        """Whether a service's loss is the router's: its own token goes in the same burst (a lost router takes
        every token with it), or this session has no link to a router left (Bus.routers). Only where the
        bus cannot count its routers does a liveliness query decide (no answer at all: the router's); a
        query that a loaded machine answered after 0.5 s once blamed the router for a killed tracking."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(within):
                async for service, alive in self._watch:  # the same watch: the burst's next events
                    if service == "router" and not alive:
                        return True
                    if alive and service in self.services:
                        self.seen.add(service)
        routers = self.bus.routers()
        if routers is not None:  # zenoh's link state: no answer to wait for, so load cannot fake a loss
            return routers == 0
        try:
            return not await self.bus.alive(0.5)
        except BusError:
            return True

    async def close(self) -> None:
        self._watch.close()
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task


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
    demo_end: float | None = None  # sim time the demonstration ended (DemoDone.t), once it has
    scene: Scene | None = None  # tracking's scene of this trial
    last_change: float = field(default_factory=time.perf_counter)
    changed: asyncio.Event = field(default_factory=asyncio.Event)  # set at every arrival (waits wake on it)

    def arrived(self) -> None:
        self.changed.set()

    async def until(self, predicate, timeout: float) -> bool:
        """Wait until `predicate()` holds (re-checked at each arrival), at most `timeout` s; whether it holds."""
        with contextlib.suppress(asyncio.TimeoutError):
            async with asyncio.timeout(timeout):
                while not predicate():
                    self.changed.clear()
                    await self.changed.wait()
        return bool(predicate())

    def observed(self) -> dict:
        """The last visible label of each verdict (None where vision never saw it)."""
        out = {"grip": None, "transport": None, "goal": None}
        for _, ev in self.evidence:
            for k in out:
                label, visible = getattr(ev, k), getattr(ev, f"{k}_visible")
                if visible and label is not None:
                    out[k] = label
        return out

    def held(self) -> list[tuple[float, Decision]]:
        """The decisions cognition held while the demonstration played. Cognition publishes a completing
        decision one frame early (services/nodes/cognition.CognitionService.lookahead): one timed after
        both the demonstration's end (`demo_end`) and the last evidence is the state a next frame would have
        found, and none came; it is not one the model held."""
        if self.demo_end is None:
            return list(self.decisions)
        last = max((ev.t for _, ev in self.evidence), default=-float("inf"))
        return [(w, d) for w, d in self.decisions if d.t <= max(self.demo_end, last) + 1e-6]

    def decision(self) -> Decision | None:
        held = self.held()
        return held[-1][1] if held else None

    def observe_to_decision_ms(self) -> float | None:
        """Wall ms from the frame in which the grasp first became classifiable to the complete decision."""
        first = next(((w, ev) for w, ev in self.evidence if ev.grip_visible and ev.grip is not None), None)
        done = next((w for w, d in self.held() if d.complete), None)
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
        self.monitor: Monitor | None = None  # the running trial's health watch
        self.incarnation: str | None = None  # the cognition that acknowledged the running trial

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

    async def guarded(self, step: str, aw):
        """Await `aw` as step `step`; ServiceFault as soon as the monitor sees a service die meanwhile."""
        monitor = self.monitor
        if monitor is None:
            return await aw
        task = asyncio.ensure_future(aw)
        try:
            await asyncio.wait({task, monitor.fault}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            if not task.done():
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await task
        if monitor.fault.done():  # a fault explains a failed request better than the request's own error
            if not task.cancelled():
                task.exception()  # retrieved: the request's own error (zenoh ends it when its server dies)
            service, what = monitor.fault.result()
            raise ServiceFault(service, step, what)
        if not task.cancelled() and isinstance(task.exception(), BusError) \
                and not isinstance(task.exception(), RemoteError):
            # The serving process died: zenoh ends the query at once, maybe before its token's loss reaches
            # the watch. Ask liveliness now (through the router, which has seen the connection close).
            missing = await monitor.missing()
            if missing:
                raise ServiceFault(missing, step, "died") from task.exception()
        return task.result()

    async def _request(self, step: str, key: str, msg, reply_type, timeout: float):
        try:
            return await self.guarded(step, self.bus.request(key, msg, reply_type, timeout=timeout))
        except RemoteError as exc:
            raise KINDS.get(exc.kind, TrialError)(f"{step}: {exc}") from exc
        except BusError as exc:
            raise TrialError(f"{step}: {exc}") from exc

    def check_incarnation(self, step: str, obs: Observation) -> None:
        """ServiceFault when a Decision of this trial came from another cognition than the one that started it."""
        for _, d in obs.decisions:
            if self.incarnation and d.incarnation and d.incarnation != self.incarnation:
                raise ServiceFault("cognition", step, f"restarted (incarnation {self.incarnation}, now {d.incarnation})")

    async def run(self, experiment: str, scenario: Scenario, weights: str = "keep", persist: bool = False,
                  execute: bool = True, overwrite: bool = False) -> TrialRecord:
        """One trial of `scenario`'s demonstration; cognition takes `weights` (naive | links | keep);
        `overwrite` lets a persisting trial replace an unreadable links file."""
        from services.protocol import sequence  # a sequence of acts (issue 16): its own steps 2-5

        self.count += 1
        many = len(scenario.sequence) > 1
        rec = (sequence.SequenceRecord if many else TrialRecord)(self.count, experiment, scenario, Observation())
        self.monitor = Monitor(self.bus, {*SERVICES, "router"})
        try:
            await self._stage(rec, scenario, experiment, weights, persist, overwrite)
            watch = self._watch(rec.observation)  # subscribed now, before the demonstration is asked for
            try:
                await (sequence.observe_and_act(self, rec, execute) if many else self._observe_and_act(rec, execute))
            finally:
                watch.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await watch
        except ServiceFault as exc:
            await self.event(rec, "error", str(exc), service=exc.service, step=exc.step)
            raise
        finally:
            await self.monitor.close()
            self.monitor = None
        return rec

    async def _stage(self, rec: TrialRecord, scenario: Scenario, experiment: str, weights: str, persist: bool,
                     overwrite: bool) -> None:
        k, to = self.keys, self.timeouts
        wall = time.perf_counter()
        await self._request("staging the scenario on the twin", k.twin_stage, Stage(scenario=dumps(scenario)),
                            Ack, to.stage)
        await self._request("resetting the twin", k.twin_reset, Reset(), Ack, to.stage)
        start = TrialStart(trial=rec.trial, experiment=experiment, weights=weights, persist=persist,
                           overwrite=overwrite, acts=len(scenario.sequence))
        await self._request("starting the trial on tracking", k.tracking_trial, start, Ack, 10.0)
        started = await self._request("starting the trial on cognition", k.cognition_trial, start, TrialStarted, 10.0)
        self.incarnation = started.incarnation
        rec.walls["stage"] = time.perf_counter() - wall
        demo = scenario.demonstration
        await self.event(rec, "start", f"{demo.grip}+{demo.transport} to {demo.goal}, bar for the human "
                         f"{'on' if demo.bar else 'off'}, occlusion {demo.occlusion}; links {weights}")

    async def _observe_and_act(self, rec: TrialRecord, execute: bool) -> None:
        k, to = self.keys, self.timeouts
        wall = time.perf_counter()
        await self.event(rec, "demonstration", "playing")
        rec.demo = await self._request("playing the demonstration", k.twin_demo, PlayDemo(), DemoDone, to.demo)
        self.sim_t = rec.observation.demo_end = rec.demo.t
        step = "waiting for cognition's decision"
        rec.decision = await self.guarded(step, self._settled(rec.observation))
        self.check_incarnation(step, rec.observation)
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
        obs, t_plan = rec.observation, self.sim_t
        try:  # the planner plans on what tracking perceived in this trial, never on the scenario (issue 11)
            if obs.scene is None:
                obs.scene = await self.guarded("asking tracking for its scene", plan_client.perceived_scene(self.bus))
            rec.plan = await self.guarded("covert planning", plan_client.plan(
                self.bus, obs.scene, self.start_posture(), d.goal, d.grip, d.transport, t=t_plan,
                timeout=self.timeouts.plan, reinforce=True))
        except plan_client.NoScene as exc:
            rec.plan = plan_client.PlanOutcome(False, f"perception: {exc}")
        except plan_client.PlanUnavailable as exc:
            raise TrialError(str(exc)) from exc
        rec.walls["plan"] = time.perf_counter() - wall
        await self.event(rec, "planned", rec.plan.reason, ok=rec.plan.ok, plan_ms=rec.plan.plan_ms)
        if rec.plan.ok and execute:
            rec.outcome = await self.execute(rec, rec.plan)
        # The planner publishes R(t) before it replies; the learning event is over at its R = 0 (the
        # condition), which may still be on its way through the router.
        await obs.until(lambda: any(r.r == 0 and r.t >= t_plan for _, r in obs.reinforcement), self.timeouts.quiet)
        self.check_incarnation("covert planning", obs)
        for _, r in obs.reinforcement:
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
        if outcome.preempted:  # someone reset, staged or stopped the twin meanwhile: no outcome of this plan
            raise TrialError(f"executing on the twin: the execution was preempted by a {outcome.preempted_by} "
                             f"after {outcome.duration:.2f} s")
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
        while (now := time.perf_counter()) < deadline:
            quiet_left = to.quiet - (now - obs.last_change)
            if quiet_left <= 0:
                break
            obs.changed.clear()  # woken by an arrival (the quiet time starts again) or when it has passed
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(obs.changed.wait(), min(quiet_left, deadline - now))
        return obs.decision()

    def _watch(self, obs: Observation) -> asyncio.Task:
        """Subscribe to what the trial observes (declared before this returns) and collect it in a task."""
        k = self.keys

        def pump(key, msg_type, on):
            inbox = self.bus.subscribe(key, msg_type, Queue(100000))

            async def run():
                async for msg in inbox:
                    on(time.perf_counter(), msg)
                    obs.arrived()
            return run, inbox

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

        pumps = [pump(k.tracking_evidence, Evidence, evidence), pump(k.cognition_decision, Decision, decision),
                 pump(k.twin_frames, Frame, frame), pump(k.twin_progress, Progress, progress),
                 pump(k.tracking_scene, Scene, scene),
                 pump(k.planner_reinforcement, Reinforcement, lambda w, r: obs.reinforcement.append((w, r)))]

        async def collect() -> None:
            try:
                async with asyncio.TaskGroup() as tg:
                    for run, _ in pumps:
                        tg.create_task(run())
            finally:
                for _, inbox in pumps:
                    inbox.close()

        return asyncio.create_task(collect())
