"""The one module that names every bus key: `mf/<cell>/<service>/<topic>`, health `mf/<cell>/health/<service>`.

A key is named after the service that publishes it (or serves it, for queryables); its consumers use the
same name. To add a key, add one property (or a method for keys with a parameter) to `Keys` next to its
service's others. Services get their `Keys` from the bus (`bus.keys`), built from MF_CELL.

Request/reply keys (served by a queryable) are marked "queryable" below.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from bus.config import DEFAULT_CELL
from bus.errors import BusConfigError, BusError

ROOT = "mf"
HEALTH = "health"
CHUNK_RE = re.compile(r"[A-Za-z0-9_\-.]+")  # use fullmatch ("$" would accept a trailing newline)


def _chunk(name: str, what: str) -> str:
    if not isinstance(name, str) or not CHUNK_RE.fullmatch(name):
        raise BusConfigError(f"{what}: {name!r} is not a key chunk (letters, digits, '_', '-', '.')")
    return name


@dataclass(frozen=True)
class Keys:
    """Every key of one cell. `Keys("cell0").twin_clock == "mf/cell0/twin/clock"`."""

    cell: str = DEFAULT_CELL

    def __post_init__(self) -> None:
        _chunk(self.cell, "cell")

    def key(self, service: str, *topic: str) -> str:
        """`mf/<cell>/<service>/<topic...>`; each chunk validated (no wildcards, no '/')."""
        chunks = [_chunk(service, "service")] + [_chunk(t, "topic") for t in topic]
        return "/".join((ROOT, self.cell, *chunks))

    # -- everything of the cell, for `mirrorfield topic list` and recorders
    @property
    def everything(self) -> str:
        return f"{ROOT}/{self.cell}/**"

    # -- health (liveliness tokens)
    def health(self, service: str) -> str:
        """The prefix of `service`'s health tokens (each token adds /<pid>/<zenoh id>, bus/health.py)."""
        return self.key(HEALTH, service)

    def health_token(self, service: str, pid: int, zid: str) -> str:
        """The liveliness token of one process of `service`: which pid and which zenoh session hold it."""
        return self.key(HEALTH, service, str(int(pid)), zid)

    @property
    def health_all(self) -> str:
        return f"{ROOT}/{self.cell}/{HEALTH}/**"

    # -- twin: owns sim time, stages scenarios, plays demonstrations, executes trajectories
    @property
    def twin_clock(self) -> str:
        return self.key("twin", "clock")

    @property
    def twin_state(self) -> str:
        return self.key("twin", "state")

    @property
    def twin_outcome(self) -> str:
        return self.key("twin", "outcome")

    @property
    def twin_stage(self) -> str:  # queryable: stage a scenario
        return self.key("twin", "stage")

    @property
    def twin_reset(self) -> str:  # queryable: reset the object to its start pose
        return self.key("twin", "reset")

    @property
    def twin_demo(self) -> str:  # queryable: play the demonstration
        return self.key("twin", "demo")

    @property
    def twin_execute(self) -> str:  # queryable: execute a trajectory
        return self.key("twin", "execute")

    @property
    def twin_stop(self) -> str:  # queryable: end the running activity now (Stop -> Ack)
        return self.key("twin", "stop")

    @property
    def twin_calibrate(self) -> str:  # queryable: checkerboard frames for stereo calibration
        return self.key("twin", "calibrate")

    @property
    def twin_progress(self) -> str:
        return self.key("twin", "progress")

    def twin_frame(self, camera: str) -> str:  # rendered stereo frames, per camera name
        return self.key("twin", "frame", camera)

    @property
    def twin_frames(self) -> str:  # every twin camera's frames (subscribe)
        return f"{ROOT}/{self.cell}/twin/frame/*"

    def twin_info(self, camera: str) -> str:  # the true CameraInfo of each twin camera
        return self.key("twin", "info", camera)

    @property
    def twin_infos(self) -> str:
        return f"{ROOT}/{self.cell}/twin/info/*"

    def frame_ack(self, service: str) -> str:  # a consumer's FrameAck, which an unpaced twin waits for
        return self.key(service, "frame_ack")

    @property
    def frame_acks(self) -> str:
        return f"{ROOT}/{self.cell}/*/frame_ack"

    # -- camera: encoded frames per camera name, and each camera's intrinsics/pose
    def camera_frame(self, camera: str) -> str:
        return self.key("camera", "frame", camera)

    @property
    def camera_frames(self) -> str:  # every camera's frames (subscribe)
        return f"{ROOT}/{self.cell}/camera/frame/*"

    def camera_info(self, camera: str) -> str:
        return self.key("camera", "info", camera)

    @property
    def camera_infos(self) -> str:
        return f"{ROOT}/{self.cell}/camera/info/*"

    # -- tracking: per-frame evidence, the estimated scene, calibration
    @property
    def tracking_evidence(self) -> str:
        return self.key("tracking", "evidence")

    @property
    def tracking_scene(self) -> str:
        return self.key("tracking", "scene")

    @property
    def tracking_scene_query(self) -> str:  # queryable: the current scene estimate
        return self.key("tracking", "scene_query")

    @property
    def tracking_trial(self) -> str:  # queryable: a trial starts (TrialStart: forget scene and demonstration)
        return self.key("tracking", "trial")

    @property
    def tracking_calibration(self) -> str:  # queryable: calibrate the stereo pair
        return self.key("tracking", "calibration")

    # -- cognition: the decision, field snapshots for telemetry
    @property
    def cognition_decision(self) -> str:
        return self.key("cognition", "decision")

    @property
    def cognition_fields(self) -> str:
        return self.key("cognition", "fields")

    @property
    def cognition_trial(self) -> str:  # queryable: a trial starts (TrialStart: fields at rest, which links)
        return self.key("cognition", "trial")

    # cognition's reinforcement input is planner_reinforcement (keys are named by their publisher)

    # -- planner: covert planning on request, reinforcement R(t), telemetry
    @property
    def planner_plan(self) -> str:  # queryable: plan a trajectory
        return self.key("planner", "plan")

    @property
    def planner_reinforcement(self) -> str:
        return self.key("planner", "reinforcement")

    @property
    def planner_telemetry(self) -> str:
        return self.key("planner", "telemetry")

    # -- trial: protocol events
    @property
    def trial_events(self) -> str:
        return self.key("trial", "events")

    @property
    def trial_run(self) -> str:  # queryable: run one experiment (RunExperiment -> ExperimentReport)
        return self.key("trial", "run")

    # -- bench (services/bench/bus.py)
    def bench(self, topic: str) -> str:
        return self.key("bench", topic)


def check_expr(expr: str) -> str:
    """A key expression as zenoh accepts it (the subset the bus uses): non-empty chunks, `*` and `**` only
    as whole chunks, no `**/**`. BusError naming the expression otherwise."""
    chunks = expr.split("/") if isinstance(expr, str) else [""]
    for i, chunk in enumerate(chunks):
        bad = (not chunk or ("*" in chunk and chunk not in ("*", "**"))
               or (chunk == "**" and i > 0 and chunks[i - 1] == "**"))
        if bad:
            raise BusError(f"invalid key expression {expr!r}")
    return expr


def parse(key: str) -> tuple[str, str, str]:
    """`mf/<cell>/<service>/<topic...>` -> (cell, service, topic); BusConfigError for anything else."""
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != ROOT:
        raise BusConfigError(f"key {key!r} is not of the form {ROOT}/<cell>/<service>/<topic>")
    return parts[1], parts[2], "/".join(parts[3:])
