"""The randomized campaign's pure parts: the world distribution, the facts of a trial, failure classes,
Wilson intervals, the resumable JSON-lines log and the summary (services/commands/campaign.py runs it).

World distribution (`WorldDistribution`, about the embedded default scenario; world i of seed S is drawn
from numpy's default_rng([S, i]) alone, so it is the same whatever N, whatever cell runs it, in any order):
- the whole scene shifts by U(+-3 cm) in x and y (the shift the issue saw fail), then the object moves by
  another U(+-2 cm) in x and y, and each target by another U(+-1.5 cm);
- with probability 1/2 the targets swap sides of the transport axis (their y offsets from the bridge
  centre are mirrored);
- the object's footprint is U(4.5, 5.5) cm a side, its height U(7.5, 8.5) cm, its colour uniform over
  twin.scenario.COLORS;
- the bar's underside is U(16, 18) cm above the table, the range the robot can still do (the issue's
  words): above 0.18 m the demonstrator's PG hand hits the raised deck placing on the high target
  (twin.demo_plan), so the paper's protocol cannot be played there; below 0.16 m the robot's FG + BT
  place under the deck has a window of millimetres or none. Measured on seed 1's worlds 0-59 drawn with
  the bar at U(15, 18) cm (worlds 0-19 in the stack's quick form, 20-59 planned on vision's estimate
  with the marker fit and executed in the twin; docs/campaign/README.md): every FG + BT to low with the bar at 0.160 m or more was planned
  and placed; of the 19 worlds below it, 13 have no goal posture even on the true scene, 4 were planned
  and placed, and 2 (bar 0.1593 and 0.1597 m) have a window of 2 mm in place height on the true scene
  that 1-2 mm of stereo error closes.
  A world in range the robot still cannot do (a target against a pillar) is reported as infeasible;
- render brightness U(0.75, 1.3) and image noise sigma U(0, 6) 8-bit levels;
- the demonstrator's seed (its human-like jitter) is drawn too.
A draw is kept only if it validates and every preset's demonstration is playable (twin.scenario.check,
the demonstrator's own test); otherwise the same generator draws again (at most `tries` times).

A trial's row (one JSON line, `row`): world, experiment, robot ("goal-directed" | "via-point"), what was
demonstrated, observed, decided, planned and what the physics did, success, and for a failure its class
and reason (`classify`): perception (vision saw the demonstration or the scene wrongly, or the path to
copy was not seen), decision (no complete decision, or one that cannot reach the demonstrated goal),
plan (the decision was right, the planner found no way, or the imitator's path had no inverse
kinematics), physics (planned and executed, and the object did not end on the goal without collisions).
A decision failure on the learned links whose cause is the world's training (the train trial that
demonstrated that goal failed, so its links were never learned) takes that train trial's class and
reason in the summary (`attribute_training`; the log keeps the trial's own verdict): the failure is
classified where it began.
A world the robot cannot do even with full knowledge (no goal posture for the goal's act on the true
scene, `feasible` False; asked only where the goal-directed robot failed) is reported as such and left
out of both robots' rates.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from twin.scenario import (COLORS, ObjectSpec, RenderSpec, Scenario, ScenarioError, TargetSpec, check,
                           default)

EXPERIMENTS = ("copy-means", "infer-goal", "infer-goal-pg", "goal-override")  # the table's rows (after train)
ROBOTS = ("goal-directed", "via-point")
CLASSES = ("perception", "decision", "plan", "physics")
GOAL_ACT = {"high": ("PG", "AT"), "low": ("FG", "BT")}  # the act that reaches each goal with the robot's bar
SCENE_TOLERANCE_CM = 2.0  # a scene error beyond this is a perception failure: the hand then closes ~half an
# object width (2.5 cm) off its centre, where grasps were seen to slip in the default scene


@dataclass(frozen=True)
class WorldDistribution:
    """Half-widths (m) and ranges of the draw; see the module docstring for why."""

    scene_shift: float = 0.03
    object_shift: float = 0.02
    target_shift: float = 0.015
    swap_sides: float = 0.5
    footprint: tuple[float, float] = (0.045, 0.055)
    height: tuple[float, float] = (0.075, 0.085)
    bar_height: tuple[float, float] = (0.16, 0.18)
    brightness: tuple[float, float] = (0.75, 1.3)
    noise: tuple[float, float] = (0.0, 6.0)
    tries: int = 50


def _draw(rng: np.random.Generator, base: Scenario, d: WorldDistribution) -> Scenario:
    sx, sy = rng.uniform(-d.scene_shift, d.scene_shift, 2)
    ox, oy = np.add(base.object.position, (sx, sy)) + rng.uniform(-d.object_shift, d.object_shift, 2)
    side = float(rng.uniform(*d.footprint))
    obj = ObjectSpec(position=(float(ox), float(oy)), size=(side, side, float(rng.uniform(*d.height))),
                     color=str(rng.choice(sorted(COLORS))))
    bx, by = np.add(base.bridge.position, (sx, sy))
    bridge = replace(base.bridge, position=(float(bx), float(by)), bar_height=float(rng.uniform(*d.bar_height)))
    mirror = bool(rng.uniform() < d.swap_sides)
    targets = {}
    for name in sorted(base.targets):
        t = base.targets[name]
        dy = t.position[1] - base.bridge.position[1]
        jx, jy = rng.uniform(-d.target_shift, d.target_shift, 2)
        targets[name] = TargetSpec(position=(float(t.position[0] + sx + jx), float(by + (-dy if mirror else dy) + jy)),
                                   height=t.height, size=t.size)
    render = RenderSpec(brightness=float(rng.uniform(*d.brightness)), noise=float(rng.uniform(*d.noise)))
    return Scenario(seed=int(rng.integers(0, 2**31 - 1)), object=obj, bridge=bridge,
                    targets={n: targets[n] for n in base.targets}, demonstration=base.demonstration, render=render)


def draw_world(seed: int, index: int, dist: WorldDistribution = WorldDistribution(),
               base: Scenario | None = None) -> Scenario:
    """World `index` of campaign `seed`: a scenario every preset's demonstration can be played in."""
    from services.protocol.experiments import preset

    base = base or default()
    rng = np.random.default_rng([int(seed), int(index)])
    last = ""
    for _ in range(dist.tries):
        world = _draw(rng, base, dist)
        demos = {sc.demonstration: sc for name in ("train", *EXPERIMENTS) for sc in preset(name, world)}
        try:
            for sc in demos.values():
                check(sc)
        except ScenarioError as exc:
            last = str(exc)
            continue
        return world
    raise ScenarioError(f"world {index} of seed {seed}: no playable draw in {dist.tries} tries (last: {last})")


