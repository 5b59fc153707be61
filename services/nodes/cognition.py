"""The cognition service: tracking evidence and the scene in, the decision and field snapshots out.

`CognitionService` is the logic (no bus): it drives a cognition.Model in model time taken from the message
timestamps (sim time; never the wall clock), so its decisions do not depend on machine load:
- Scene: the targets become the task input (goals at their heights, with the probabilities memorized
  from experience, Model.remembered: equal before any); a scene also starts a new observation (field
  activity back to rest; learned weights kept);
- Evidence: the model is stepped to the evidence's time, then grip / transport / placed goal / colour
  become field inputs (an item not visible removes its input; STS holds what it saw). The means (grip,
  transport) enter STS as soon as they are seen when the demonstrator works with the robot's own bridge
  (Evidence.demonstrator_bar, the bar as vision saw it for the human before the lift, equals this
  observation's Scene.bar): then the demonstrator's means are the robot's means for the same goal, and
  STS resonates with them from the grasp on (paper section 4, experiments 1 and 2: the grasp alone decides
  in experiment 2). Where the bridges differ or vision has not judged the human's, the means are held back
  while vision says the goal is still to come in view (Evidence.goal_pending: the object in view, not
  yet set down, no goal verdict), and enter STS from the first evidence that says otherwise: the goal
  seen (its heading while carried, services/vision/classify.py), or known not to be seeable (the object
  hidden) or absent (set down elsewhere). So in experiment 3 (the bar removed for the human: "because of
  this change in the environmental constraints, the demonstrator now uses a full grip") grip and goal
  reach the fields together and the goal, processed faster in PFC preshaped by the task input, biases PF
  through the learned links before STS's grip wins (Fig. 6): the means are decided under the goal's
  influence, and no complete decision for the inferred goal is formed first. Without the hold the grip
  alone decides FG + BT + low within 0.09 s of model time (tests/cognition/test_goal_race.py), a second
  before the carried object's heading can show the goal;
- Reinforcement (planner): R(t) gates learning (Eq. 3); when R falls back to 0 the learned weights are
  saved (MF_COGNITION_WEIGHTS), so a restart keeps them;
- TrialStart (queryable cognition/trial, from services/protocol/trial.py): fields at rest, links naive, loaded from
  the persisted file, or kept; `persist` says whether this trial's learning events are saved. The reply
  (TrialStarted) carries the service's incarnation, which every Decision repeats.
It emits a Decision whenever the decision changes and a FieldSnapshot at most every snapshot period of sim
time; a decision that the next frame's evidence will find complete is emitted one frame early, from a fork
of the model stepped to that frame's time (`CognitionService.lookahead`, MF_COGNITION_LOOKAHEAD: the same
Decision stream in sim time, one frame of wall time sooner). A message the model refuses (an unknown label, a target height PFC cannot hold) is counted in
`counters` and dropped; undecodable payloads are counted by the bus. Nothing stops the service.

Nothing learned is lost:
- links are written through bus.files (temporary file, fsync, rename); a save that fails (disk full) is
  logged, counted (`save_failed`) and retried every RETRY_SAVE_S while the links stay in memory;
- a links file that cannot be read (truncated, empty, another model) is reported once with its path and
  the service starts naive; that file is then protected: no learning event overwrites it, a TrialStart
  asking for it fails with kind UnreadableLinks (not NoLinks, so nobody retrains over it), and one that
  persists fails the same way unless it sets `overwrite`;
- the current trial's settings (the last TrialStart) are kept beside the links (`<weights>.trial.json`),
  so a cognition restarted mid-trial resumes them (a naive trial stays naive, not reloaded links).

Sequences (issue 16; TrialStart.acts > 1): the model is a cognition.sequence.SequenceModel over `acts`
acts. Evidence.act opens an act (every act before it is done: the next object grasped); an act is also done
once its object has been seen placed for SequenceParams.settle, or when the learning window of its
covert plan ends (the robot planned it and turns to the next act); evidence of an act already done is
counted (`stale_act`) and dropped. One Decision per act (Decision.act, .object: the CUE peak's colour), each
published when its labels change; a hidden act is decided by the fields from the learned order, and is
`complete` only with an object, a goal, a grip and a transport. A Reinforcement is for the first act not
yet reinforced whose goal it names (else the first not yet reinforced). The learned order links are saved
with the links (links file version 3; older files load with a naive order). An act never seen placed,
followed by no other grasp and never planned stays the current act (nothing tells cognition it ended).
With acts = 1 (every single-act experiment) messages and decisions are exactly as before; the
lookahead (a completing decision one frame early) is for single acts only: a sequence publishes at
evidence.

Every snapshot is also appended to a snapshot file (cognition.recording: the fields, the inputs driving
them and the decision), which `mirrorfield figures --run RUN_DIR` draws Figs. 4-6 from.

Environment: MF_COGNITION_WEIGHTS (default var/cognition/weights.npz), MF_COGNITION_SNAPSHOT_HZ (default
20, per second of sim time), MF_COGNITION_MAX_GAP (default 5 s: a longer jump in sim time, or one backwards,
starts a new observation instead of integrating across it), MF_COGNITION_SNAPSHOTS (the snapshot file;
default $MF_RUN_DIR/cognition/fields.msgpack when MF_RUN_DIR is set, else none; "" for none),
MF_COGNITION_LOOKAHEAD (default 1; 0: decisions only at evidence).
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import sys
import uuid
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bus.files import write_atomic
from bus.inbox import Queue, consume, decode_item
from bus.messages import (Decision, Evidence, FieldSnapshot, Message, Reinforcement, Scene, TrialStart,
                          TrialStarted, decode, encode)
from cognition.errors import CognitionError, NoLinks, UnreadableLinks, WeightsFileError
from cognition.layout import FIELDS
from cognition.model import Goal
from cognition.params import ModelParams
from cognition.recording import SnapshotWriter
from cognition.sequence import SequenceModel

log = logging.getLogger(__name__)
MAX_LOOKAHEAD_S = 0.5  # s of sim time a decision may be published ahead (frames come every 0.1 s; see lookahead)
RETRY_SAVE_S = 5.0  # a failed links save is tried again this often (s, wall) until it succeeds


@dataclass(frozen=True)
class CognitionConfig:
    weights_path: str = "var/cognition/weights.npz"
    snapshot_period: float = 0.05
    max_gap: float = 5.0
    snapshot_file: str = ""
    lookahead: bool = True  # publish a completing decision one evidence period early (CognitionService.lookahead)

    @staticmethod
    def from_env(env: Mapping[str, str] | None = None) -> "CognitionConfig":
        env = os.environ if env is None else env
        try:
            hz = float(env.get("MF_COGNITION_SNAPSHOT_HZ", "20"))
            gap = float(env.get("MF_COGNITION_MAX_GAP", "5"))
        except ValueError as exc:
            raise ValueError(f"MF_COGNITION_SNAPSHOT_HZ / MF_COGNITION_MAX_GAP: not a number ({exc})") from None
        if not hz > 0 or not gap > 0:
            raise ValueError(f"MF_COGNITION_SNAPSHOT_HZ and MF_COGNITION_MAX_GAP must be > 0, got {hz}, {gap}")
        default_snapshots = str(Path(env["MF_RUN_DIR"]) / "cognition" / "fields.msgpack") if env.get("MF_RUN_DIR") else ""
        lookahead = env.get("MF_COGNITION_LOOKAHEAD", "1")
        if lookahead not in ("0", "1"):
            raise ValueError(f"MF_COGNITION_LOOKAHEAD: expected 0 or 1, got {lookahead!r}")
        return CognitionConfig(env.get("MF_COGNITION_WEIGHTS", CognitionConfig.weights_path), 1.0 / hz, gap,
                               env.get("MF_COGNITION_SNAPSHOTS", default_snapshots), lookahead == "1")


class CognitionService:
    """Messages in, messages out: `handle(msg) -> list of Decision / FieldSnapshot to publish`."""

    def __init__(self, config: CognitionConfig = CognitionConfig(), model: SequenceModel | None = None,
                 incarnation: str | None = None):
        from twin.scenario import COLORS

        self.config = config
        # the CUE field knows the colours vision reports: the twin's object palette, one list for both
        self.model = model or SequenceModel(ModelParams(colours=tuple(COLORS)))
        self.counters: Counter[str] = Counter()
        self.trial = 0
        self.persist = True  # save the links after each learning event (TrialStart sets it per trial)
        self.incarnation = incarnation or f"{os.getpid()}-{uuid.uuid4().hex[:12]}"
        self.unsaved = False  # learned links a failed save has not yet written
        self.protected: str | None = None  # why the links file must not be overwritten (it is unreadable)
        self._offset: float | None = None      # sim time - model time
        self._last_snapshot = -np.inf
        self._last_decisions: dict[int, Decision] = {}   # per act: the last published
        self._last_index = -1
        self._last_evidence: tuple[int, float] | None = None  # (index, sim time) of the previous Evidence (lookahead)
        self._r_shift = 0.0                      # a sequence's late R window, moved to start now (s)
        self._goal_settled: set[int] = set()  # acts whose goal was seen or is known unseeable: means count
        self._robot_bar: bool | None = None  # the robot's own bridge (Scene.bar of this observation)
        self._logged: set[str] = set()
        settings = self._restore_settings()
        naive = settings is not None and settings.weights == "naive"
        if settings is not None:
            self.persist = settings.persist
            self.model.begin_sequence(settings.acts)
            log.info("resuming trial %d of %s (links %s)", settings.trial, settings.experiment, settings.weights)
        self.label = ""                          # the current trial's name (TrialStart), for the snapshot file
        self._writer = SnapshotWriter(config.snapshot_file) if config.snapshot_file else None
        path = Path(config.weights_path)
        if path.exists():
            try:
                (self._blank() if naive else self.model).load(path)  # naive: only checked
                if not naive:
                    log.info("loaded learned weights from %s", path)
            except CognitionError as exc:
                self.counters["weights_unreadable"] += 1
                self.protected = str(exc)
                log.warning("starting naive, and keeping the file as it is until a trial asks to overwrite it: "
                            "%s", exc)

    def _blank(self) -> SequenceModel:
        """A naive model with this one's parameters (the kind the service runs)."""
        return SequenceModel(self.model.params, self.model.seq)

    # -- settings and links on disk
    @property
    def settings_path(self) -> Path:
        path = Path(self.config.weights_path)
        return path.with_name(path.name + ".trial.json")

    def _keep_settings(self, req: TrialStart) -> None:
        try:
            write_atomic(self.settings_path, json.dumps({"msgpack": encode(req).hex()}))
        except OSError as exc:
            self.counters["settings_unsaved"] += 1
            log.warning("cannot keep the trial's settings at %s: %s", self.settings_path, exc)

    def _restore_settings(self) -> TrialStart | None:
        path = self.settings_path
        if not path.exists():
            return None
        try:
            return decode(TrialStart, bytes.fromhex(json.loads(path.read_text())["msgpack"]))
        except (OSError, ValueError, KeyError, TypeError) as exc:  # BadMessage is a ValueError
            self.counters["settings_unreadable"] += 1
            log.warning("ignoring the trial settings at %s: cannot read them (%s)", path, exc)
            return None

    def _links_readable(self, path: Path) -> str | None:
        """None when `path` holds links this model can load, else why not."""
        try:
            self._blank().load(path)
        except WeightsFileError as exc:
            return str(exc)
        return None

    def save_links(self) -> bool:
        """Write the links; False (logged, counted, retried by `serve`) when the file system refuses."""
        path = self.config.weights_path
        if self.protected is not None:
            self.counters["save_refused"] += 1
            log.warning("links not saved: %s is protected (%s); a trial with overwrite replaces it", path,
                        self.protected)
            return False
        try:
            self.model.save(path)
        except (OSError, WeightsFileError) as exc:
            self.counters["save_failed"] += 1
            self.unsaved = True
            log.error("saving the links to %s failed: %s; kept in memory, retrying every %g s", path, exc,
                      RETRY_SAVE_S)
            return False
        self.counters["saves"] += 1
        if self.unsaved:
            log.info("links saved to %s after %d failed attempt(s)", path, self.counters["save_failed"])
        self.unsaved = False
        return True

    # -- time
    def sim_time(self) -> float:
        return self.model.t + (self._offset or 0.0)

    def _advance(self, t: float) -> list[Message]:
        """Step the model to sim time t (in snapshot-period chunks, emitting snapshots on the way)."""
        if self._offset is None:
            self._offset = t - self.model.t
        target = t - self._offset
        if target < self.model.t - 1e-9:
            if self.model.t - target > self.config.max_gap:
                self._new_observation(t, "sim time went back")
            else:
                self.counters["late"] += 1        # applied at the current model time
            return []
        if target - self.model.t > self.config.max_gap:
            self._new_observation(t, "sim time jumped")
            return []
        out: list[Message] = []
        while target - self.model.t > 1e-9:
            next_snap = self._last_snapshot + self.config.snapshot_period
            self.model.step(min(target, max(next_snap, self.model.t + self.model.params.dt)) - self.model.t)
            if self.model.t >= next_snap - 1e-9:
                out.append(self.snapshot())
            if self.model.t < target and target - self.model.t < self.model.params.dt:
                break                              # the remainder carries over inside the model
        return out

    def _advance_reinforcement(self, msg: Reinforcement) -> list[Message]:
        """A sequence's covert plans come one act after the other, each R(t) window stamped with its
        request's sim time, which may lie before the last window's end (acts planned from the same
        moment) or long after the demonstration (an act executed in between). Neither may lose a
        window: a window stamped in the past starts now and keeps its stamped length (its r = 0 is
        shifted by as much), and a gap longer than max_gap is skipped (model time re-anchored, nothing
        integrated across it) instead of starting a new observation, which would drop the acts decided."""
        learning = self.model.r > 0
        if msg.r > 0 and not learning:
            self._r_shift = max(0.0, self.sim_time() - msg.t)
        t = msg.t + (self._r_shift if (learning or msg.r > 0) else 0.0)
        if msg.r == 0:
            self._r_shift = 0.0
        if self._offset is not None and t - self.sim_time() > self.config.max_gap:
            self.counters["skipped_gap"] += 1
            self._offset = t - self.model.t
            return []
        return self._advance(t)

    def _new_observation(self, t: float, why: str) -> None:
        self.model.reset_activity()
        self._r_shift = 0.0
        self.trial += 1
        self._offset = t - self.model.t
        self._last_decisions = {}
        self._last_snapshot = -np.inf
        self._last_evidence = None
        self._goal_settled = set()
        log.info("trial %d: new observation (%s)", self.trial, why)

    def start_trial(self, req: TrialStart) -> TrialStarted:
        """A trial begins (services/protocol/trial.py): fields at rest; links naive, loaded from the persisted
        file (NoLinks when there is none, UnreadableLinks when it cannot be read) or kept; whether this
        trial's learning is persisted (UnreadableLinks over an unreadable file unless `overwrite`)."""
        t = self.sim_time()
        path = Path(self.config.weights_path)
        if req.weights == "links" or (req.persist and not req.overwrite):
            why = self._links_readable(path) if path.exists() else None
            if why is not None:
                self.protected = why
                raise UnreadableLinks(f"{why}; kept as it is (move it away, or train with overwrite)")
            if req.weights == "links" and not path.exists():
                raise NoLinks(f"no links persisted at {path}: run the train experiment first")
        if req.weights == "naive":
            self.model = self._blank()
        elif req.weights == "links":
            self.model.reset_activity()
            self.model.load(path)
            self.protected = None
        if req.overwrite:
            self.protected = None
        self.persist = req.persist
        self.model.begin_sequence(req.acts)
        self._keep_settings(req)
        self.label = f"{req.experiment}#{req.trial}"
        self._offset = None
        self._new_observation(t, f"trial {req.trial} of {req.experiment}, links {req.weights}")
        return TrialStarted(t=self.sim_time(), trial=self.trial, incarnation=self.incarnation,
                            links={"naive": "naive", "links": "links", "keep": "kept"}[req.weights])

    # -- messages
    def handle(self, msg: Message) -> list[Message]:
        handler = {Scene: self._scene, Evidence: self._evidence, Reinforcement: self._reinforcement}.get(type(msg))
        if handler is None:
            raise TypeError(f"cognition does not handle {type(msg).__name__}")
        if isinstance(msg, Reinforcement) and self.model.acts > 1:
            out = self._advance_reinforcement(msg)
        else:
            out = self._advance(msg.t)
        try:
            handler(msg)
        except CognitionError as exc:
            kind = type(msg).__name__
            self.counters[f"bad_{kind}"] += 1
            if kind not in self._logged:
                self._logged.add(kind)
                log.warning("dropped a %s the model refuses: %s (further ones are counted)", kind, exc)
        for decision in self.decisions():
            last = self._last_decisions.get(decision.act)
            if last is None or _labels(decision) != _labels(last):
                self._last_decisions[decision.act] = decision
                out.append(decision)
        if isinstance(msg, Evidence):
            out += self.lookahead(msg)
        return out

    def lookahead(self, ev: Evidence) -> list[Decision]:
        """The decision the model will hold when the next Evidence arrives, published now if it completes one.

        Between two frames the model integrates the last evidence's inputs, held (`_advance` steps to the
        next evidence's time before applying it), so right after evidence k its state at t_k + period is
        already determined; with frames every `period` s of sim time (the last two evidences, consecutive
        indices) that is the state evidence k + 1 will find. A fork of the model (Model.fork: the same
        state, the same future bit for bit) is stepped there exactly as `_advance` will step the model
        (the same chunks, no snapshots). When its decision completes one that is not complete yet, that
        Decision (sim time t_k + period, crossing times its own) goes out now, one frame of wall time
        before evidence k + 1 could bring it: the pipeline then waits for one frame fewer after the
        grasp (issue 15). The model itself is untouched: at evidence k + 1 it reaches the same state and,
        the labels being the same, publishes nothing new; were they different (a Reinforcement or Scene
        in between, which the fork could not see) it publishes its own as always. Only while the decision
        is incomplete (a completion comes early, never a later change of mind) and for periods up to
        MAX_LOOKAHEAD_S. After the last frame of a demonstration no evidence k + 1 comes: such a Decision
        is timed after the last evidence, which is how the trial tells it apart (services/protocol/
        trial.Observation.held)."""
        prev, self._last_evidence = self._last_evidence, (ev.index, ev.t)
        last = self._last_decisions.get(0)
        if (not self.config.lookahead or prev is None or prev[0] != ev.index - 1 or self._offset is None
                or (last is not None and last.complete) or self.model.acts > 1):
            # only between consecutive frames (a skipped one would make the period a guess), and for a
            # single act: a sequence's decisions are published at evidence (per-act lookahead not built)
            return []
        period = ev.t - prev[1]
        if not 0.0 < period <= MAX_LOOKAHEAD_S:
            return []
        ahead = self.model.fork()
        target, last_snap = ev.t + period - self._offset, self._last_snapshot
        while target - ahead.t > 1e-9:  # _advance's chunks, so the fork's steps are the model's
            next_snap = last_snap + self.config.snapshot_period
            ahead.step(min(target, max(next_snap, ahead.t + ahead.params.dt)) - ahead.t)
            if ahead.t >= next_snap - 1e-9:
                last_snap = ahead.t
            if ahead.t < target and target - ahead.t < ahead.params.dt:
                break
        decision = self.decision(ahead)
        if not decision.complete:
            return []
        self.counters["lookahead_decisions"] += 1
        self._last_decisions[0] = decision
        return [decision]

    def _scene(self, msg: Scene) -> None:
        goals = [Goal(label, float(pos[2]), 1.0 / len(msg.targets)) for label, pos in sorted(msg.targets.items())
                 if len(pos) == 3]
        if len(goals) != len(msg.targets):
            raise CognitionError(f"scene targets must be [x, y, height], got {msg.targets}")
        self._new_observation(msg.t, "scene")
        self._robot_bar = bool(msg.bar)
        self.model.set_task(self.model.remembered(goals))
        self._last_index = -1
        if self.model.acts == 1 and msg.object_color in self.model.layout.colours:
            self.model.set_cue(msg.object_color)  # a sequence's scene has several objects: each act's
            #                                       object is the one its evidence names (Evidence.color)

    def _evidence(self, ev: Evidence) -> None:
        if ev.index < self._last_index:
            self._new_observation(ev.t, "evidence index restarted")
        self._last_index = ev.index
        m = self.model
        if m.acts > 1 and not m.set_act(ev.act):   # InputError (counted) for an act outside the sequence
            self.counters["stale_act"] += 1          # evidence of an act already done: history
            return
        # judged per evidence, not latched: the frames before the demonstration show the robot's bridge
        same_bridge = ev.demonstrator_bar is not None and ev.demonstrator_bar == self._robot_bar
        if not ev.goal_pending:
            self._goal_settled.add(ev.act)  # from here on, this act's means enter STS (module docstring)
        held = ev.act not in self._goal_settled and not same_bridge
        if held and (ev.grip_visible or ev.transport_visible):
            self.counters["means_held"] += 1
        m.set_grip(ev.grip if ev.grip_visible and not held else None, ev.grip_confidence)
        m.set_transport(ev.transport if ev.transport_visible and not held else None, ev.transport_confidence)
        known_goal = ev.goal is not None and ev.goal in {g.label for g in m.goals}
        m.set_placed(ev.goal if ev.goal_visible and known_goal else None, ev.goal_confidence)
        if ev.goal_visible and ev.goal is not None and not known_goal:
            raise CognitionError(f"placed goal {ev.goal!r} is not a target of the scene")
        m.set_cue(ev.color if ev.color in m.layout.colours else None)

    def _reinforcement(self, msg: Reinforcement) -> None:
        was_learning = self.model.r > 0
        act = self.model.act_for_goal(msg.goal) if msg.r > 0 and not was_learning else None
        self.model.set_reinforcement(msg.r, act=act)
        if was_learning and msg.r == 0 and self.persist and self.save_links():
            log.info("learning event over: weights saved to %s", self.config.weights_path)

    # -- outputs
    def decision(self, model: SequenceModel | None = None) -> Decision:
        """The decision of the model (or of `model`, a fork: lookahead) as a Decision in sim time; in a
        sequence, the current act's."""
        model = self.model if model is None else model
        if model.acts == 1:
            return self._message(model.decision(), model)
        decisions = self.decisions()
        return decisions[min(self.model.act, len(decisions) - 1)]

    def decisions(self) -> list[Decision]:
        """One Decision per act (a single-act trial: the one decision, act 0, no object named)."""
        if self.model.acts == 1:
            return [self.decision()]
        return [self._message(a.decision, self.model, act=a.act, obj=a.object, complete=a.complete)
                for a in self.model.act_decisions()]

    def _message(self, d, model: SequenceModel, act: int = 0, obj: str | None = None,
                 complete: bool | None = None) -> Decision:
        off = self._offset or 0.0

        def sim(t):
            return None if t is None else t + off

        return Decision(t=model.t + off, goal=d.goal, grip=d.grip, transport=d.transport, chain=d.chain,
                        t_goal=sim(d.t_goal), t_grip=sim(d.t_grip), t_transport=sim(d.t_transport),
                        t_chain=sim(d.t_chain), complete=d.complete if complete is None else complete,
                        trial=self.trial, ambiguous=tuple(d.ambiguous), incarnation=self.incarnation,
                        act=act, object=obj)

    def snapshot(self) -> FieldSnapshot:
        self._last_snapshot = self.model.t
        snap = FieldSnapshot(t=self.sim_time(), fields=list(FIELDS), u=self.model.engine.u.astype(np.float32),
                             pfc_heights=list(self.model.layout.pfc_heights))
        if self._writer is not None:
            try:
                d = self.decision()               # times in sim time, like the record's t
                record = {"goal": d.goal, "grip": d.grip, "transport": d.transport, "chain": d.chain,
                          "t_goal": d.t_goal, "t_grip": d.t_grip, "t_transport": d.t_transport,
                          "t_chain": d.t_chain, "complete": d.complete}
                if self.model.acts > 1:           # sequences: the current act and every act's decision
                    record["act"] = self.model.act
                    record["acts"] = [{"act": a.act, "object": a.object, "goal": a.goal, "grip": a.grip,
                                       "transport": a.transport, "chain": a.chain, "complete": a.complete}
                                      for a in self.decisions()]
                self._writer.write(snap.t, self.trial, self.label, FIELDS, snap.u, self.model.inputs(), record)
            except OSError as exc:            # a full disk must not stop the decisions
                self.counters["snapshot_file_errors"] += 1
                if "snapshot_file" not in self._logged:
                    self._logged.add("snapshot_file")
                    log.warning("snapshot file %s: %s (further errors are counted)", self.config.snapshot_file, exc)
        return snap

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


