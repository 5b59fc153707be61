"""Sequences of grasp-and-place acts (paper section 5, MODEL.md section 7): transient primitives and learned order.

The paper closes with the step it was testing next, "a sequence composed of two grasping and placing
behaviors", which needs two changes in the dynamics and nothing else in the architecture. `SequenceModel`
is the Model of paper Fig. 2 with both:

1. Forgetting (transient representations). Eq. 1 gains an inhibitory trace a(x, t) per site:

       tau du/dt = [Eq. 1] - a(x, t),     tau_a da/dt = -a + k_a rho(t) m(x)

   m(x) is f2(u(x)) of every field latched when the act is done, rho(t) = 1 for `release` seconds after
   that (else 0). "Done" is what the robot knows: `settle` seconds after the act's object is first seen
   placed at a goal, the next object grasped (vision opens act k + 1: `set_act`), or its covert plan
   reinforced (the end of its learning window: the robot has planned the act and turns to the next;
   this is what ends an act whose placement was hidden). So a self-sustained peak persists while its
   act runs (rho = 0: Eq. 1 unchanged, the bistable regime keeps it) and is destabilised once its act
   is done; two primitives of the same category (the two grasps) then never compete across the parts
   of the sequence. The done act's evidence is history: its inputs are removed. Without the trace
   (k_a = 0) the first act's peaks hold PF and F5 against the second act's evidence (tested).
   A sequence of which nothing is seen is not decided: nothing precedes act 0 to predict it.
2. Order (predictive Hebbian learning). The pre-synaptic trace of the act just done,

       e(x, t) = m(x) exp(-(t - t_done) / tau_e)     (the act's representation at its done signal),

   drives the fields of the next act through learned links b_F(x, y) within PF (chain of act k -> chain
   of act k + 1), PFC (goal -> next goal) and CUE (object colour -> next object: the order is learned by
   object identity, never by position): S_F(x) = g_F sum_y b_F(x, y) e_F(y). b_F follows Eq. 3 with the
   trace as the pre-synaptic factor,

       tau_s db(x, y)/dt = R(t) (-b + eta f2(u_bar_{k+1}(x)) e_bar_k(y)),

   e_bar_k the trace at the onset of act k + 1 (so the pre-synaptic activity precedes the post-synaptic
   one, the causal half of Dayan & Abbott's temporally asymmetric rule: act k + 1 never precedes act k,
   so the acausal, depressing half never pairs them), u_bar_{k+1} act k + 1's relaxed state (latched at
   its done signal). R(t) gates it exactly as Eq. 3 gates PFC <-> PF: a sequence whose planning fails is
   not learned. The pre-synaptic pattern is stored with unit mass, so g_F is the input one learned pairing
   (c ~ 1, LearningParams.eta) gives at a full trace.

Every learning window belongs to one act (`set_reinforcement(r, act)`): the single-act links (PFC <-> PF,
CUE -> PFC) learn from that act's relaxed state (Model._relaxed_f2), the sequence links from the trace
before it. Each act's decision is read from the fields: the current act from the live readout, counting
only peaks that formed after the act began (a dying peak of the act before is never the next act's);
a done act keeps the decision it had when done. With `acts == 1` (every single-act experiment) nothing
here runs: the model is Model, step for step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cognition.couplings import LearnedWeights
from cognition.errors import InputError
from cognition.layout import FIELDS
from cognition.model import Model
from cognition.params import UNIT, ModelParams
from cognition.readout import Decision
from cognition.weights_file import load_sequence_weights, load_weights, save_weights

SEQUENCE_FIELDS = ("PF", "PFC", "CUE")
"""The fields whose order is learned: the chain (means), the goal and the object of each act."""


@dataclass(frozen=True)
class SequenceParams:
    """The numbers of forgetting and order (the paper gives none; each is chosen for a behaviour the tests pin).

    tau_a: 0.2 s = 10 tau (tau_a >> tau): the trace is slow against the field, so it acts as a sustained
        inhibition on the done act's sites, not as a second fast field; and short against an act
        (~1.5 s), so a population the next act needs again (two precision grips) is free within about
        0.7 s (a decays to a few UNIT by then): measured, red then blue both PG + AT to high are both
        decided, from evidence and from the learned order. What it cannot do: predict the same
        population in consecutive acts from the order alone (the same object moved twice), since the
        trace e fades (tau_e) as fast as the forgetting trace releases it; shown, such an act is decided.
    k_a: 60 UNIT. A done act's peaks are held by strong loops: PF <-> PFC through the learned links puts
        the chain at u ~ 165 (41 UNIT) and the goal at ~ 55 (measured after `train`), so the trace must
        outgrow the goal's support first; then PF loses the goal's +126 and the cascade ends every peak.
        With release 0.15 s the trace reaches k_a (1 - exp(-0.75)) = 32 UNIT. Measured: every peak of
        the done act falls below u_TH within FORGET_WITHIN (tests/cognition/test_sequence.py): after
        sequence-train, 0.03 (CUE) to 0.08 s (PF) (`mirrorfield bench sequence`).
    release: 0.15 s, how long the trace is driven after the done signal; short, so that sites the next
        act recruits later are not inhibited by it (the drive m is latched, never f2 of the moment).
    settle: 0.25 s: the placed object must be seen this long before its act is done, so PFC relaxes on the
        seen goal (the relaxed state Eq. 3 learns from) before it is latched.
    tau_e: 1.0 s, the decay of the pre-synaptic trace: it must outlast the forgetting of the done act
        (~0.1 s, trace still ~0.9) so the predicted act ignites from it, and fade within a few seconds
        so that it never pairs acts far apart.
    g_pf: 3 UNIT: a learned chain -> chain link gives the next chain +2.7 UNIT after forgetting, above
        PF's ignition (~2.1 UNIT above rest): a hidden act's means follow from the previous act.
    g_pfc: 3 UNIT, the same for goal -> next goal (PFC is also preshaped by the task input).
    g_cue: 5 UNIT: CUE is Eq. 1 as printed (gated), which ignites above ~3.5 UNIT; 5 x 0.9 holds the
        margin. A trace of the act being done is never taken (only the act just done drives the next),
        because in a gated field the prediction would ignite the next colour beside the current one.
    chunk: 0.01 s: the traces are integrated exactly (inputs held) over chunks of model time; 5 % of tau_a.
    """

    tau_a: float = 0.2
    k_a: float = 60.0 * UNIT
    release: float = 0.15
    settle: float = 0.25
    tau_e: float = 1.0
    g_pf: float = 3.0 * UNIT
    g_pfc: float = 3.0 * UNIT
    g_cue: float = 5.0 * UNIT
    chunk: float = 0.01

    def gain(self, field_name: str) -> float:
        return {"PF": self.g_pf, "PFC": self.g_pfc, "CUE": self.g_cue}[field_name]


FORGET_WITHIN = 0.3
"""Seconds (model time) after the done signal by which every peak of the done act is below u_TH (tested)."""

MAX_ACTS = 8
"""The longest sequence (bus.messages.MAX_ACTS, the contract's bound)."""


@dataclass(frozen=True)
class ActDecision:
    """One act's decision: its object (the CUE peak's colour), goal, grip, transport and chain."""

    act: int
    object: str | None
    decision: Decision
    t_object: float | None = None
    done: bool = False

    @property
    def complete(self) -> bool:
        """The act can be executed: one object, one goal, one grip, one transport."""
        return self.object is not None and self.decision.complete


@dataclass
class _Act:
    onset: float                                # model time the act began
    e_pre: np.ndarray | None = None             # the pre-synaptic trace at its onset (fields, n)
    f2_bar: np.ndarray | None = None            # its relaxed state, latched when done
    decision: ActDecision | None = None         # latched when done
    reinforced: bool = False


def sequence_links(n: int) -> dict[str, LearnedWeights]:
    """The predictive links b_F(x, y), x the next act's site, y the trace's site, one per SEQUENCE_FIELDS."""
    links = {}
    for f in SEQUENCE_FIELDS:
        w = LearnedWeights(f, f, n, reciprocal=False)
        links[w.name] = w
    return links


class SequenceModel(Model):
    """Model with forgetting and learned order; `begin_sequence(acts)` starts a sequence of `acts` acts."""

    def __init__(self, params: ModelParams | None = None, sequence: SequenceParams | None = None,
                 dtype=np.float32):
        self.seq = sequence or SequenceParams()
        self.acts = 1
        self.act = 0
        self._acts: list[_Act] = [_Act(0.0)]
        self._window_act: int | None = None
        self._placed_since: float | None = None
        self._placed_label: str | None = None
        super().__init__(params, dtype)
        n, L = self.layout.n, len(FIELDS)
        self.sequence_links = sequence_links(n)
        self._trace_a = np.zeros((L, n))        # the forgetting trace a(x, t)
        self._mask = np.zeros((L, n))           # m(x): the done act's f2
        self._release_until = -math.inf
        self._e = np.zeros((L, n))              # e(x, t): the pre-synaptic trace of the act just done

    # --- the sequence ---------------------------------------------------------------------------------
    def begin_sequence(self, acts: int) -> None:
        """Fields at rest, act 0 current, a task of `acts` acts (1: the single-act model, unchanged)."""
        acts = int(acts)
        if not 1 <= acts <= MAX_ACTS:
            raise InputError(f"a sequence has 1 to {MAX_ACTS} acts, got {acts}")
        self.acts = acts
        self.reset_activity()

    def reset_activity(self) -> None:
        super().reset_activity()
        self.act = 0
        self._acts = [_Act(self.t)]
        self._placed_since = None
        if hasattr(self, "_e"):
            self._trace_a[...] = 0.0
            self._mask[...] = 0.0
            self._e[...] = 0.0
            self._release_until = -math.inf
            self._update_inputs()

    def set_act(self, act: int) -> bool:
        """Vision opened act `act` (the hand grasped another object): every act before it is done. Returns
        False (nothing changes) for an act already done (late evidence of the past), InputError outside
        the sequence."""
        act = int(act)
        if not 0 <= act < self.acts:
            raise InputError(f"act {act} outside the sequence of {self.acts} act(s)")
        if act < self.act:
            return False
        while self.act < act:
            self.end_act()
        return True

    def end_act(self) -> None:
        """The current act is done (its object placed, or the next one grasped): latch its decision and
        relaxed state, remove its evidence, start forgetting it, and let its trace predict the next act."""
        if self.act >= self.acts:
            return
        f2 = self.engine.f2()
        rec = self._acts[self.act]
        rec.f2_bar = f2
        rec.decision = self._live_decision(self.act, done=True)
        self._mask = f2.copy()
        self._release_until = self.t + self.seq.release
        self._e = f2.copy()
        self._grip = self._transport = self._placed = (None, 0.0)
        self._cue = None
        self._placed_since = None
        self.act += 1
        if self.act < self.acts:
            self._acts.append(_Act(self.t, e_pre=self._e.copy()))
        self._update_inputs()

    def set_placed(self, label: str | None, confidence: float = 1.0) -> None:
        """As Model.set_placed; the act is done `settle` seconds after its object is first seen placed,
        whether or not it stays in view (a placed object stays placed: a verdict that flickers, or an
        occlusion after the placement, must not keep the act running); another goal seen restarts it."""
        super().set_placed(label, confidence)
        if label is not None and (self._placed_since is None or label != self._placed_label):
            self._placed_since, self._placed_label = self.t, label

    # --- time -----------------------------------------------------------------------------------------
    def step(self, duration: float) -> Decision:
        if self.acts == 1:
            return super().step(duration)
        duration = float(duration)
        if duration < 0 or math.isnan(duration):
            raise InputError(f"step duration must be >= 0 s, got {duration}")
        left = duration
        while left > 1e-12:
            chunk = min(self.seq.chunk, left)
            super().step(chunk)
            left -= chunk
            self._advance_traces(chunk)
        return self.decision()

    def _advance_traces(self, duration: float) -> None:
        sp = self.seq
        decay = math.exp(-duration / sp.tau_a)
        drive = sp.k_a if self.t <= self._release_until + 1e-9 else 0.0
        self._trace_a = self._trace_a * decay + drive * self._mask * (1.0 - decay)
        self._e = self._e * math.exp(-duration / sp.tau_e)
        if (self._placed_since is not None and self.act < self.acts
                and self.t - self._placed_since >= sp.settle - 1e-9):
            self.end_act()
        self._update_inputs()

    def external_input(self) -> np.ndarray:
        ext = super().external_input()
        if self.acts == 1 or not hasattr(self, "_e"):
            return ext
        ext -= self._trace_a
        row = self.layout.row
        for w in self.sequence_links.values():
            if w.rank:
                ext[row(w.x_field)] += self.seq.gain(w.x_field) * (w.dense() @ self._e[row(w.y_field)])
        return ext

    # --- decisions ------------------------------------------------------------------------------------
    def _live_decision(self, act: int, done: bool = False) -> ActDecision:
        d = self.readout.decision()
        onset = self._acts[act].onset
        lab, tim = self.readout.labels, self.readout.times

        def new(cat):  # a peak that formed during this act, else None
            t = tim[cat]
            return lab[cat] if t is not None and t >= onset - 1e-9 else None

        def t_of(cat):
            return tim[cat] if new(cat) is not None else None

        dec = Decision(goal=new("goal"), grip=new("grip"), transport=new("transport"), chain=new("chain"),
                       t_goal=t_of("goal"), t_grip=t_of("grip"), t_transport=t_of("transport"),
                       t_chain=t_of("chain"), ambiguous=d.ambiguous)
        return ActDecision(act, new("cue"), dec, t_of("cue"), done)

    def act_decisions(self) -> list[ActDecision]:
        """Every act's decision, in order: done acts as latched, the current one live, later acts empty."""
        out = []
        for k in range(self.acts):
            if k < self.act:
                out.append(self._acts[k].decision)
            elif k == self.act:
                out.append(self._live_decision(k))
            else:
                out.append(ActDecision(k, None, Decision()))
        return out

    # --- learning -------------------------------------------------------------------------------------
    def act_for_goal(self, goal: str | None) -> int:
        """Which act a learning window is for: the first act not yet reinforced whose decided goal is `goal`
        (the planner names the goal it planned to), else the first not yet reinforced one."""
        if self.acts == 1:
            return 0
        decisions = self.act_decisions()
        todo = [k for k in range(min(self.act + 1, self.acts)) if not self._acts[k].reinforced]
        for k in todo:
            if goal is not None and decisions[k].decision.goal == goal:
                return k
        return todo[0] if todo else min(self.act, self.acts - 1)

    def set_reinforcement(self, r: float, act: int | None = None) -> None:
        """R(t) for act `act` (default: the current act, Model's behaviour when acts == 1)."""
        r = float(r)
        if r > 0 and not self._learning:
            a = min(self.act, self.acts - 1) if act is None else int(act)
            if not 0 <= a < self.acts:
                raise InputError(f"act {a} outside the sequence of {self.acts} act(s)")
            self._window_act = a if self.acts > 1 else None
        was_learning = self._learning
        super().set_reinforcement(r)
        if was_learning and not self._learning:
            for w in self.sequence_links.values():
                w.end_window(self.params.learning)
            k, self._window_act = self._window_act, None
            if k is not None and k < len(self._acts):
                self._acts[k].reinforced = True
            if k is not None and k == self.act < self.acts - 1:
                self.end_act()                   # planned: the robot turns to the next act
            self._update_inputs()

    def _window_record(self) -> _Act | None:
        k = self._window_act
        return self._acts[k] if k is not None and k < len(self._acts) else None

    def _relaxed_f2(self) -> np.ndarray:
        rec = self._window_record()
        if rec is not None and rec.f2_bar is not None:
            return rec.f2_bar
        if self._window_act is not None and self._window_act > self.act:
            return np.zeros_like(self.engine.f2())   # an act not reached: nothing to associate
        return self.engine.f2()

    def _reinforced_goal(self) -> str | None:
        if self._window_act is None:
            return super()._reinforced_goal()
        k = self._window_act
        decisions = self.act_decisions()
        return decisions[k].decision.goal if k < len(decisions) else None

    def _begin_window(self) -> None:
        super()._begin_window()
        rec = self._window_record()
        if rec is None or rec.e_pre is None or not np.any(rec.e_pre > 1e-3):
            for w in self.sequence_links.values():
                w.open = False                   # Eq. 3 still decays them; no pairing for this act
            return
        post = self._relaxed_f2()
        row = self.layout.row
        for w in self.sequence_links.values():
            pre = rec.e_pre[row(w.y_field)]
            w.begin_window(post[row(w.x_field)], pre / pre.sum())

    def _advance_learning(self, duration: float) -> None:
        super()._advance_learning(duration)
        for w in self.sequence_links.values():
            w.advance(self.r, duration, self.params.learning)

    def sequence_strength(self, field_name: str, from_pop: str | float, to_pop: str | float) -> float:
        """The learned order from population (or PFC site) `from_pop` to `to_pop` of field `field_name`: the
        input, over g_F, that a full trace of a peak (9 sites) at `from_pop` gives `to_pop`'s centre: about
        the c Eq. 3 learned for that pairing (the pre-synaptic pattern is stored with unit mass)."""
        lay = self.layout

        def site(p):
            return float(p) if not isinstance(p, str) else lay.centre(field_name, p)

        w = self.sequence_links[f"{field_name}-{field_name}"]
        if not w.rank:
            return 0.0
        pre = np.zeros(lay.n)
        s = int(round(site(from_pop)))
        pre[max(0, s - 4): s + 5] = 1.0
        return float((w.dense() @ pre)[int(round(site(to_pop)))])

    # --- persistence ----------------------------------------------------------------------------------
    def save(self, path):
        return save_weights(path, self.weights, self.goal_counts, self.sequence_links)

    def load(self, path) -> None:
        if self._learning:
            raise InputError("cannot load weights during a learning window (R > 0)")
        path = Path(path)
        counts = load_weights(path, self.weights)
        load_sequence_weights(path, self.sequence_links)
        self.goal_counts = counts
        self._rewire()
        self._update_inputs()


# --- timetables ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ActEvidence:
    """What is seen of one act: its object's colour, grip, transport and the goal it is placed at (None:
    hidden). An act with nothing seen at all is inferred entirely."""

    colour: str | None = None
    grip: str | None = None
    transport: str | None = None
    placed: str | None = None

    @property
    def seen(self) -> bool:
        return any(v is not None for v in (self.colour, self.grip, self.transport, self.placed))


@dataclass(frozen=True)
class SequenceTiming:
    """Per act, from the act's start (model s): the object grasped (colour and grip seen) at `grasp`,
    the transport seen over `transport`, the placed object from `placed` on (done `settle` later);
    acts follow each other every `act`; covert planning (one learning window per act, in order) starts
    at `planning` after the last act's start."""

    grasp: tuple[float, float] = (0.30, 0.80)
    transport: tuple[float, float] = (0.80, 1.30)
    placed: tuple[float, float] = (1.30, 1.80)
    act: float = 2.0
    planning: float = 2.2
    learning: float = 0.5
    gap: float = 0.2


@dataclass(frozen=True)
class SequenceTrial:
    acts: tuple[ActEvidence, ...]
    goals: tuple = ()
    memorized: bool = True
    timing: SequenceTiming = field(default_factory=SequenceTiming)


@dataclass
class SequenceResult:
    decisions: list[ActDecision]          # at the end of observation, before learning
    times: np.ndarray
    history: np.ndarray                   # (samples, fields, n)
    act_index: np.ndarray                 # the current act at each sample
    reinforcement: list[float]


def _sequence_events(trial: SequenceTrial) -> list[tuple[float, int, str, object]]:
    tm, ev = trial.timing, []
    for k, a in enumerate(trial.acts):
        t0 = k * tm.act

        def add(t, what, value, k=k, t0=t0):
            ev.append((t0 + t, k, what, value))

        if a.colour is not None:
            add(tm.grasp[0], "cue", a.colour)
        if a.grip is not None:
            add(tm.grasp[0], "grip", a.grip)
            add(tm.grasp[1], "grip", None)
        if a.transport is not None:
            add(tm.transport[0], "transport", a.transport)
            add(tm.transport[1], "transport", None)
        if a.placed is not None:
            add(tm.placed[0], "placed", a.placed)
            add(tm.placed[1], "placed", None)
    return sorted(ev, key=lambda e: (e[0], e[1]))


def run_sequence(model: SequenceModel, trial: SequenceTrial, planner=None,
                 record_every: float = 0.01) -> SequenceResult:
    """Present a sequence's per-act evidence on schedule (vision opens act k when its object is grasped),
    then, with a planner (ActDecision -> R), one learning window per complete act, in order."""
    from cognition.trials import DEFAULT_GOALS

    goals = trial.goals or DEFAULT_GOALS
    model.begin_sequence(len(trial.acts))
    model.set_task(model.remembered(goals) if trial.memorized else goals)
    t0 = model.t
    times, history, acts = [], [], []
    setters = {"grip": model.set_grip, "transport": model.set_transport, "placed": model.set_placed,
               "cue": model.set_cue}

    def advance_to(t_rel: float) -> None:
        while model.t - t0 < t_rel - 1e-9:
            model.step(min(record_every, t_rel - (model.t - t0)))
            times.append(model.t - t0)
            history.append(model.engine.u.astype(np.float32))
            acts.append(model.act)

    for t_ev, k, what, value in _sequence_events(trial):
        advance_to(t_ev)
        if k > model.act and value is not None:
            model.set_act(k)
        if k == model.act:
            setters[what](value)
    tm = trial.timing
    t_plan = (len(trial.acts) - 1) * tm.act + tm.planning
    advance_to(t_plan)
    decisions = [_shift(d, -t0) for d in model.act_decisions()]
    rs = []
    t = t_plan
    for k, d in enumerate(decisions):
        r = float(planner(d)) if planner is not None and d.complete else 0.0
        rs.append(r)
        if r > 0:
            model.set_reinforcement(r, act=k)
            advance_to(t + tm.learning)
            model.set_reinforcement(0.0)
            t += tm.learning
        advance_to(t + tm.gap)
        t += tm.gap
    return SequenceResult(decisions, np.array(times), np.array(history), np.array(acts), rs)


def _shift(d: ActDecision, offset: float) -> ActDecision:
    t_obj = None if d.t_object is None else round(d.t_object + offset, 9)
    return ActDecision(d.act, d.object, d.decision.shifted(offset), t_obj, d.done)


RED_HIGH = ActEvidence("red", "PG", "AT", "high")
BLUE_LOW = ActEvidence("blue", "FG", "BT", "low")

SEQUENCE_EXPERIMENTS: dict[str, SequenceTrial] = {
    # both acts shown in full: red PG + AT to high, then blue FG + BT to low
    "sequence-train": SequenceTrial((RED_HIGH, BLUE_LOW)),
    # act 0 in full, act 1's grasp seen (blue object, FG), its transport and goal hidden
    "sequence-infer": SequenceTrial((RED_HIGH, ActEvidence("blue", "FG", None, None))),
    # the objects' positions swapped (cognition sees no positions: the object is its colour): act 0 in
    # full, act 1 hidden entirely: its object, goal and means come from the learned order
    "sequence-order": SequenceTrial((RED_HIGH, ActEvidence())),
}


def train_sequence(model: SequenceModel, repetitions: int = 1) -> list[SequenceResult]:
    """sequence-train, R = 1 for every act (the covert plans succeed)."""
    return [run_sequence(model, SEQUENCE_EXPERIMENTS["sequence-train"], lambda d: 1.0)
            for _ in range(repetitions)]



SEQUENCE_TRUTH = (("red", "high", "PG", "AT"), ("blue", "low", "FG", "BT"))
"""What sequence-train shows, act by act (object, goal, grip, transport): what the robot must decide."""


def sequence_checks(params: ModelParams | None = None, sequence: SequenceParams | None = None) -> dict[str, bool]:
    """The sequence experiments as pass/fail checks for one parameter set: sequence-train decides both
    acts as shown (R = 1), then sequence-infer and sequence-order decide both acts as taught, and a naive
    model leaves the hidden act of sequence-order undecided (the order comes from learning)."""

    def what(result):
        return tuple((d.object, d.decision.goal, d.decision.grip, d.decision.transport) for d in result.decisions)

    model = SequenceModel(params, sequence)
    ok = {"sequence-train": what(run_sequence(model, SEQUENCE_EXPERIMENTS["sequence-train"],
                                              lambda d: 1.0)) == SEQUENCE_TRUTH}
    for name in ("sequence-infer", "sequence-order"):
        ok[name] = what(run_sequence(model, SEQUENCE_EXPERIMENTS[name])) == SEQUENCE_TRUTH
    naive = run_sequence(SequenceModel(params, sequence), SEQUENCE_EXPERIMENTS["sequence-order"])
    ok["naive-undecided"] = not naive.decisions[1].complete
    return ok
