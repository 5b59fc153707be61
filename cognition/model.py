"""The cognitive module of paper Fig. 2 as one object: inputs in, `step(duration)` in model time, decision out.

Inputs (all held until changed): STS evidence for grip (PG/FG) and transport (AT/BT) with a confidence;
the placed object seen at a goal (into PFC); the object colour (CUE); the task input (goals with heights and
probabilities), which preshapes PFC below u_TH and, through the learned links, the PF chains that achieve
each goal (the expectation of means); the reinforcement R(t) from covert planning, which opens a learning
window of Eq. 3 while R > 0 (u_bar is frozen when R rises: the relaxed state).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cognition.amari import check_bistable
from cognition.couplings import LearnedWeights, Term, fixed_terms, learned_gains, learned_weights
from cognition.engine import Engine
from cognition.errors import InputError
from cognition.layout import FIELDS, GRIPS, TRANSPORTS, Layout, gaussian
from cognition.params import ModelParams
from cognition.readout import Decision, Readout
from cognition.scales import effective
from cognition.weights_file import load_weights, save_weights


def cue_balance_per_site(p: ModelParams) -> float:
    """CouplingParams.cue_balance per PFC site: the uniform inhibition of the cue projection equals
    cue_balance times its excitation at a goal whose peak is the Amari bump width wide."""
    return p.couplings.cue_balance / check_bistable(p.fields).bump_width


@dataclass(frozen=True)
class Goal:
    """A possible goal of the task: its label, target height (m) and prior probability."""

    label: str
    height: float
    probability: float = 0.5


def _confidence(value: float, what: str) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0 or math.isnan(value):
        raise InputError(f"{what} confidence must be in [0, 1], got {value}")
    return value


class Model:
    """STS, PF, F5 (grip and transport sub-fields), PFC and CUE, coupled as in Fig. 2."""

    def __init__(self, params: ModelParams | None = None, dtype=np.float32):
        self.params = p = params or ModelParams()
        self.amari = check_bistable(p.fields)
        # the strengths that enter Eq. 1: every input and coupling relative to its field's own scales
        # (cognition.scales); p keeps the numbers as written
        self.effective = e = effective([p])[0]
        self.layout = Layout.from_params(p)
        self.engine = Engine(self.layout, p.fields, p.dt, p.noise, p.seed, dtype=dtype,
                             plain_fields=p.plain_fields)
        self.weights: dict[str, LearnedWeights] = learned_weights(self.layout.n, cue_balance_per_site(p))
        self._fixed = fixed_terms(self.layout, e.couplings)
        self._fixed_c = np.array([t.c for t in self._fixed])
        self.readout = Readout(self.layout, self._goal_sites)
        self.goals: tuple[Goal, ...] = ()
        self._grip: tuple[str | None, float] = (None, 0.0)
        self._transport: tuple[str | None, float] = (None, 0.0)
        self._placed: tuple[str | None, float] = (None, 0.0)
        self._cue: str | None = None
        self.r = 0.0
        self._learning = False
        self.goal_counts: dict[str, float] = {}
        self.steps = 0
        self._residual = 0.0
        self._rewire()

    def regime(self):
        """Whether these parameters keep a field bistable, measured (cognition.amari.regime): Amari's
        condition alone (checked at construction) misses a sigmoid field that ignites at rest or under the
        task input, or whose peak dies or spreads."""
        from cognition.amari import regime

        return regime(self.params)

    # --- time -----------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Model time in seconds."""
        return self.steps * self.params.dt

    def step(self, duration: float) -> Decision:
        """Advance model time by `duration` seconds in fixed dt steps (a remainder carries to the next call)."""
        duration = float(duration)
        if duration < 0 or math.isnan(duration):
            raise InputError(f"step duration must be >= 0 s, got {duration}")
        dt = self.params.dt
        total = self._residual + duration
        count = int(total / dt + 1e-9)
        self._residual = max(0.0, total - count * dt)
        refresh_steps = max(1, round(self.params.learning.refresh / dt))
        eng, readout = self.engine, self.readout
        while count > 0:
            chunk = count if not self._learning else min(count, refresh_steps)
            done = eng.step(chunk, stop_on_crossing=True)
            self.steps += done
            count -= done
            if eng.crossed or count == 0:
                readout.update(eng.u, self.steps * dt)
            if self._learning:
                self._advance_learning(done * dt)
        return self.readout.decision()

    def decision(self) -> Decision:
        return self.readout.decision()

    def fork(self):
        """A model in this one's exact state (fields, inputs, links, learning, noise generator, clock), whose
        future is this one's bit for bit, for looking ahead without touching this one. Not copy.deepcopy:
        the engine's work buffers are views of one another, which a deep copy would cut apart (its copy
        then integrates differently); here a fresh model keeps its own views and every array is copied
        into it in place."""
        other = type(self)(self.params, dtype=self.engine.dtype)  # a subclass (SequenceModel) forks as itself
        _copy_state(other, self, set())
        return other

    def reset_activity(self) -> None:
        """Between trials: every field back to rest, evidence, cue and R cleared; learning and task kept."""
        self.set_reinforcement(0.0)
        self.engine.reset()
        self.readout.reset()
        self._grip = self._transport = self._placed = (None, 0.0)
        self._cue = None
        self._update_inputs()

    # --- inputs ---------------------------------------------------------------------------------------
    def set_task(self, goals: Sequence[Goal]) -> None:
        """The task input: number, heights and probabilities of the goals (preshapes PFC below u_TH)."""
        goals = tuple(goals)
        labels = [g.label for g in goals]
        if len(set(labels)) != len(labels):
            raise InputError(f"goal labels must be unique, got {labels}")
        sites = []
        for g in goals:
            if not 0.0 <= float(g.probability) <= 1.0:
                raise InputError(f"goal {g.label!r}: probability must be in [0, 1], got {g.probability}")
            sites.append(self.layout.height_to_site(g.height))
        min_sep = 4.0 * self.params.fields.sigma_exc
        for i in range(len(sites)):
            for j in range(i):
                if abs(sites[i] - sites[j]) < min_sep:
                    raise InputError(f"goals {labels[j]!r} and {labels[i]!r} are closer than "
                                     f"{min_sep:g} PFC sites: PFC cannot tell them apart")
        self.goals = goals
        self._update_inputs()

    def remembered(self, goals: Sequence[Goal]) -> tuple[Goal, ...]:
        """The goals with the probabilities the task input memorized from experience (paper section 2:
        it holds the number, identity and probability of goals): p(g) = (n_g + 1) / (N + G), n_g the
        learning events whose decided goal was g, N their sum over these G goals. The +1 (Laplace's rule)
        makes a goal never seen as likely as the others before any experience and never impossible."""
        goals = tuple(goals)
        n = [float(self.goal_counts.get(g.label, 0.0)) for g in goals]
        total = sum(n) + len(goals)
        return tuple(Goal(g.label, g.height, (k + 1.0) / total) for g, k in zip(goals, n))

    def set_grip(self, label: str | None, confidence: float = 1.0) -> None:
        """STS evidence for the observed grip (PG or FG), or None when nothing is seen."""
        self._grip = self._evidence(label, confidence, GRIPS, "grip")
        self._update_inputs()

    def set_transport(self, label: str | None, confidence: float = 1.0) -> None:
        """STS evidence for the observed transport (AT or BT), or None."""
        self._transport = self._evidence(label, confidence, TRANSPORTS, "transport")
        self._update_inputs()

    def set_placed(self, label: str | None, confidence: float = 1.0) -> None:
        """Vision saw the object placed at the task goal `label` (input to PFC at its height), or None."""
        self._placed = self._evidence(label, confidence, tuple(g.label for g in self.goals), "placed goal")
        self._update_inputs()

    def set_cue(self, colour: str | None) -> None:
        """The object colour seen (input to CUE), or None."""
        if colour is not None and colour not in self.layout.colours:
            raise InputError(f"unknown colour {colour!r}; known: {self.layout.colours}")
        self._cue = colour
        self._update_inputs()

    def set_reinforcement(self, r: float) -> None:
        """R(t) from covert planning: 1 while planning toward the goal posture succeeds, else 0."""
        r = float(r)
        if not 0.0 <= r <= 1.0 or math.isnan(r):
            raise InputError(f"reinforcement must be in [0, 1], got {r}")
        if r > 0 and not self._learning:
            self._begin_window()
        elif r == 0 and self._learning:
            self._advance_learning(0.0)
            self._learning = False
            goal = self._reinforced_goal()
            if goal is not None:               # a reinforced outcome: one more experience of this goal
                self.goal_counts[goal] = self.goal_counts.get(goal, 0.0) + 1.0
            for w in self.weights.values():
                w.end_window(self.params.learning)
            self._rewire()
            self._update_inputs()
        self.r = r

    @staticmethod
    def _evidence(label, confidence, known, what) -> tuple[str | None, float]:
        if label is None:
            return (None, 0.0)
        if label not in known:
            raise InputError(f"unknown {what} {label!r}; known: {known}")
        return (label, _confidence(confidence, what))

    def external_input(self) -> np.ndarray:
        """The summed external input of every field, (fields, n)."""
        lay, ip, n = self.layout, self.effective.inputs, self.layout.n
        ext = np.zeros((len(FIELDS), n))
        floor = ip.evidence_floor

        def strength(conf: float) -> float:
            return floor + (1.0 - floor) * conf

        for field, (label, conf) in (("STS_G", self._grip), ("STS_T", self._transport)):
            if label is not None:
                ext[lay.row(field)] += ip.a_vis * strength(conf) * gaussian(n, lay.centre(field, label), ip.sigma)
        if self.goals:
            p_max = max(g.probability for g in self.goals) or 1.0
            for g in self.goals:
                ext[lay.row("PFC")] += (ip.a_task * g.probability / p_max
                                        * gaussian(n, lay.height_to_site(g.height), ip.sigma))
        if self.goals and ip.a_expect > 0:
            # the task's expectation of means: each goal's learned chains, through a(x, y) from its site,
            # normalised so the strongest learned chain gets a_expect (InputParams.a_expect says why)
            a = self.weights["PFC-PF"].dense()
            p_max = max(g.probability for g in self.goals) or 1.0
            chains = []
            for g in self.goals:
                site = gaussian(n, lay.height_to_site(g.height), ip.sigma)
                chains.append(g.probability / p_max * (a @ (site / site.sum())))
            strongest = max(float(np.max(c)) for c in chains)
            if strongest > 0:
                ext[lay.row("PF")] += ip.a_expect / strongest * np.sum(chains, axis=0)
        label, conf = self._placed
        if label is not None:
            height = next(g.height for g in self.goals if g.label == label)
            ext[lay.row("PFC")] += ip.a_goal * strength(conf) * gaussian(n, lay.height_to_site(height), ip.sigma)
        if self._cue is not None:
            ext[lay.row("CUE")] += ip.a_cue * gaussian(n, lay.centre("CUE", self._cue), ip.sigma)
        return ext

    def _update_inputs(self) -> None:
        self.engine.set_external(self.external_input())

    def _goal_sites(self) -> dict[str, float]:
        """The PFC site of every task goal."""
        return {g.label: self.layout.height_to_site(g.height) for g in self.goals}

    # --- learning (Eq. 3) -----------------------------------------------------------------------------
    def _terms(self) -> list[Term]:
        gains = learned_gains(self.effective.couplings)
        out = list(self._fixed)
        for name, w in self.weights.items():
            out += w.terms(*gains[name])
        return out

    def _rewire(self) -> None:
        self.engine.set_terms(self._terms())

    def _relaxed_f2(self) -> np.ndarray:
        """f2(u_bar) of every field for a learning window opening now: the relaxed state (Eq. 3). A hook:
        cognition.sequence.SequenceModel answers with the state latched when the reinforced act ended."""
        return self.engine.f2()

    def _reinforced_goal(self) -> str | None:
        """The goal a learning window that ends now was about (one more experience of it). A hook like
        _relaxed_f2: a sequence answers with the reinforced act's goal."""
        return self.readout.labels["goal"]

    def _begin_window(self) -> None:
        f2 = self._relaxed_f2()
        row = self.layout.row
        for w in self.weights.values():
            w.begin_window(f2[row(w.x_field)], f2[row(w.y_field)])
        self._learning = True
        self._rewire()

    def _advance_learning(self, duration: float) -> None:
        for w in self.weights.values():
            w.advance(self.r, duration, self.params.learning)
        self.engine.set_coefficients(self._coefficients())

    def _coefficients(self) -> np.ndarray:
        """The c of every term, in the order of _terms(), without building the terms."""
        gains = learned_gains(self.effective.couplings)
        parts = [self._fixed_c]
        for name, w in self.weights.items():
            gxy, gyx = gains[name]
            parts.append(gxy * w.c)
            if w.reciprocal:
                parts.append(gyx * w.c)
        return np.concatenate(parts)

    # --- telemetry and persistence ---------------------------------------------------------------------
    def inputs(self) -> dict[str, str | None]:
        """The labels currently driving the fields (None where nothing is seen)."""
        return {"grip": self._grip[0], "transport": self._transport[0], "placed": self._placed[0], "cue": self._cue}

    def snapshot(self) -> dict[str, np.ndarray]:
        """Activation u of every field (float64 copies), keyed by field name."""
        u = self.engine.u
        return {name: u[i] for i, name in enumerate(FIELDS)}

    def link_strength(self, name: str, x_site: float, y_site: float) -> float:
        """a(x, y) of a learned connection between site x of its x_field and site y of its y_field."""
        return float(self.weights[name].dense()[int(round(x_site)), int(round(y_site))])

    def save(self, path: str | os.PathLike):
        """The learned links and the memorized goal counts, to one file (cognition.weights_file)."""
        return save_weights(path, self.weights, self.goal_counts)

    def load(self, path: str | os.PathLike) -> None:
        if self._learning:
            raise InputError("cannot load weights during a learning window (R > 0)")
        self.goal_counts = load_weights(path, self.weights)
        self._rewire()
        self._update_inputs()