def _labels(d: Decision) -> tuple:
    return (d.goal, d.grip, d.transport, d.chain, d.complete, d.trial, d.ambiguous, d.act, d.object)


async def serve(bus, service: CognitionService, telemetry=None) -> None:
    """Connect the service to the bus: every message queued (evidence order matters), outputs published
    (and logged to `telemetry`, services/telemetry/recording.py, when given)."""
    keys = bus.keys
    out_keys = {Decision: keys.cognition_decision, FieldSnapshot: keys.cognition_fields}
    if telemetry is not None:
        from services.telemetry import recording

        log_out = {Decision: recording.log_decision, FieldSnapshot: recording.log_fields}

    async def take(msg: Message) -> None:
        for out in service.handle(msg):
            await bus.publish(out_keys[type(out)], out)
            if telemetry is not None:
                log_out[type(out)](telemetry, out)

    async def pump(key: str, msg_type: type[Message]) -> None:  # a failing message never ends the service
        # 1000: evidence comes at 10 a second and takes well under 1 ms; only a flood fills it (oldest dropped)
        await consume(bus.subscribe(key, msg_type, Queue(1000)), take)

    async def pump_tracking() -> None:
        """Scene and Evidence through one subscription, so in the order tracking published them (a trial's
        scene, then its evidence): with one subscription each, which of a scene and the evidence of the same
        frame was handled first depended on task scheduling, and so did the decisions (seen replaying a
        recorded demonstration, `mirrorfield replay`)."""
        types = {keys.tracking_scene: Scene, keys.tracking_evidence: Evidence}
        every_tracking_key = keys.tracking_scene.rsplit("/", 1)[0] + "/*"  # mf/<cell>/tracking/*

        async def on_item(key: str, raw: tuple[bytes, str]) -> None:
            msg = decode_item(key, raw, types.get(key), bus.bad_input)  # None: other keys (frame acks), bad
            if msg is not None:
                await take(msg)

        await consume(bus.subscribe(every_tracking_key, None, Queue(1000)), on_item, items=True)

    async def start_trial(req: TrialStart) -> TrialStarted:
        return service.start_trial(req)

    async def retry_saves() -> None:
        while True:
            await asyncio.sleep(RETRY_SAVE_S)
            if service.unsaved and service.persist:
                service.save_links()

    bus.serve(keys.cognition_trial, TrialStart, start_trial)
    async with asyncio.TaskGroup() as tg:
        tg.create_task(pump_tracking())
        tg.create_task(pump(keys.planner_reinforcement, Reinforcement))
        tg.create_task(retry_saves())


async def main() -> None:
    from bus.session import open_bus

    from services.telemetry.sink import Telemetry

    service = CognitionService(CognitionConfig.from_env())
    try:
        with Telemetry.from_env("cognition") as telemetry:
            async with open_bus(service="cognition") as bus:
                await serve(bus, service, telemetry)
    finally:
        service.close()


if __name__ == "__main__":
    from bus.process import run

    sys.exit(run(main))