# ---------------------------------------------------------------- facts of one trial


def scene_error_cm(scene, scenario: Scenario) -> dict | None:
    """Vision's scene estimate against the truth (cm): object and bridge in x, y; the object's size (its
    worst extent); each target in x, y and surface height; the bar's underside; `max` over them; and
    whether the bar was seen (`bar_seen`) and wrongly so (`bar_wrong`, against the robot's bridge).
    None when there was no estimate."""
    if scene is None:
        return None
    from twin import layout

    err = {}
    if scene.object_position is not None:
        err["object"] = float(np.linalg.norm(np.subtract(scene.object_position[:2], scenario.object.position)))
    if getattr(scene, "object_size", None) is not None:
        err["object_size"] = float(np.abs(np.subtract(scene.object_size, scenario.object.size)).max())
    err["bridge"] = float(np.linalg.norm(np.subtract(scene.bridge_position[:2], scenario.bridge.position)))
    err["bar_height"] = abs(float(scene.bar_height) - scenario.bridge.bar_height)
    for name, t in scenario.targets.items():
        seen = scene.targets.get(name)
        if seen is not None:
            truth = [*t.position, layout.surface_height(scenario, name)]
            err[f"target_{name}"] = float(np.linalg.norm(np.subtract(seen[:3], truth)))
    out = {k: round(100.0 * v, 2) for k, v in err.items()}
    out["max"] = max(out.values())
    out["missing"] = sorted({"object", "object_size"} - set(err) | {f"target_{n}" for n in scenario.targets} - set(err))
    out["bar_seen"] = bool(getattr(scene, "bar", True))
    out["bar_wrong"] = out["bar_seen"] != bool(scenario.bridge.bar)  # the robot's bridge, seen before the act
    return out