def _copy_state(dst, src, seen: set[int]) -> None:
    """Copy `src`'s attributes into `dst` (the same class): arrays in place (dst's views stay views),
    frozen dataclasses shared, objects and dicts of objects recursively, anything else deep-copied."""
    for name, value in vars(src).items():
        mine = getattr(dst, name, None)
        if value is mine:
            continue
        if isinstance(value, np.ndarray):
            if isinstance(mine, np.ndarray) and mine.shape == value.shape and mine.dtype == value.dtype:
                np.copyto(mine, value)
            else:
                setattr(dst, name, value.copy(order="K"))  # keep the layout (the engine's A is column-major)
        elif dataclasses.is_dataclass(value) and not isinstance(value, type) and value.__dataclass_params__.frozen:
            setattr(dst, name, value)  # immutable
        elif isinstance(value, dict) and isinstance(mine, dict) and mine.keys() == value.keys():
            for key, item in value.items():
                if hasattr(item, "__dict__") and type(mine[key]) is type(item):
                    _copy_state(mine[key], item, seen)
                elif isinstance(item, np.ndarray) and isinstance(mine[key], np.ndarray) and mine[key].shape == item.shape:
                    np.copyto(mine[key], item)
                else:
                    mine[key] = copy.deepcopy(item)
        elif hasattr(value, "__dict__") and type(mine) is type(value) and not isinstance(value, type) \
                and id(value) not in seen:
            seen.add(id(value))
            _copy_state(mine, value, seen)
        else:
            setattr(dst, name, copy.deepcopy(value))
