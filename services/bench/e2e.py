"""`mirrorfield bench e2e --json`: the whole protocol through the stack (one process per service), timed.

Keys:
    protocol_wall_s          train + the three experiments, wall s (target <= 30 on 2 quiet cores, issue 15)
    trial_wall_s             median over the three experiments of one trial's wall s (stage .. outcome)
    observe_to_decision_ms   infer-goal: wall ms from the frame in which the grasp became classifiable
                             (its arrival from the twin) to the published complete decision; there the
                             grasp alone decides (target <= 100). Per experiment in `observe_to_decision`.
    decisive_frame_to_decision_ms  median over all trials: the frame whose evidence completed the decision
                             to the decision (the pipeline's own latency, without the fields' sim time)
    anchor_trial_sim_s       the same trials' sim time (demonstration + execution): what real time (RTF 1,
                             paced) would take, measured in the same run; `slowdown` = wall / sim
    breakdown                per service, medians over every trial: twin render+publish per frame pair
                             (frame_interval_ms), camera relay + tracking (frame_to_evidence_ms), cognition
                             (evidence_to_decision_ms: the evidence that completed the decision to the
                             decision), the fields' own time (decision_model_s: sim s from the classifiable
                             grasp to the decision), planner (plan_ms: the whole act, reach + transport +
                             place, as each trial got it, median and max; planned_ms_cold: what computing it
                             took where it was not remembered; memo_hits of plans), the demonstration
                             step's wall (demonstration_wall_s), twin execution (execute_wall_s), staging
                             (stage_wall_s)
    evidence_after_grasp     per experiment: evidences that arrived after the grasp's before the decision
    decision_streams         per trial, a digest of its Decision stream in sim time (`decision_stream`): two
                             runs (or MF_COGNITION_LOOKAHEAD=0 and 1) decided the same when they are equal
    load_average             the 1-min load average before and after the run (the figures depend on it)
Measured (2 shared cores, 2026-12-15, loaded by seven other engineers' stacks): before issue 15's work, load
~10: protocol_wall_s 248.7, observe_to_decision_ms 530, plan_ms 6218, execute_wall_s 9.6; after it, load
13-16: protocol_wall_s 176.6, plan_ms 0.3 (3 of 5 plans remembered; cold 5355 wall, ~0.8-1.7 s of CPU),
execute_wall_s 2.1 (executions rendered at 0.5 fps), evidence_after_grasp 2 -> 1 with cognition's lookahead
(the same decision_streams with MF_COGNITION_LOOKAHEAD 0 and 1). Rendering dominates under load: a 640x480
stereo pair is ~60 ms of CPU and its frame_interval_ms grows with the load (345-737 ms at load 13-25).
Quiet (2 cores, load 1.0-2.4, 2026-12-15, after the means hold on the human's bridge, the twin's frame
path and the planner work): protocol_wall_s 27.2 / 26.8 (36.1 that morning), observe_to_decision_ms
67.8 / 76.2 (948.5: the means were held until the occluder hid the object), evidence_after_grasp 1 (14),
frame_interval_ms 49.6 / 48.1 (66.4), planned_ms_cold 406 / 388 (682); MF_TWIN_PIPELINE=1 once: 25.6 s,
59.9 ms, the same decision_streams. Evening (load 1.1-2.7, main 9b444ce: raw rgb8 frames, the marker fit,
the closed-form IK, A = 3.3): protocol_wall_s 23.5 / 23.8, observe_to_decision_ms (infer-goal) 58.7 / 52.1,
frame_interval_ms 39.6 / 41.7, planned_ms_cold 283 / 330 (max 374 / 458), the same decision_streams both
runs (train:6bd42806ac7ffaa2, train:6b4411b3eccffd12, copy-means:2914030e9e03b10c,
infer-goal:6bc955dac404b325, goal-override:eea7647bd8af2f18).
The stack is launched like `mirrorfield demo` does (unpaced twin bounded by tracking's acks); `quick`
changes nothing but is accepted (the protocol is the benchmark).
"""

from __future__ import annotations

import asyncio
import hashlib
import os
import statistics
import time
from pathlib import Path


def _median(values) -> float | None:
    values = [v for v in values if v is not None]
    return round(float(statistics.median(values)), 3) if values else None


def _latencies(rec) -> dict:
    obs = rec.observation
    ev = obs.evidence
    arrivals = sorted(obs.frames.items())
    intervals = [1e3 * (b[1] - a[1]) for a, b in zip(arrivals, arrivals[1:]) if b[0] == a[0] + 1]
    f2e = [1e3 * (w - obs.frames[e.index]) for w, e in ev if e.index in obs.frames]
    done = next(((w, d) for w, d in obs.held() if d.complete), None)
    e2d = model_s = decisive = None
    if done is not None:
        before = [(w, e) for w, e in ev if w <= done[0]]
        e2d = 1e3 * (done[0] - before[-1][0]) if before else None
        if before and before[-1][1].index in obs.frames:
            decisive = 1e3 * (done[0] - obs.frames[before[-1][1].index])
        first = next((e for _, e in ev if e.grip_visible and e.grip is not None), None)
        times = [t for t in (done[1].t_goal, done[1].t_grip, done[1].t_transport) if t is not None]
        model_s = max(times) - first.t if first is not None and times else None
    return {"frame_interval_ms": _median(intervals), "frame_to_evidence_ms": _median(f2e),
            "evidence_to_decision_ms": e2d, "decision_model_s": model_s, "decisive_frame_to_decision_ms": decisive}


