"""The experiments of the paper as presets of one scenario's [demonstration], and how to play one.

A scenario's own [demonstration] is what `mirrorfield trial --scenario FILE` plays as written
(`run_demonstration`). Each named experiment of the paper (section 4) is a preset: it sets only the
scenario's [demonstration] table, and the links cognition starts from, and keeps the rest (positions,
sizes, heights, colours, render, seed):

    train          PG + AT to high, then FG + BT to low, full view; starts naive, persists the links
    copy-means     PG + AT to high, full view; naive (how a link is first learned; not persisted)
    infer-goal     FG + BT to low, occluded after the grasp; the links of the last `train`
    infer-goal-pg  its mirror: PG + AT to high, occluded after the grasp (the precision grip seen, then
                   hidden); the links of `train`
    goal-override  FG to high with the bar removed for the human (not for the robot); the links of `train`
    cue-inference  naive: red object PG + AT to high and blue object FG + BT to low, three times each (the
                   colour becomes predictive: cognition.sweep.CUE_REPETITIONS), then a red and a blue
                   object demonstrated occluded after the grasp; the colour decides the goal from the
                   scene on (a demonstration may set `color`, the object's colour, besides its own keys)

    sequence-train  issue 16: two objects (red and blue side by side, `sequence_world`), the sequence
                   red PG + AT to high then blue FG + BT to low shown in full, SEQUENCE_REPETITIONS
                   times; naive (the order and the link from act 0's goal to act 1 are learned)
    sequence-infer  sequence-train's trials, then the sequence with act 0 in full and act 1's grasp seen
                   (the rest hidden): the robot completes both acts from the learned order and goals
    sequence-order  sequence-train's trials, then sequence-infer's test with the objects' positions
                   swapped: the learned order is by object (red first), not by position
A sequence preset's trial is a dict with `acts` (each act's keys, `object` its colour) and `swap` (the
objects' positions exchanged); services/protocol/sequence.py runs each such trial.

A trial on the links of `train` (`links="trained"`, every preset but train and copy-means) runs `train`
first (saying so on stderr) when cognition has no links persisted for this cell (error kind NoLinks).
Links that exist but cannot be read (kind UnreadableLinks) stop the experiment with that error instead:
retraining would overwrite them, which only `train` with `overwrite=True` (`mirrorfield experiment train
--overwrite-links`) does.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace

from services.protocol.trial import NoLinks
from twin.scenario import ActSpec, ObjectSpec, Scenario, check, default, load, loads

LINKS = {"naive": "naive", "trained": "links", "keep": "keep"}  # CLI --links -> TrialStart.weights


@dataclass(frozen=True)
class Experiment:
    name: str
    demonstrations: tuple[dict, ...]  # DemonstrationSpec changes, one trial each
    weights: str  # the links cognition starts from: naive | links
    persist: bool  # save the links learned (only train)
    paper: str


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("train", (dict(grip="PG", transport="AT", goal="high", bar=True, occlusion="none"),
                         dict(grip="FG", transport="BT", goal="low", bar=True, occlusion="none")),
               "naive", True, "the demonstrations that establish the learned links"),
    Experiment("copy-means", (dict(grip="PG", transport="AT", goal="high", bar=True, occlusion="none"),),
               "naive", False, "experiment 1: copying the means (Fig. 4)"),
    Experiment("infer-goal", (dict(grip="FG", transport="BT", goal="low", bar=True, occlusion="after-grasp"),),
               "links", False, "experiment 2: discerning motor intention (Fig. 5)"),
    Experiment("infer-goal-pg", (dict(grip="PG", transport="AT", goal="high", bar=True, occlusion="after-grasp"),),
               "links", False, "experiment 2 mirrored: the precision grip seen, then hidden"),
    Experiment("goal-override", (dict(grip="FG", transport="AT", goal="high", bar=False, occlusion="none"),),
               "links", False, "experiment 3: goal-directed imitation (Fig. 6)"),
    Experiment("cue-inference",
               (dict(grip="PG", transport="AT", goal="high", bar=True, occlusion="none", color="red"),
                dict(grip="FG", transport="BT", goal="low", bar=True, occlusion="none", color="blue")) * 3
               + (dict(grip="PG", transport="AT", goal="high", bar=True, occlusion="after-grasp", color="red"),
                  dict(grip="FG", transport="BT", goal="low", bar=True, occlusion="after-grasp", color="blue")),
               "naive", False, "the object cue learned and used (paper section 5; issue 12)"),
)}
SEQUENCE_REPETITIONS = 2  # sequence-train's demonstrations: the order needs the sequence seen more than once
# (the predictive rule pairs act 0's trace with act 1's activity once per showing; cognition/sequence*.py)
SEQUENCE = ({"object": "red", "grip": "PG", "transport": "AT", "goal": "high", "occlusion": "none"},
            {"object": "blue", "grip": "FG", "transport": "BT", "goal": "low", "occlusion": "none"})
SEQUENCE_HIDDEN = (SEQUENCE[0], dict(SEQUENCE[1], occlusion="after-grasp"))  # act 1's grasp seen, then hidden
_TRAIN_SEQUENCE = (dict(acts=SEQUENCE, swap=False),) * SEQUENCE_REPETITIONS
EXPERIMENTS.update({e.name: e for e in (
    Experiment("sequence-train", _TRAIN_SEQUENCE, "naive", False,
               "the paper's next step: a sequence of two grasp-and-place acts learned (issue 16)"),
    Experiment("sequence-infer", _TRAIN_SEQUENCE + (dict(acts=SEQUENCE_HIDDEN, swap=False),), "naive", False,
               "the sequence completed from act 0 and act 1's grasp (issue 16)"),
    Experiment("sequence-order", _TRAIN_SEQUENCE + (dict(acts=SEQUENCE_HIDDEN, swap=True),), "naive", False,
               "the learned order kept by object with the objects' positions swapped (issue 16)"),
)})
SEQUENCE_OFFSET = 0.07  # m along y: red and blue stand this far either side of the scenario's object position
PROTOCOL = ("train", "copy-means", "infer-goal", "goal-override")  # the paper's protocol (mirrorfield demo)


def scenario_from(text_or_path: str | None, seed: int | None, *, is_path: bool = False) -> Scenario:
    """The scenario of a file (or TOML text), else the embedded default; `seed` overrides its seed."""
    if not text_or_path:
        s = default()
    else:
        s = load(text_or_path) if is_path else loads(text_or_path)
    return s if seed is None else replace(s, seed=int(seed))


def sequence_world(scenario: Scenario, swap: bool = False) -> Scenario:
    """The two objects of the sequence presets: the scenario's red and blue objects where a file puts
    them (`[[objects]]`), else red SEQUENCE_OFFSET to the right (-y) of the scenario's object position and
    blue as far to its left, both of the object's size; `swap` exchanges their positions.

    Why red on the right: in this order (red PG + AT to high first) both chained acts run without a
    contact in the twin (red at y = -0.07 / -0.09 m, blue at +0.07 / +0.06 m: 0 collisions measured); blue
    on the right leaves the robot's thumb brushing the red object it just released and the bar on the
    way back over the bridge (2 contacts measured), which is what sequence-order's swap asks for."""
    colours = {o.color: o for o in scenario.objects}
    if {"red", "blue"} <= set(colours):
        red, blue = colours["red"], colours["blue"]
    else:
        x, y = scenario.object.position
        red = ObjectSpec(position=(x, y - SEQUENCE_OFFSET), size=scenario.object.size, color="red")
        blue = ObjectSpec(position=(x, y + SEQUENCE_OFFSET), size=scenario.object.size, color="blue")
    if swap:
        red, blue = replace(red, position=blue.position), replace(blue, position=red.position)
    rest = tuple(o for o in scenario.objects if o.color not in ("red", "blue") and {"red", "blue"} <= set(colours))
    return replace(scenario, object=red, others=(blue, *rest), acts=())