def trial_facts(rec, vp=None) -> dict:
    """What one trial (services.protocol.trial.TrialRecord) and its via-point copy (ViaPointRecord or None)
    established, as JSON-able facts; the trial service returns them, the campaign classifies them."""
    demo = rec.scenario.demonstration
    report = rec.report()
    o = rec.outcome
    facts = {"experiment": rec.experiment,
             "demonstration": {"grip": demo.grip, "transport": demo.transport, "goal": demo.goal, "bar": demo.bar,
                               "occlusion": demo.occlusion},
             "observed": report["observed"], "decision": report["decision"],
             "plan": None if rec.plan is None else {"ok": rec.plan.ok, "reason": rec.plan.reason},
             "outcome": None if o is None else {"placed_at": o.placed_at, "collisions": o.collisions,
                                                "contacts": list(o.contacts)[:6], "upright": o.upright},
             "success": rec.success, "scene_error_cm": scene_error_cm(rec.observation.scene, rec.scenario),
             "wall_s": report["wall_s"]}
    if vp is not None:
        facts["viapoint"] = vp.facts()
    return facts


def classify(facts: dict, robot: str = "goal-directed") -> tuple[str | None, str]:
    """(class, reason) of one trial's failure; (None, "") for a success. See the module docstring."""
    if robot == "via-point":
        v = facts["viapoint"]
        if v["success"]:
            return None, ""
        return v["class"], v["why"]
    if facts["success"]:
        return None, ""
    demo, seen, d = facts["demonstration"], facts["observed"], facts["decision"]
    if seen["grip"] is None:
        return "perception", "the grasp was never classified"
    if seen["grip"] != demo["grip"]:
        return "perception", f"saw {seen['grip']} where the demonstrator used {demo['grip']}"
    for k in ("transport", "goal"):
        if seen[k] is not None and seen[k] != demo[k]:
            return "perception", f"saw {k} {seen[k]} where the demonstration was {demo[k]}"
    scene = facts.get("scene_error_cm")
    if scene is not None and scene.get("bar_wrong"):
        seen = scene["bar_seen"]
        return "perception", f"saw the bar {'there' if seen else 'missing'} where it was {'missing' if seen else 'there'}"
    if scene is not None and scene["max"] > SCENE_TOLERANCE_CM:
        worst = max((k for k in scene if k not in ("max", "missing", "bar_seen", "bar_wrong")), key=lambda k: scene[k])
        return "perception", f"scene estimate off by {scene['max']:.1f} cm ({worst})"
    if d["goal"] is None:
        return "decision", "no complete decision"
    if d["goal"] != demo["goal"]:
        return "decision", f"decided goal {d['goal']} where the demonstrated goal was {demo['goal']}"
    plan = facts["plan"]
    if plan is not None and not plan["ok"]:
        if (d["grip"], d["transport"]) != GOAL_ACT[demo["goal"]]:
            return "decision", f"decided {d['grip']}+{d['transport']} for {demo['goal']}: {plan['reason']}"
        return "plan", plan["reason"]
    o = facts["outcome"]
    if o is None:
        return "plan", "nothing was executed"
    if o["collisions"]:
        return "physics", f"{o['collisions']} collisions: {', '.join(o['contacts'][:3])}"
    return "physics", f"the object came to rest {'on ' + o['placed_at'] if o['placed_at'] else 'on no target'}" + \
        ("" if o["upright"] else ", tipped over")


