"""Which message type every key carries: the one table that maps the key space to the message types.

Each `Topic` names a key of bus/keys.py (its `Keys` attribute), the message type on it, who publishes or serves
it and who listens, and for queryables the reply type. The CLI's bus tools (`topic echo`, `topic pub`, `call`,
`msg show`), recorders and the hardening fuzz suite read this table instead of hard-coding key names:

    >>> topic = lookup("mf/cell0/camera/frame/left")
    >>> topic.name, topic.message.__name__
    ('camera_frame', 'Frame')

Keys with a parameter (a camera name, a consumer service) are matched with `*` for that chunk. To add a key:
add it to `Keys` (bus/keys.py) and one `Topic` here. A test checks that both agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from bus import messages as m
from bus.keys import Keys, parse

STREAM: Literal["stream"] = "stream"
QUERYABLE: Literal["queryable"] = "queryable"


@dataclass(frozen=True)
class Topic:
    """One key of the cell: `name` is its `Keys` attribute; `param` names the chunk a parametrised key takes."""

    name: str
    message: type[m.Message]  # what is published on it, or what a query sends
    kind: Literal["stream", "queryable"]
    owner: str  # the service that publishes (stream) or serves (queryable) it
    users: tuple[str, ...]  # the services that subscribe (stream) or ask (queryable)
    reply: type[m.Message] | None = None  # queryables: the reply on success (ErrorReply otherwise)
    param: str | None = None  # e.g. "camera" for mf/<cell>/camera/frame/<camera>
    doc: str = ""

    def expr(self, keys: Keys, value: str | None = None) -> str:
        """The key for `keys`' cell; a parametrised key takes `value`, or `*` (every value) without one."""
        attr = getattr(keys, self.name)
        if self.param is None:
            return attr
        if value is None:
            return keys.key(*_template(keys, self)).replace(_PLACEHOLDER, "*")
        return attr(value)


_PLACEHOLDER = "PARAM"


def _template(keys: Keys, topic: Topic) -> list[str]:
    _, service, rest = parse(getattr(keys, topic.name)(_PLACEHOLDER))
    return [service, *rest.split("/")]


TOPICS: tuple[Topic, ...] = (
    # twin: owns sim time, stages scenarios, plays demonstrations, executes trajectories
    Topic("twin_clock", m.Clock, STREAM, "twin", (), doc="simulation time"),
    Topic("twin_state", m.RobotState, STREAM, "twin", ("tracking",), doc="joint state and current activity"),
    Topic("twin_outcome", m.Outcome, STREAM, "twin", ("trial",), doc="where the object rests after an execution"),
    Topic("twin_progress", m.Progress, STREAM, "twin", ("trial",), doc="demonstration / execution progress"),
    Topic("twin_frame", m.Frame, STREAM, "twin", ("camera", "trial"), param="camera", doc="rendered stereo frames"),
    Topic("twin_info", m.CameraInfo, STREAM, "twin", ("camera",), param="camera",
          doc="the true intrinsics and pose of each twin camera"),
    Topic("frame_ack", m.FrameAck, STREAM, "tracking", ("twin",), param="service",
          doc="a consumer's acknowledgement, which an unpaced twin waits for"),
    Topic("twin_stage", m.Stage, QUERYABLE, "twin", ("trial",), reply=m.Ack, doc="stage a scenario"),
    Topic("twin_reset", m.Reset, QUERYABLE, "twin", ("trial",), reply=m.Ack,
          doc="object to its start pose, robot to HOME"),
    Topic("twin_demo", m.PlayDemo, QUERYABLE, "twin", ("trial",), reply=m.DemoDone, doc="play the demonstration"),
    Topic("twin_execute", m.Trajectory, QUERYABLE, "twin", ("trial",), reply=m.Outcome,
          doc="execute a trajectory"),
    Topic("twin_stop", m.Stop, QUERYABLE, "twin", ("trial",), reply=m.Ack,
          doc="end the running activity now (a preempted Outcome for an execution)"),
    Topic("twin_calibrate", m.Calibrate, QUERYABLE, "twin", ("tracking",), reply=m.CheckerboardShown,
          doc="show the checkerboard to the cameras"),
    # camera: encoded frames and intrinsics per camera name
    Topic("camera_frame", m.Frame, STREAM, "camera", ("tracking",), param="camera", doc="encoded frames"),
    Topic("camera_info", m.CameraInfo, STREAM, "camera", ("tracking",), param="camera",
          doc="each camera's intrinsics and pose"),
    # tracking: evidence, the estimated scene, calibration
    Topic("tracking_evidence", m.Evidence, STREAM, "tracking", ("cognition", "trial"),
          doc="per-frame grip / transport / goal evidence"),
    Topic("tracking_scene", m.Scene, STREAM, "tracking", ("cognition", "trial"), doc="the estimated scene"),
    Topic("tracking_scene_query", m.SceneQuery, QUERYABLE, "tracking", ("trial",), reply=m.Scene,
          doc="the current scene estimate"),
    Topic("tracking_trial", m.TrialStart, QUERYABLE, "tracking", ("trial",), reply=m.Ack,
          doc="a trial starts: forget scene and demonstration"),
    Topic("tracking_calibration", m.CalibrateStereo, QUERYABLE, "tracking", ("trial",), reply=m.StereoCalibrated,
          doc="calibrate the stereo pair from the twin's checkerboard"),
    # cognition
    Topic("cognition_decision", m.Decision, STREAM, "cognition", ("trial",), doc="goal, grip, transport"),
    Topic("cognition_fields", m.FieldSnapshot, STREAM, "cognition", (), doc="field snapshots for telemetry"),
    Topic("cognition_trial", m.TrialStart, QUERYABLE, "cognition", ("trial",), reply=m.TrialStarted,
          doc="a trial starts: fields at rest, which links"),
    # planner
    Topic("planner_plan", m.PlanRequest, QUERYABLE, "planner", ("trial",), reply=m.PlanReply,
          doc="covert planning"),
    Topic("planner_reinforcement", m.Reinforcement, STREAM, "planner", ("cognition", "trial"),
          doc="R(t), which gates learning"),
    Topic("planner_telemetry", m.PlanTelemetry, STREAM, "planner", (), doc="what the planner did"),
    # trial
    Topic("trial_events", m.TrialEvent, STREAM, "trial", (), doc="protocol events"),
    Topic("trial_run", m.RunExperiment, QUERYABLE, "trial", (), reply=m.ExperimentReport,
          doc="run one experiment"),
)

BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}


def _matches(pattern: str, key: str) -> bool:
    p, k = pattern.split("/"), key.split("/")
    return len(p) == len(k) and all(a == "*" or a == b for a, b in zip(p, k))


def lookup(key: str) -> Topic | None:
    """The topic a concrete key belongs to (any cell), or None for a key no service uses."""
    cell, _, _ = parse(key)
    keys = Keys(cell)
    for topic in TOPICS:
        if _matches(topic.expr(keys), key):
            return topic
    return None


def carrying(message: type[m.Message]) -> tuple[Topic, ...]:
    """Every topic whose message (or reply) is `message`."""
    return tuple(t for t in TOPICS if message in (t.message, t.reply))


def served_by(service: str) -> tuple[Topic, ...]:
    """The queryables `service` serves."""
    return tuple(t for t in TOPICS if t.kind == QUERYABLE and t.owner == service)


def subscribed_by(service: str) -> tuple[Topic, ...]:
    """The streams `service` listens to."""
    return tuple(t for t in TOPICS if t.kind == STREAM and service in t.users)
