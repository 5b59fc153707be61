"""Physical robustness of grasp, transport and placing over perturbed scenes (issue 11, deliverable 5).

`python -m services.bench.placing [--worlds N] [--only I,J] [--seed S] [--acts FG+BT:low,PG+AT:high] [--truth] [--json]`
draws N worlds (`perturbed`), plans each act on the planner's workspace (tracking's estimate from one
rendered stereo pair by default, the scenario's truth with --truth), executes it in the twin's world
(twin.world.World + the robot, PD drives, friction grasp) and judges the outcome as the trial does (the
object rests on the goal, no collision). One JSON line per act on stderr; the summary on stdout.

The perturbation (seeded, numpy default_rng(seed + world)): the whole scene shifted by dx, dy ~ U(+-4 cm),
then the object, the bridge and each target moved again by U(+-2 cm) in x and y; the targets swapped
to the other side of the transport axis with probability 1/2 (y mirrored about the bridge's centre line);
the object's extents scaled by U(0.9, 1.1) (each of x, y; the height by U(0.9, 1.1)); the bar's
underside at U(0.155, 0.175) m. Draws the scenario validator refuses are drawn again.

Measured (issue 11, `--worlds 16 --seed 1`; success / trials, plan failures in brackets), planning on
the truth (--truth): before the fixes FG+BT:low 7/16 (7) with 2 objects left on no target (knocked out
of the hand by the robot's own base column), PG+AT:high 9/16 (1) with 6 fingertip contacts with the bar;
after them FG+BT:low 11/16 (5), PG+AT:high 16/16 (0), no physical failure. Planning on perception (the
default): FG+BT:low 7/16 (9), PG+AT:high 13/16 (3), again no physical failure: what the margins cost.
The plan failures are geometric (a low target more than about 1 cm deeper under the deck than its
centre, a bar under 0.158 m, a target within about 3 cm of a pillar: the forearm or thumb hits bar or
pillar), reported with their reason.

Issue 11, second round (11:00 UTC, load 11-17 on the shared 2-core machine, niced; planning on
perception with the object's size measured by vision, the judge requiring the object standing,
tilt <= 10 deg): worlds 0-5 of seed 1 before the corner place points FG+BT:low 4/6 (2 plan failures,
"forearm hits bar" at the place: low targets 2.7-2.8 cm from a pillar, 12-14.5 cm under the deck),
PG+AT:high 6/6; after them (`--worlds 6 --only 2,3`: the other worlds' plans are unchanged, the centre
comes first) FG+BT:low 6/6, PG+AT:high 6/6, every object upright. Plan-only on worlds 6-15 (truth with
the perception margins): two FG+BT:low worlds remain without a place posture, world 7 (bar 0.156 m) and
world 8 (the low target's back edge 14.3 cm under the deck); with full knowledge (no margins) and a
finer hand-yaw sampling (15 and 22 yaws up to 120 deg) they stay so: the forearm cannot pass under the
bar there, which the campaign's full-knowledge oracle reports as infeasible.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np

from twin import scenario as scn
from twin.scenario import ScenarioError


def perturbed(base: scn.Scenario, rng: np.random.Generator, tries: int = 100) -> scn.Scenario:
    """One perturbed world of `base` (see the module docstring), valid by the scenario's rules."""
    for _ in range(tries):
        dx, dy = rng.uniform(-0.04, 0.04, 2)

        def moved(p, k=0.02, dx=dx, dy=dy):
            return (float(p[0] + dx + rng.uniform(-k, k)), float(p[1] + dy + rng.uniform(-k, k)))

        o = base.object
        size = (o.size[0] * rng.uniform(0.9, 1.1), o.size[1] * rng.uniform(0.9, 1.1), o.size[2] * rng.uniform(0.9, 1.1))
        obj = replace(o, position=moved(o.position), size=tuple(float(v) for v in size))
        bridge = replace(base.bridge, position=moved(base.bridge.position), bar_height=float(rng.uniform(0.155, 0.175)))
        swap = rng.uniform() < 0.5
        targets = {}
        for name, t in base.targets.items():
            x, y = moved(t.position)
            if swap:
                y = 2 * bridge.position[1] - y
            targets[name] = replace(t, position=(x, y))
        try:
            return scn.validate(replace(base, object=obj, bridge=bridge, targets=targets))
        except ScenarioError:
            continue
    raise ScenarioError(f"no valid perturbed world in {tries} draws")


def run_act(model, net, scenario: scn.Scenario, grip: str, transport: str, goal: str, workspace) -> dict:
    from planner.act import plan_act
    from twin import execution as ex
    from twin.robot import HOME, build_robot
    from twin.world import World

    t0 = time.perf_counter()
    r = plan_act(model, net, workspace, HOME, grip, transport, goal)
    row = {"act": f"{grip}+{transport}:{goal}", "plan_ok": r.ok, "reason": r.reason}
    if r.ok:
        tr = r.trajectory
        traj = ex.Trajectory(tr.times, tr.q, tr.grip, tr.close_at, tr.open_at, tr.close_s, tr.open_s, "min-jerk")
        world = World(scenario)
        robot = build_robot(world.scene)
        out = ex.execute(world.scene, robot, world.object, scenario, traj)
        row |= {"placed_at": out.placed_at, "collisions": out.collisions, "contacts": list(out.contacts),
                "object": [round(v, 4) for v in out.object_position], "upright": out.upright,
                "success": out.placed_at == goal and out.collisions == 0}
    else:
        row["success"] = False
    row["wall_s"] = round(time.perf_counter() - t0, 2)
    return row


def main(argv: list[str] | None = None) -> int:
    from planner import network, robot
    from twin import layout

    ap = argparse.ArgumentParser(prog="python -m services.bench.placing", description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=16)
    ap.add_argument("--only", help="comma-separated world indices to run of the N (e.g. to rerun the failures)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--acts", default="FG+BT:low,PG+AT:high")
    ap.add_argument("--truth", action="store_true", help="plan on the scenario's truth instead of perception")
    ap.add_argument("--cache", default="var/planner")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    acts = []
    for a in args.acts.split(","):
        means, goal = a.split(":")
        grip, transport = means.split("+")
        acts.append((grip, transport, goal))
    model = robot.load_or_default()
    net = network.load_or_build(model, network.NetworkParams(), args.cache)
    rows = []
    perceiver = None
    if not args.truth:
        from services.bench.scene_error import Perceiver

        perceiver = Perceiver()
    only = None if not args.only else {int(w) for w in args.only.split(",")}
    for w in range(args.worlds):
        if only is not None and w not in only:
            continue
        s = perturbed(scn.default(), np.random.default_rng(args.seed * 1000 + w))
        try:
            ws = layout.workspace_of(s) if args.truth else perceiver.workspace(s)
        except Exception as exc:  # noqa: BLE001 - vision that cannot estimate the world is a perception failure
            for grip, transport, goal in acts:
                row = {"world": w, "act": f"{grip}+{transport}:{goal}", "plan_ok": False,
                       "reason": f"perception: {exc}", "success": False}
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
            continue
        for grip, transport, goal in acts:
            row = {"world": w} | run_act(model, net, s, grip, transport, goal, ws)
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    summary = {}
    for grip, transport, goal in acts:
        name = f"{grip}+{transport}:{goal}"
        mine = [r for r in rows if r["act"] == name]
        summary[name] = {"success": sum(r["success"] for r in mine), "trials": len(mine),
                         "plan_failed": sum(not r["plan_ok"] for r in mine)}
    out = {"worlds": args.worlds, "seed": args.seed, "planned_on": "truth" if args.truth else "perception",
           "acts": summary}
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