def preset(name: str, scenario: Scenario) -> list[Scenario]:
    """The scenarios experiment `name` plays, one per trial (ValueError for an unknown name)."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; expected one of {', '.join(EXPERIMENTS)}")
    out = []
    for demo in EXPERIMENTS[name].demonstrations:
        demo = dict(demo)
        if "acts" in demo:  # a sequence (issue 16)
            world = sequence_world(scenario, demo["swap"])
            out.append(world.with_acts([ActSpec(**a) for a in demo["acts"]], bar=True))
            continue
        color = demo.pop("color", None)  # a preset may set the object's colour (the cue of cue-inference)
        world = scenario if color is None else replace(scenario, object=replace(scenario.object, color=color))
        out.append(world.with_demonstration(**demo))
    return out


async def run_demonstration(trial, scenario: Scenario, links: str = "keep", *, name: str = "trial",
                            persist: bool = False, execute: bool = True, say=None, overwrite: bool = False):
    """Play `scenario`'s own [demonstration] as written, one trial with `trial` (services.protocol.trial.
    Trial); cognition starts from `links` (naive | trained | keep). The scenario is checked first
    (twin.scenario.check: ScenarioError when the demonstrator cannot play it). Returns the TrialRecord.
    `overwrite`: a persisting trial may replace an unreadable links file."""
    if links not in LINKS:
        raise ValueError(f"links: expected one of {', '.join(LINKS)}, got {links!r}")
    check(scenario)
    say = say or (lambda text: print(text, file=sys.stderr))
    try:
        return await trial.run(name, scenario, LINKS[links], persist, execute, overwrite=overwrite)
    except NoLinks:  # the kind, not where it came from: an unreadable file (UnreadableLinks) propagates
        say(f"{name}: no links persisted by train for this cell; running train first")
        await run_experiment(trial, "train", scenario, execute=execute, say=say)
        return await trial.run(name, scenario, LINKS[links], persist, execute)


async def run_experiment(trial, name: str, scenario: Scenario, *, execute: bool = True, say=None,
                         overwrite: bool = False) -> list:
    """Run experiment `name` with `trial` (services.protocol.trial.Trial); the TrialRecords, the experiment's last.
    `overwrite`: a persisting experiment (train) may replace an unreadable links file."""
    scenarios = preset(name, scenario)
    exp = EXPERIMENTS[name]
    links = {v: k for k, v in LINKS.items()}
    records = []
    for i, sc in enumerate(scenarios):
        weights = exp.weights if i == 0 else "keep"
        records.append(await run_demonstration(trial, sc, links[weights], name=name, persist=exp.persist,
                                               execute=execute, say=say, overwrite=overwrite and exp.persist))
    return records
