"""The progress of a protocol run: each phase a line, the twin's progress in quarters, and an ETA that
follows the run's own pace (services/commands/progress.py, with a fake clock)."""

import re

import pytest

from services.commands.progress import PHASE_S, Progress

TRIAL_S = sum(PHASE_S.values())


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def eta(line: str) -> float:
    return float(re.search(r"\(ETA (\d+) s\)$", line).group(1))


def run_trial(p: Progress, clock: Clock, scale: float = 1.0) -> list[str]:
    """One trial whose phases each take `scale` times their usual time."""
    lines = []
    clock.t += PHASE_S["stage"] * scale
    lines.append(p.on_event("start", "PG+AT to high"))
    lines.append(p.on_event("demonstration", "playing"))
    for f in (0.3, 0.6, 1.0):
        clock.t += PHASE_S["demonstration"] * scale / 3
        lines.append(p.on_progress("demonstration", f))
    lines.append(p.on_event("decision", "high PG+AT"))
    clock.t += PHASE_S["plan"] * scale
    lines.append(p.on_event("planned", "ok"))
    lines.append(p.on_event("planned", "R = 1 at t = 6.00 s"))  # a second "planned" line does not start a phase
    clock.t += PHASE_S["execute"] * scale
    lines.append(p.on_event("executed", "placed at high, 0 collisions"))
    lines.append(p.on_event("result", "placed at high"))
    return [line for line in lines if line]


def test_at_the_usual_pace_the_eta_counts_down_to_zero():
    clock = Clock()
    p = Progress("train", 2, clock)
    assert p.eta() == pytest.approx(2 * TRIAL_S)
    lines = run_trial(p, clock)
    assert lines[0].startswith("[train 1/2] start: PG+AT to high")
    assert eta(lines[0]) == pytest.approx(2 * TRIAL_S - PHASE_S["stage"], abs=0.5)
    assert lines[-1].startswith("[train 2/2] result")  # staging of the next trial begins
    assert eta(lines[-1]) == pytest.approx(TRIAL_S, abs=0.5)
    lines += run_trial(p, clock)
    etas = [eta(line) for line in lines]
    assert all(b <= a + 1 for a, b in zip(etas, etas[1:])) and etas[-1] == 0  # whole seconds, rounded


def test_a_slower_run_scales_the_eta_of_what_is_ahead():
    clock = Clock()
    p = Progress("train", 2, clock)
    lines = run_trial(p, clock, scale=3.0)
    assert p.speed == pytest.approx(3.0)
    assert eta(lines[-1]) == pytest.approx(3 * TRIAL_S, abs=0.5)


def test_twin_progress_prints_each_quarter_once_and_only_in_its_phase():
    clock = Clock()
    p = Progress("infer-goal", 1, clock)
    assert p.on_progress("demonstration", 0.5) is None  # still staging
    clock.t += PHASE_S["stage"]
    p.on_event("start", "FG+BT to low")
    shown = [p.on_progress("demonstration", f) for f in (0.1, 0.26, 0.3, 0.55, 0.99, 1.0)]
    assert [s.split("] ")[1].split(" (")[0] for s in shown if s] == [
        "demonstration 25%", "demonstration 50%", "demonstration 75%", "demonstration 100%"]
    assert p.on_progress("execution", 0.5) is None  # the robot's act is not this phase
    clock.t += 2.0  # the demonstration began at the start event
    p.on_progress("demonstration", 0.5)
    # Half the demonstration took 2 s: 2 s more for it, then the usual plan and execute.
    assert p.eta() == pytest.approx(2.0 + PHASE_S["plan"] + PHASE_S["execute"])