def untrained(facts: dict, training: list[dict]) -> tuple[str, str] | None:
    """(class, reason) when the goal-directed robot's decision failure on the learned links goes back to
    this world's `train` (its goal-directed rows, in trial order): the train trial that demonstrated this
    trial's goal failed without a plan of the demonstrated act (no plan, or a plan of another decision),
    so the robot had no reward for that act and its links for that goal were never learned (MODEL.md:
    learning needs R(t) = 1; a plan that reaches the goal posture gives it even where the physics then
    fails, so such a train failure is not to blame). The failure then takes that train trial's class, with its
    reason; None where training is not to blame (every train trial succeeded, or the failure is not a
    decision's)."""
    cls, _ = classify(facts)
    if cls != "decision":
        return None
    goal = facts["demonstration"]["goal"]
    for k, r in enumerate(training):
        f = r["facts"]
        d = f["demonstration"]
        rewarded = (f["plan"] is not None and f["plan"]["ok"] and f["decision"]["goal"] == d["goal"]
                    and (f["decision"]["grip"], f["decision"]["transport"]) == (d["grip"], d["transport"]))
        if not r["success"] and d["goal"] == goal and not rewarded:
            return r["class"] or "decision", (f"the links for {goal} were not learned: train trial {k + 1} "
                                              f"({d['grip']}+{d['transport']} to {goal}) failed: {r['reason']}")
    return None


def attribute_training(lines: list[dict], log_lines: list[dict]) -> list[dict]:
    """`lines` (experiment rows) with each goal-directed decision failure that goes back to its world's
    training (`untrained`, from the train rows among `log_lines`, the last of each trial) re-classified;
    the row's own verdict is kept as `own_class` / `own_reason`."""
    train: dict[int, dict[int, dict]] = {}
    for r in log_lines:
        if r.get("experiment") == "train" and r.get("robot") == "goal-directed":
            train.setdefault(r["world"], {})[r.get("trial", 0)] = r
    out = []
    for r in lines:
        got = None
        if r["robot"] == "goal-directed" and not r["success"] and r["class"] != "infeasible":
            got = untrained(r["facts"], [t for _, t in sorted(train.get(r["world"], {}).items())])
        out.append(r if got is None else {**r, "class": got[0], "reason": got[1], "own_class": r["class"],
                                          "own_reason": r["reason"]})
    return out


def rows(world: int, facts: dict, feasible: dict, cell: str) -> list[dict]:
    """The log lines of one trial: the goal-directed robot's and, when copied, the via-point imitator's;
    `feasible` maps the demonstrated goal to {"ok", "reason"} (full knowledge's verdict)."""
    base = {"world": world, "experiment": facts["experiment"], "cell": cell,
            "feasible": bool(feasible[facts["demonstration"]["goal"]]["ok"]),
            "scene_error_cm": (facts.get("scene_error_cm") or {}).get("max")}
    out = []
    for robot in ROBOTS:
        if robot == "via-point" and "viapoint" not in facts:
            continue
        cls, why = classify(facts, robot)
        success = facts["viapoint"]["success"] if robot == "via-point" else facts["success"]
        if not base["feasible"] and not success:
            cls, why = "infeasible", feasible[facts["demonstration"]["goal"]]["reason"]
        out.append({**base, "robot": robot, "success": bool(success), "class": cls, "reason": why,
                    "facts": facts if robot == "goal-directed" else facts["viapoint"]})
    return out


# ---------------------------------------------------------------- statistics