def evidence_after_grasp(rec) -> int | None:
    """How many evidences after the one that made the grasp classifiable arrived before the complete
    decision did: what the fields needed beyond the grasp, in frames (cognition's lookahead saves one)."""
    obs = rec.observation
    first = next((ev for _, ev in obs.evidence if ev.grip_visible and ev.grip is not None), None)
    done = next((w for w, d in obs.held() if d.complete), None)
    if first is None or done is None:
        return None
    return sum(1 for w, ev in obs.evidence if ev.index > first.index and w <= done)


def decision_stream(rec) -> str:
    """A digest of the trial's Decision stream in sim time (every decision cognition held up to the last
    evidence: its sim time, labels, crossing times; not its incarnation): equal digests, equal streams."""
    rows = [(d.t, d.goal, d.grip, d.transport, d.chain, d.t_goal, d.t_grip, d.t_transport, d.t_chain, d.complete)
            for _, d in rec.observation.held()]
    return hashlib.sha256(repr(rows).encode()).hexdigest()[:16]


def _planner(records) -> dict:
    """The planner's whole act (reach, transport, place) per request: plan_ms as the trial got it (a
    remembered act costs ~0: services/nodes/planner.PlanMemo), planned_ms what planning took when it was
    computed (the cold figure), and the wall of the trial's plan step (request, reply, R(t))."""
    plans = [r.plan for r in records if r.plan is not None]
    cold = [p.telemetry.get("planned_ms", p.plan_ms) for p in plans if not p.telemetry.get("memo")]
    return {"plan_ms": _median(p.plan_ms for p in plans),
            "plan_ms_max": None if not plans else round(max(p.plan_ms or 0.0 for p in plans), 1),
            "planned_ms_cold": _median(cold), "planned_ms_cold_max": round(max(cold), 1) if cold else None,
            "memo_hits": sum(1 for p in plans if p.telemetry.get("memo")), "plans": len(plans),
            "plan_wall_s": _median(r.walls.get("plan") for r in records)}


async def _protocol(scenario):
    from services.commands import demo

    return await demo.protocol(scenario, viapoint=False)


def measure(quick: bool = False) -> dict:
    from deploy.launcher.stack import new_run_dir
    from services.commands import demo
    from twin.scenario import default

    load_before = os.getloadavg()[0]
    run_dir = new_run_dir("bench-e2e")
    env = demo.stack_env(run_dir, paced=False)
    env["MF_RERUN"] = "off"  # the benchmark times the protocol, not the recording
    saved = dict(os.environ)
    os.environ.update(env)
    try:
        wall = time.perf_counter()
        demo.up(run_dir, env)
        up_s = time.perf_counter() - wall
        wall = time.perf_counter()
        rows = asyncio.run(_protocol(default()))
        protocol_s = time.perf_counter() - wall
    finally:
        demo.down(env)
        os.environ.clear()
        os.environ.update(saved)
    records = [rec for row in rows for rec in row["records"]]
    experiments = [row["records"][-1] for row in rows if row["robot"]["experiment"] != "train"]
    lat = [_latencies(r) for r in records]
    o2d = {r.experiment: r.observation.observe_to_decision_ms() for r in experiments}
    sims = [(r.demo.duration if r.demo else 0.0) + (r.outcome.duration if r.outcome else 0.0) for r in experiments]
    trial_walls = [sum(r.walls.values()) for r in experiments]
    return {
        "protocol_wall_s": round(protocol_s, 1),
        "trial_wall_s": _median(trial_walls),
        "observe_to_decision_ms": None if o2d.get("infer-goal") is None else round(o2d["infer-goal"], 1),
        "observe_to_decision": {k: None if v is None else round(v, 1) for k, v in o2d.items()},
        "evidence_after_grasp": {r.experiment: evidence_after_grasp(r) for r in experiments},
        "decisive_frame_to_decision_ms": _median(x["decisive_frame_to_decision_ms"] for x in lat),
        "anchor_trial_sim_s": _median(sims),
        "slowdown": None if not sims else round(statistics.median(trial_walls) / statistics.median(sims), 2),
        "successes": {r.experiment: r.success for r in experiments},
        "decision_streams": [f"{r.experiment}:{decision_stream(r)}" for r in records],
        "outcomes": {r.experiment: r.report()["outcome"] | {"decision": r.report()["decision"],
                                                           "contacts": list(r.outcome.contacts) if r.outcome else []}
                     for r in experiments},
        "breakdown": {
            "twin": {"frame_interval_ms": _median(x["frame_interval_ms"] for x in lat),
                     "demonstration_wall_s": _median(r.walls.get("demonstration") for r in records),
                     "execute_wall_s": _median(r.walls.get("execute") for r in records),
                     "stage_wall_s": _median(r.walls.get("stage") for r in records)},
            "camera+tracking": {"frame_to_evidence_ms": _median(x["frame_to_evidence_ms"] for x in lat)},
            "cognition": {"evidence_to_decision_ms": _median(x["evidence_to_decision_ms"] for x in lat),
                          "decision_model_s": _median(x["decision_model_s"] for x in lat)},
            "planner": _planner(records),
        },
        "stack_up_s": round(up_s, 1),
        "cores": os.cpu_count(),
        "load_average": [round(load_before, 1), round(os.getloadavg()[0], 1)],  # 1-min, before and after
        "run_dir": str(Path(run_dir)),
    }
