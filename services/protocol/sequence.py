"""A trial of a demonstrated sequence (issue 16): every act decided, planned in a chain and executed.

The protocol of services/protocol/trial.py with one change per step, nothing decided here:
    1. staging as for one act, TrialStart.acts = the number of acts (cognition and tracking expect them);
    2. the demonstration plays every act (the twin's demonstrator, act after act);
    3. cognition's decisions are read per act (Decision.act: the last one of each act once the
       output has been quiet); a sequence acts only when every act is decided complete and names the
       object it moves (Decision.object): the fields decide the order and the goals, hidden or not;
    4. each act is planned on the perceived scene (Scene.objects: every object tracking saw) from
       where the act before ended (PlanRequest.object, .placed; planner/chain.py), the planner
       publishing R(t) per act as for one act;
    5. the twin is reset once, act 0 executed from HOME, every later act resumed from the state the
       last left (Trajectory.object, .resume); after each act the Outcome says where every object rests.
The judge (`SequenceRecord.acts`): act k succeeds when the object demonstrated in act k rests, upright, on
act k's demonstrated goal after the robot's act k and the robot touched nothing on the way; the trial
succeeds when every act does. A step that cannot run stops the sequence there (the later acts are not
tried) and the record says which act and why.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from bus.messages import Ack, Decision, DemoDone, Outcome, PlayDemo, Reset
from services.protocol import plan_client
from services.protocol.trial import TrialError, TrialRecord


@dataclass
class ActRecord:
    """One act of a sequence trial: what was shown, decided, planned and what the physics did."""

    act: int
    shown: dict  # the demonstration's act: object, grip, transport, goal, occlusion
    decision: Decision | None = None
    plan: plan_client.PlanOutcome | None = None
    outcome: Outcome | None = None
    why: str = ""  # why the act was not executed (no decision, no object, no plan, an earlier act failed)

    @property
    def success(self) -> bool:
        o = self.outcome
        if o is None or o.collisions != 0:
            return False
        rest = o.objects.get(self.shown["object"])
        return bool(rest is not None and rest.placed_at == self.shown["goal"] and rest.upright)

    def row(self) -> dict:
        d = self.decision if self.decision is not None and self.decision.complete else None
        o = self.outcome
        return {"act": self.act, "shown": dict(self.shown),
                "decision": {"object": d.object if d else None, "goal": d.goal if d else None,
                             "grip": d.grip if d else None, "transport": d.transport if d else None},
                "plan": None if self.plan is None else {"ok": self.plan.ok, "reason": self.plan.reason},
                "outcome": None if o is None else {
                    "placed": {c: r.placed_at for c, r in o.objects.items()}, "collisions": o.collisions,
                    "contacts": list(o.contacts)},
                "success": self.success, "why": self.why}


@dataclass
class SequenceRecord(TrialRecord):
    """A sequence trial: the TrialRecord of act 0's view plus every act's record."""

    acts: list[ActRecord] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return bool(self.acts) and all(a.success for a in self.acts)

    def report(self) -> dict:
        """The single-act report of act 0 (its `observed` from act 0's evidence only) plus one row per act,
        each with what vision saw of that act (Evidence.act)."""
        out = super().report()
        evidence = [ev for _, ev in self.observation.evidence]
        out["observed"] = observed(evidence, 0)
        out["acts"] = [a.row() | {"observed": observed(evidence, a.act)} for a in self.acts]
        out["outcome"]["success"] = self.success
        return out


def observed(evidence, act: int) -> dict:
    """The last visible label of each verdict in act `act`'s Evidence (None where vision never saw it)."""
    out = {"grip": None, "transport": None, "goal": None}
    for ev in evidence:
        if ev.act != act:
            continue
        for k in out:
            label, visible = getattr(ev, k), getattr(ev, f"{k}_visible")
            if visible and label is not None:
                out[k] = label
    return out


def judged(a: ActRecord) -> str:
    """Why an executed act failed, from its Outcome: contacts, or where the act's object rests."""
    o = a.outcome
    if o.collisions:
        return f"collided: {', '.join(o.contacts)}"
    rest = o.objects.get(a.shown["object"])
    if rest is None:
        return f"the twin reports no {a.shown['object']} object"
    at = [round(v, 3) for v in rest.position]
    if rest.placed_at != a.shown["goal"]:
        return f"the {a.shown['object']} object rests on {rest.placed_at or 'no target'} at {at} (shown: {a.shown['goal']})"
    return f"the {a.shown['object']} object is not upright at {at}"


def decisions_by_act(decisions: list[tuple[float, Decision]], n: int) -> list[Decision | None]:
    """The last Decision cognition published for each act 0..n-1 (None for an act it never decided)."""
    out: list[Decision | None] = [None] * n
    for _, d in decisions:
        if 0 <= d.act < n:
            out[d.act] = d
    return out


def shown(scenario) -> list[dict]:
    return [{"object": a.object, "grip": a.grip, "transport": a.transport, "goal": a.goal,
             "occlusion": a.occlusion} for a in scenario.sequence]


async def observe_and_act(trial, rec: SequenceRecord, execute: bool) -> None:
    """Steps 2-5 of the module docstring for `rec.scenario`'s sequence, with `trial` (a Trial)."""
    k, to, obs = trial.keys, trial.timeouts, rec.observation
    n = len(rec.scenario.sequence)
    rec.acts = [ActRecord(i, s) for i, s in enumerate(shown(rec.scenario))]
    wall = time.perf_counter()
    await trial.event(rec, "demonstration", f"playing {n} acts")
    rec.demo = await trial._request("playing the demonstration", k.twin_demo, PlayDemo(), DemoDone, to.demo)
    trial.sim_t = obs.demo_end = rec.demo.t
    step = "waiting for cognition's decisions"
    await trial.guarded(step, trial._settled(obs))
    trial.check_incarnation(step, obs)
    rec.walls["demonstration"] = time.perf_counter() - wall
    per_act = decisions_by_act(obs.held(), n)  # what the model held while it played (Observation.held)
    rec.decision = per_act[0]
    for a, d in zip(rec.acts, per_act):
        a.decision = d
        label = "none" if d is None else (f"{d.object} {d.goal} {d.grip}+{d.transport}"
                                          + ("" if d.complete else " (incomplete)"))
        await trial.event(rec, "decision", f"act {a.act}: {label}", act=a.act)
    placed: dict[str, str] = {}
    start = trial.start_posture()
    for a in rec.acts:
        d = a.decision
        if d is None or not d.complete:
            a.why = "no complete decision for this act"
            break
        if d.object is None:
            a.why = "the decision names no object"
            break
        ok = await _plan_act(trial, rec, a, start, placed)
        if not ok:
            break
        if not execute:
            start = np.asarray(a.plan.trajectory.q)[-1]
            placed[d.object] = d.goal
            continue
        a.outcome = await _execute_act(trial, rec, a)
        rec.outcome = a.outcome
        if not a.success:
            a.why = judged(a)
            break  # what the robot did wrong stands; the next act would start from a world it did not expect
        start = np.asarray(a.plan.trajectory.q)[-1]
        placed[d.object] = d.goal
    for a in rec.acts:
        if a.outcome is None and not a.why:
            a.why = "not executed" if not execute and a.plan is not None else "not tried: an earlier act failed"
    rec.plan = rec.acts[0].plan
    await trial.event(rec, "result", "; ".join(f"act {a.act}: {'success' if a.success else a.why or 'failure'}"
                                               for a in rec.acts),
                      **{k_: v for k_, v in rec.report().items() if k_ != "experiment"})


async def _plan_act(trial, rec: SequenceRecord, a: ActRecord, start: np.ndarray, placed: dict[str, str]) -> bool:
    d, obs = a.decision, rec.observation
    wall = time.perf_counter()
    try:  # the perceived scene of this trial (every object tracking saw), never the scenario
        if obs.scene is None:
            obs.scene = await trial.guarded("asking tracking for its scene", plan_client.perceived_scene(trial.bus))
        if d.object not in obs.scene.objects:
            seen = ", ".join(sorted(obs.scene.objects)) or "none"
            raise plan_client.NoScene(f"the {d.object} object was not seen (objects seen: {seen})")
        a.plan = await trial.guarded(f"covert planning of act {a.act}", plan_client.plan(
            trial.bus, obs.scene, start, d.goal, d.grip, d.transport, t=trial.sim_t, timeout=trial.timeouts.plan,
            reinforce=True, object=d.object, placed=dict(placed)))
    except plan_client.NoScene as exc:
        a.plan = plan_client.PlanOutcome(False, f"perception: {exc}")
    except plan_client.PlanUnavailable as exc:
        raise TrialError(f"act {a.act}: {exc}") from exc
    rec.walls[f"plan_{a.act}"] = time.perf_counter() - wall
    t_plan = trial.sim_t  # R(t) of this act's plan (as for one act: wait for its R = 0, never sleep)
    await obs.until(lambda: any(r.r == 0 and r.t >= t_plan for _, r in obs.reinforcement), trial.timeouts.quiet)
    await trial.event(rec, "planned", f"act {a.act}: {a.plan.reason}", act=a.act, ok=a.plan.ok,
                      plan_ms=a.plan.plan_ms)
    if not a.plan.ok:
        a.why = f"no plan: {a.plan.reason}"
    return a.plan.ok


async def _execute_act(trial, rec: SequenceRecord, a: ActRecord) -> Outcome:
    wall = time.perf_counter()
    keys, to = trial.keys, trial.timeouts
    if a.act == 0:
        await trial._request("resetting the twin", keys.twin_reset, Reset(), Ack, to.stage)
    traj = replace(a.plan.trajectory, object=a.decision.object, resume=a.act > 0)
    outcome = await trial._request(f"executing act {a.act} on the twin", keys.twin_execute, traj, Outcome,
                                   to.execute)
    trial.sim_t = outcome.t
    if outcome.preempted:
        raise TrialError(f"executing act {a.act} on the twin: the execution was preempted by a "
                         f"{outcome.preempted_by} after {outcome.duration:.2f} s")
    rec.walls[f"execute_{a.act}"] = time.perf_counter() - wall
    placed = ", ".join(f"{c} {r.placed_at}" for c, r in sorted(outcome.objects.items()))
    await trial.event(rec, "executed", f"act {a.act}: {placed}; {outcome.collisions} collisions", act=a.act,
                      contacts=list(outcome.contacts), duration=outcome.duration)
    return outcome


# ---------------------------------------------------------------- the via-point imitator, act by act


@dataclass
class ViaPointAct:
    """The via-point imitator's copy of one act: what it saw (services.protocol.viapoint.SeenPath) of the
    object vision named for the act, and what the physics did with it."""

    act: int
    color: str | None
    path: object  # viapoint.SeenPath
    shown_goal: str
    shown_object: str
    ik: str = ""
    outcome: Outcome | None = None

    @property
    def success(self) -> bool:
        return ActRecord(self.act, {"object": self.shown_object, "goal": self.shown_goal},
                         outcome=self.outcome).success

    def why(self) -> str:
        if not self.path.complete:
            return f"nothing to follow: {self.path.missing}"
        if self.ik:
            return self.ik
        if self.outcome is None:
            return "not tried: an earlier act failed"
        return "" if self.success else judged(ActRecord(self.act, {"object": self.shown_object,
                                                                   "goal": self.shown_goal}, outcome=self.outcome))

    def row(self) -> dict:
        return {"act": self.act, "object": self.color, "copied": {"grip": self.path.grip, "end": self.path.end},
                "success": self.success, "why": self.why()}


def seen_paths(evidence, n: int) -> list[tuple[str | None, object]]:
    """Per act 0..n-1: the object vision named for it (Evidence.color) and the path it saw of it
    (services.protocol.viapoint.demonstrated_path over that act's Evidence only)."""
    from services.protocol import viapoint

    out = []
    for k in range(n):
        mine = [ev for ev in evidence if ev.act == k]
        color = next((ev.color for ev in reversed(mine) if ev.color is not None), None)
        path = viapoint.demonstrated_path(mine) if mine else viapoint.SeenPath(None, missing="the act was not seen")
        out.append((color, path))
    return out


async def imitate(trial, rec: SequenceRecord) -> list[ViaPointAct]:
    """The via-point imitator beside the robot on a sequence: it follows each act's seen path in turn, act
    0 from HOME after a reset, each later act from where the last ended (resumed), with the other objects
    it has not moved as obstacles where vision saw them; where an act was hidden there is nothing to
    follow and the sequence ends there (as the robot's does at a failed act)."""
    import asyncio

    from planner import follow, robot
    from planner.collision import scene_from
    from services.nodes.planner import act_workspace_from_scene
    from services.protocol import viapoint

    evidence = [ev for _, ev in rec.observation.evidence]
    shown_acts = shown(rec.scenario)
    acts = [ViaPointAct(k, c, p, s["goal"], s["object"]) for k, ((c, p), s) in
            enumerate(zip(seen_paths(evidence, len(shown_acts)), shown_acts))]
    perceived = rec.observation.scene or await plan_client.perceived_scene(trial.bus)
    model = robot.load_or_default()
    start, moved = trial.start_posture(), set()
    for a in acts:
        if not a.path.complete or a.color is None or a.color not in perceived.objects:
            if a.path.complete:
                a.ik = f"vision named no object it saw for act {a.act}"
            break
        unmoved = replace(perceived, objects={c: p for c, p in perceived.objects.items() if c not in moved})
        unsized = sorted(c for c in unmoved.objects if c not in perceived.object_sizes)
        if unsized:  # vision measured no box: nothing true to stand in for it
            a.ik = f"vision measured no size of the {', '.join(unsized)} object for act {a.act}"
            break
        scene = scene_from(act_workspace_from_scene(unmoved, a.color, {}), object_at=None)
        size = tuple(perceived.object_sizes[a.color])
        result = await asyncio.to_thread(follow.follow_act, model, a.path.grip, size, a.path.approach,
                                         a.path.carried, a.path.withdraw, start, scene)
        if not result.ok:
            a.ik = result.reason
            break
        traj = replace(viapoint.trajectory_message(result.trajectory, trial.sim_t), object=a.color,
                       resume=a.act > 0)
        if a.act == 0:
            await trial._request("resetting the twin", trial.keys.twin_reset, Reset(), Ack, trial.timeouts.stage)
        a.outcome = await trial._request(f"via-point act {a.act} on the twin", trial.keys.twin_execute, traj,
                                         Outcome, trial.timeouts.execute)
        trial.sim_t = a.outcome.t
        if not a.success:
            break
        start, moved = np.asarray(result.trajectory.q)[-1], moved | {a.color}
    await trial.event(rec, "result", "via-point imitator: " + "; ".join(
        f"act {a.act}: {a.why() or 'success'}" for a in acts), viapoint=[a.row() for a in acts])
    return acts


async def imitated(trial, rec: TrialRecord):
    """The via-point imitator beside `rec` as its report shows it: one row per act for a sequence
    (`imitate`), the single-act row (services.protocol.viapoint.imitate) otherwise."""
    from services.protocol import viapoint

    if isinstance(rec, SequenceRecord):
        return [a.row() for a in await imitate(trial, rec)]
    return (await viapoint.imitate(trial, rec)).row()