def wilson(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (scipy's binomtest); (nan, nan) for no trials."""
    if trials == 0:
        return math.nan, math.nan
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(trials)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def summarize(lines: list[dict]) -> dict:
    """Per experiment and robot: success, trials (feasible worlds only), rate, Wilson 95 % bounds, failures
    by class, infeasible worlds; plus the scene error over worlds (cm, p50/p95/max)."""
    table: dict = {}
    for exp in EXPERIMENTS:
        for robot in ROBOTS:
            mine = [r for r in lines if r["experiment"] == exp and r["robot"] == robot]
            if not mine:
                continue
            counted = [r for r in mine if r["feasible"]]
            k, n = sum(r["success"] for r in counted), len(counted)
            low, high = wilson(k, n)
            by_class = {c: sum(r["class"] == c for r in counted) for c in CLASSES}
            table.setdefault(exp, {})[robot] = {
                "success": k, "trials": n, "rate": round(k / n, 4) if n else None,
                "wilson_low": None if n == 0 else round(low, 4), "wilson_high": None if n == 0 else round(high, 4),
                "failures": by_class, "infeasible": len(mine) - n}
    per_world: dict[int, float] = {}
    for r in lines:
        if r.get("scene_error_cm") is not None:
            per_world[r["world"]] = max(per_world.get(r["world"], 0.0), r["scene_error_cm"])
    errs = np.array(sorted(per_world.values()))
    scene = {"worlds": len(errs), "per_world": {str(w): e for w, e in sorted(per_world.items())}}
    if len(errs):
        scene.update(p50=round(float(np.percentile(errs, 50)), 2), p95=round(float(np.percentile(errs, 95)), 2),
                     max=round(float(errs.max()), 2))
    return {"table": table, "scene_error_cm": scene,
            "worlds": len({r["world"] for r in lines}), "trials": len(lines)}


def failures(lines: list[dict]) -> list[dict]:
    """Every failure (and infeasible world) with its class and reason, in world order."""
    return [{k: r[k] for k in ("world", "experiment", "robot", "class", "reason", "cell")}
            for r in sorted(lines, key=lambda r: (r["world"], r["experiment"], r["robot"])) if not r["success"]]


# ---------------------------------------------------------------- the resumable log


class Log:
    """The campaign's JSON-lines file: one object per trial row, appended and flushed (fsync) as each
    trial ends, so a killed campaign loses at most the trial in flight. `header` (the first line) names
    the seed and the distribution; resuming with another seed is refused. A torn last line (a kill
    mid-write) is ignored and rewritten when that trial runs again."""

    def __init__(self, path: Path, seed: int, dist: WorldDistribution = WorldDistribution()):
        self.path = Path(path)
        self.header = {"kind": "campaign", "seed": int(seed), "distribution": vars(dist)}
        self.lines: list[dict] = []
        if self.path.exists():
            self._read()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._append([self.header])

    def _read(self) -> None:
        good, header = [], None
        with self.path.open("rb") as f:
            raw = f.read()
        for line in raw.split(b"\n"):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError:
                break  # torn by a kill: everything after it is lost and redone
            if header is None:
                header = obj
                continue
            good.append(obj)
        if header is None:
            self.path.unlink()
            self._append([self.header])
            return
        if header.get("seed") != self.header["seed"] or header.get("distribution") != json.loads(
                json.dumps(self.header["distribution"])):
            raise ValueError(f"{self.path}: a campaign with seed {header.get('seed')} and another distribution; "
                             f"use another --out to run seed {self.header['seed']}")
        self.lines = good
        # rewrite without the torn tail, so later appends start on a clean line
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text("".join(json.dumps(o) + "\n" for o in [header, *good]))
        os.replace(tmp, self.path)

    def _append(self, objs: list[dict]) -> None:
        with self.path.open("a") as f:
            f.write("".join(json.dumps(o) + "\n" for o in objs))
            f.flush()
            os.fsync(f.fileno())

    def done(self) -> set[tuple[int, str]]:
        """(world, experiment) pairs whose rows are all in (train counts as done once its 2 trials are)."""
        count: dict[tuple[int, str], set] = {}
        for r in self.lines:
            if r.get("kind") in ("world", "oracle"):
                continue
            count.setdefault((r["world"], r["experiment"]), set()).add((r["robot"], r.get("trial", 0)))
        need = {"train": {("goal-directed", 0), ("goal-directed", 1)}}
        full = {(r, 0) for r in ROBOTS}
        return {k for k, got in count.items() if need.get(k[1], full) <= got}

    def add(self, objs: list[dict]) -> None:
        self._append(objs)
        self.lines.extend(objs)

    def trial_lines(self) -> list[dict]:
        """The experiment rows (train's left out), the last one per (world, experiment, robot)."""
        last = {}
        for r in self.lines:
            if r.get("kind") not in ("world", "oracle") and r["experiment"] != "train":
                last[(r["world"], r["experiment"], r["robot"])] = r
        return list(last.values())
