"""Progress of a protocol run on stderr: each trial's phases as the trial announces them (trial/events),
the twin's share of a demonstration or an execution done (twin/progress), and an ETA.

    [train 1/2] start: PG+AT to high, bar for the human on, occlusion none; links naive (ETA 21 s)
    [train 1/2] demonstration 50% (ETA 17 s)
    [train 1/2] decision: high PG+AT (ETA 14 s)

The ETA is the wall time the phases still ahead usually take (PHASE_S), scaled by how this run's finished
phases compared with those numbers, plus what remains of the phase under way: from the twin's progress
fraction while it plays or executes, else the phase's usual time less what it has taken so far.
`Progress` is pure bookkeeping (tested with a fake clock); `watch` connects it to the bus.
"""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

# Wall seconds a trial's phases take on the 2-core development machine (`mirrorfield demo`: ~11 s a trial,
# unpaced): staging the scene, the demonstration until the decision settles, covert planning, execution.
PHASE_S = {"stage": 1.5, "demonstration": 5.5, "plan": 1.0, "execute": 3.5}
PHASES = tuple(PHASE_S)
# trial/events phase -> the phase it begins (services/protocol/trial.py announces them in this order;
# "result" ends a trial, and the next one's staging begins)
BEGINS = {"start": "demonstration", "decision": "plan", "planned": "execute", "result": "stage"}
STEP = 0.25  # print the twin's progress in quarters (a line per step, readable in a log file)


@dataclass
class Progress:
    """Where an experiment of `trials` trials stands; `clock` is wall time (s)."""

    experiment: str
    trials: int
    clock: Callable[[], float] = time.monotonic
    trial: int = 0  # trials started
    phase: str = "stage"
    began: float = 0.0  # wall time the current phase began
    done_s: float = 0.0  # wall seconds the finished phases took
    done_usual_s: float = 0.0  # ... and what PHASE_S says they take
    fraction: float | None = None  # the twin's progress in the current phase
    _shown: float = 0.0

    def __post_init__(self) -> None:
        self.began = self.clock()

    @property
    def current(self) -> int:
        """The trial under way (1-based; while staging, the one being staged)."""
        return min(self.trial + (self.phase == "stage"), self.trials)

    @property
    def speed(self) -> float:
        """How much slower (>1) or faster than PHASE_S this run goes (1 until a phase has finished; at least
        0.1, so a phase that ended at once does not promise the rest in no time)."""
        return max(self.done_s / self.done_usual_s, 0.1) if self.done_usual_s > 0 else 1.0

    def eta(self) -> float:
        """Wall seconds until the experiment's last trial ends."""
        if self.phase == "stage" and self.trial >= self.trials:
            return 0.0
        spent = self.clock() - self.began
        if self.fraction is not None and self.fraction > 0.05:
            now = spent * (1.0 - self.fraction) / self.fraction
        else:
            now = max(PHASE_S[self.phase] * self.speed - spent, 0.0)
        later = sum(PHASE_S[p] for p in PHASES[PHASES.index(self.phase) + 1:])
        later += max(self.trials - self.current, 0) * sum(PHASE_S.values())
        return now + later * self.speed

    def line(self, text: str) -> str:
        return f"[{self.experiment} {self.current}/{self.trials}] {text} (ETA {self.eta():.0f} s)"

    def _enter(self, phase: str) -> None:
        now = self.clock()
        self.done_s += now - self.began
        self.done_usual_s += PHASE_S[self.phase]
        self.phase, self.began, self.fraction, self._shown = phase, now, None, 0.0

    def on_event(self, phase: str, text: str) -> str:
        """A TrialEvent of this experiment: the line to show."""
        nxt = BEGINS.get(phase)
        if phase == "start":
            self.trial += 1
        if nxt is not None and (nxt != "execute" or self.phase == "plan"):  # later "planned" lines: R(t)
            self._enter(nxt)
        return self.line(f"{phase}: {text}")

    def on_progress(self, activity: str, fraction: float) -> str | None:
        """The twin's progress in a demonstration or execution: a line each STEP of it."""
        if (activity, self.phase) not in (("demonstration", "demonstration"), ("execution", "execute")):
            return None
        self.fraction = min(max(float(fraction), 0.0), 1.0)
        step = STEP * int(self.fraction / STEP + 1e-9)
        if step <= self._shown:
            return None
        self._shown = step
        return self.line(f"{activity} {100 * step:.0f}%")


def trials_of(experiment: str) -> int:
    """How many trials experiment `experiment` runs (services/protocol/experiments.py)."""
    from services.protocol.experiments import EXPERIMENTS

    exp = EXPERIMENTS.get(experiment)
    return len(exp.demonstrations) if exp is not None else 1


async def watch(bus, experiment: str, say: Callable[[str], None] | None = None) -> None:
    """Show the progress of `experiment` from the trial's events and the twin's progress until cancelled."""
    progress = Progress(experiment, trials_of(experiment))
    from bus.inbox import Latest, Queue
    from bus.messages import Progress as TwinProgress
    from bus.messages import TrialEvent

    say = say or (lambda line: print(line, file=sys.stderr, flush=True))
    keys = bus.keys

    async def events():
        nonlocal progress
        async for ev in bus.subscribe(keys.trial_events, TrialEvent, Queue(1000)):
            if ev.experiment != progress.experiment:  # e.g. `train`, run first when cognition has no links
                progress = Progress(ev.experiment, trials_of(ev.experiment), progress.clock)
            say(progress.on_event(ev.phase, ev.text))

    async def twin():
        async for p in bus.subscribe(keys.twin_progress, TwinProgress, Latest()):
            line = progress.on_progress(p.activity, p.progress)
            if line:
                say(line)

    async with asyncio.TaskGroup() as tg:
        tg.create_task(events())
        tg.create_task(twin())
