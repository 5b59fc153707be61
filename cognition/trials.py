"""Trial input schedules in model time for the paper's experiments (section 4), and a runner.

One trial (model time from the trial's start, in s; TrialTiming):
    0.00  task input on (the goals' heights and probabilities) and the object colour seen: preshaping
    0.30  the grasp is seen: grip evidence into STS until 0.80
    0.80  the transport is seen until 1.30 (absent when occluded)
    1.30  the object is seen placed at its goal until 1.80 (absent when occluded)
    2.20  covert planning reports R: R(t) = 1 for 0.50 s when the planned decision reaches the goal
The evidence arrives in the order a demonstration shows it: grasp first, transport next, the placed object
last. Experiment 3 (goal override) is staged as the paper's race between goal and means: the placed object
is seen while the grasp is still being processed (goal evidence from 0.30, `goal_with_grasp`), and the goal,
processed faster because PFC is preshaped, biases PF through the learned links before STS wins. Seen at
its usual time (1.30) instead, the goal displaces the goal and chain already inferred from the grasp
(tests/cognition/test_experiments.py), so the override also holds with evidence in demonstration order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cognition.model import Goal, Model
from cognition.readout import Decision

DEFAULT_GOALS = (Goal("high", 0.12, 0.5), Goal("low", 0.0, 0.5))


@dataclass(frozen=True)
class TrialTiming:
    """When each piece of evidence is on, in model seconds from the trial's start."""

    grasp: tuple[float, float] = (0.30, 0.80)
    transport: tuple[float, float] = (0.80, 1.30)
    placed: tuple[float, float] = (1.30, 1.80)
    planning: float = 2.20
    learning: float = 0.50


@dataclass(frozen=True)
class Trial:
    """One observed demonstration: labels seen (None where occluded) and the planner's verdict."""

    grip: str | None = None
    transport: str | None = None
    placed: str | None = None
    colour: str | None = "red"
    goals: tuple[Goal, ...] = DEFAULT_GOALS
    goal_with_grasp: bool = False
    memorized: bool = True             # the task input's probabilities from experience (Model.remembered)
    timing: TrialTiming = field(default_factory=TrialTiming)


Planner = Callable[[Decision], float]


def always(r: float) -> Planner:
    """A stand-in planner that reports the same R for every decision."""
    return lambda decision: r


@dataclass
class TrialResult:
    decision: Decision                  # at the end of observation (before learning), times from trial start
    times: np.ndarray                   # model times of the recorded snapshots (s, from trial start)
    history: np.ndarray                 # (samples, fields, n) activations
    reinforcement: float


def _events(trial: Trial) -> list[tuple[float, str, object]]:
    tm = trial.timing
    ev: list[tuple[float, str, object]] = []
    if trial.grip is not None:
        ev += [(tm.grasp[0], "grip", trial.grip), (tm.grasp[1], "grip", None)]
    if trial.transport is not None:
        ev += [(tm.transport[0], "transport", trial.transport), (tm.transport[1], "transport", None)]
    if trial.placed is not None:
        start, end = (tm.grasp[0], tm.placed[1]) if trial.goal_with_grasp else tm.placed
        ev += [(start, "placed", trial.placed), (end, "placed", None)]
    return sorted(ev, key=lambda e: e[0])


def run_trial(model: Model, trial: Trial, planner: Planner | None = None,
              record_every: float = 0.01) -> TrialResult:
    """Reset activity, present the trial's evidence on schedule, then (with a planner) reinforce."""
    model.reset_activity()
    model.set_task(model.remembered(trial.goals) if trial.memorized else trial.goals)
    model.set_cue(trial.colour)
    t0 = model.t
    times, history = [], []
    setters = {"grip": model.set_grip, "transport": model.set_transport, "placed": model.set_placed}

    def advance_to(t_rel: float) -> None:
        while model.t - t0 < t_rel - 1e-9:
            model.step(min(record_every, t_rel - (model.t - t0)))
            times.append(model.t - t0)
            history.append(model.engine.u.astype(np.float32))

    for t_ev, what, value in _events(trial):
        advance_to(t_ev)
        setters[what](value)
    advance_to(trial.timing.planning)
    decision = model.decision().shifted(-t0)
    r = float(planner(decision)) if planner is not None and decision.complete else 0.0
    if r > 0:
        model.set_reinforcement(r)
        advance_to(trial.timing.planning + trial.timing.learning)
        model.set_reinforcement(0.0)
    return TrialResult(decision, np.array(times), np.array(history), r)


def train(model: Model, repetitions: int = 1, colours: tuple[str, str] = ("red", "red")) -> list[TrialResult]:
    """The demonstrations that establish the learned links: PG + AT to high, FG + BT to low, R = 1."""
    results = []
    for _ in range(repetitions):
        results.append(run_trial(model, Trial("PG", "AT", "high", colour=colours[0]), always(1.0)))
        results.append(run_trial(model, Trial("FG", "BT", "low", colour=colours[1]), always(1.0)))
    return results


EXPERIMENTS = {
    "copy-means": Trial("PG", "AT", "high"),
    "infer-goal": Trial("FG", None, None),
    "goal-override": Trial("FG", None, "high", goal_with_grasp=True),
}
