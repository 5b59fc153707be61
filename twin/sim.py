"""The whole twin in one object: world, robot, cameras, demonstrator, and one activity at a time.

The twin service drives this (twin.sim knows nothing of the bus): `stage` builds a scenario's world,
`start_demonstration` / `start_execution` begin an activity, `advance(seconds)` steps physics in whole
steps of dt and reports the activity's state, `capture` renders the stereo pair. Simulation time `t`
and the step count are the twin's clock (ARCHITECTURE.md section 4): they only move in `advance`, so
the same calls give the same states, frames and outcomes whatever the machine's load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from twin import cameras, execution
from twin.demonstrator import Demonstrator
from twin.robot import HOME, build_robot
from twin.scenario import Scenario
from twin.world import World, WorldError


@dataclass(frozen=True)
class Activity:
    """What the twin is doing: kind idle | demonstration | execution, its progress in [0, 1], the phase."""

    kind: str
    progress: float
    phase: str
    done: bool


IDLE = Activity("idle", 0.0, "idle", True)
# How far (rad, any arm joint) the arm may be from a resumed trajectory's first posture: the PD drives
# hold the end of the last act within about 0.01 rad (twin/execution.py's tracking error at rest).
RESUME_TOLERANCE = 0.05


class TwinSim:
    """One staged scenario with the robot at HOME, the stereo pair and the demonstrator."""

    def __init__(self, scenario: Scenario, rig: cameras.StereoRig = cameras.StereoRig()):
        self.rig = rig
        self.t, self.steps, self.frames = 0.0, 0, 0
        self.stage(scenario)

    def stage(self, scenario: Scenario) -> None:
        """Build `scenario`'s world anew (robot at HOME, open hand, object at its start); time goes on."""
        self.world = World(scenario)
        self._staged_frames = 0  # frames since staging: the noise draw's index (independent of earlier trials)
        self.robot = build_robot(self.world.scene)
        self.cameras = cameras.StereoCameras(self.world.scene, self.rig)
        self.demonstrator = Demonstrator(self.world, cameras.occluder_pose(self.rig))
        self.checkerboard = cameras.StagedCheckerboard(self.world.scene)
        self._activity: str = "idle"
        self._demo_t = 0.0
        self._execution: execution.Execution | None = None
        self.last_outcome: execution.Outcome | None = None

    @property
    def scenario(self) -> Scenario:
        return self.world.scenario

    @property
    def dt(self) -> float:
        return self.world.dt

    def reset(self) -> None:
        """Object back at its start at rest, the robot's bridge, occluder away, robot at HOME; idle."""
        from twin import hand

        self.world.reset()
        self.robot.reset(HOME, hand.OPEN)
        self._activity, self._execution = "idle", None

    def check_demonstration(self) -> None:
        """Raise DemonstrationError now if the staged demonstration cannot be played (nothing moves)."""
        from twin import demo_plan
        from twin.demonstrator import DemonstrationError, playable

        try:
            playable(self.scenario)
        except demo_plan.ClearanceError as exc:
            raise DemonstrationError(str(exc)) from exc

    def start_demonstration(self) -> float:
        """Begin the scenario's demonstration (DemonstrationError if impossible); returns its duration (s)."""
        self._require_idle("a demonstration")
        self.world.reset()
        plan = self.demonstrator.start()
        self._activity, self._demo_t = "demonstration", 0.0
        return plan.duration

    def start_execution(self, traj: execution.Trajectory, color: str | None = None, resume: bool = False) -> float:
        """Begin executing `traj` carrying the object of colour `color` (default act 0's) from the objects'
        starts; `resume` (act k > 0 of a sequence) goes on from the world as it is instead, the arm where
        the last act left it (ExecutionError if the trajectory starts elsewhere). ExecutionError if
        malformed; returns its duration (s)."""
        self._require_idle("an execution")
        color = color or self.scenario.object.color
        if color not in self.world.objects:
            raise execution.ExecutionError(f"object: no {color} object in the staged world "
                                           f"(objects: {', '.join(self.world.objects)})")
        if resume:
            q0 = np.asarray(traj.q, float)[0]
            off = float(np.abs(self.robot.arm_q - q0).max()) if q0.shape == (6,) else math.inf
            if off > RESUME_TOLERANCE:
                raise execution.ExecutionError(f"resume: the trajectory starts {off:.3f} rad from where the arm "
                                               f"is (at most {RESUME_TOLERANCE} rad): plan it from the last act's end")
        else:
            self.world.reset()
        others = tuple(e for c, e in self.world.objects.items() if c != color)
        self._execution = execution.Execution(self.world.scene, self.robot, self.world.objects[color], self.scenario,
                                              traj, others=others, size=self.scenario.object_of(color).size)
        self._activity = "execution"
        return traj.duration

    def _require_idle(self, what: str) -> None:
        if self._activity != "idle":
            raise WorldError(f"cannot start {what}: the twin is busy with a {self._activity}")

    def activity(self) -> Activity:
        if self._activity == "demonstration":
            plan = self.demonstrator.plan
            done = self._demo_t >= plan.duration
            return Activity("demonstration", min(self._demo_t / plan.duration, 1.0),
                            "done" if done else plan.segment_at(self._demo_t).phase, done)
        if self._activity == "execution":
            run = self._execution
            return Activity("execution", run.progress, "settling" if run.t >= run.traj.duration else "moving", run.done)
        return IDLE

    def advance(self, seconds: float) -> Activity:
        """Step physics for `seconds` of sim time (whole steps, at least one) and drive the activity."""
        n = max(1, math.ceil(seconds / self.dt - 1e-9))
        for _ in range(n):
            if self._activity == "demonstration":
                self.demonstrator.update(self._demo_t)
                self.world.step()
                self._demo_t += self.dt
            elif self._activity == "execution" and not self._execution.done:
                self._execution.step()
            else:
                self.robot.compensate_gravity()
                self.world.step()
            self.steps += 1
            self.t = self.steps * self.dt
        return self.activity()

    def finish(self, preempted_by: str | None = None) -> Activity:
        """Close the activity (an execution's outcome lands in `last_outcome`: the final one when it is done,
        else what the physics says now, marked preempted by `preempted_by`); now idle."""
        act = self.activity()
        if act.kind == "execution":
            outcome = (self._execution.outcome() if act.done
                       else self._execution.outcome(preempted_by=preempted_by or "stop"))
            self.last_outcome = replace(outcome, objects=self.world.rests())
        self._activity, self._execution = "idle", None
        return act

    def calibration_images(self, n: int, seed: int = 0):
        """The checkerboard in `n` poses facing the pair (sim time stands still): yields (world corners
        (N, 3), images) per pose, then parks the board. Only while idle."""
        self._require_idle("a calibration")
        try:
            for pose in cameras.calibration_poses(self.rig, n, seed):
                corners = self.checkerboard.stage(pose)
                yield corners, self.capture()
        finally:
            self.checkerboard.park()

    def placed_at(self) -> str | None:
        """The target the object rests on now (layout footprints and surfaces), or None."""
        return execution.target_at(self.scenario, self.world.object.get_pose(), 0.01)

    def capture(self) -> dict[str, np.ndarray]:
        """Render the stereo pair now: camera name -> uint8 RGB image, with the scenario's [render] noise;
        counts frames."""
        return self.begin_capture().images()

    def begin_capture(self) -> "Capture":
        """Render the stereo pair of the scene as it is now, while the caller goes on (physics may advance):
        `.images()` waits for the pictures (the same as `capture()` now would give). Counts frames; one
        capture at a time (take its images before the next begins)."""
        self.cameras.submit()
        capture = Capture(self, self._staged_frames)
        self.frames += 1
        self._staged_frames += 1
        return capture


class Capture:
    """A stereo pair being rendered (TwinSim.begin_capture): `images()` once, with the noise of its frame."""

    def __init__(self, sim: TwinSim, frame: int):
        self._sim, self._frame, self._images = sim, frame, None

    def images(self) -> dict[str, np.ndarray]:
        if self._images is None:
            sim = self._sim
            self._images = add_noise(sim.cameras.collect(), sim.scenario.render.noise, sim.scenario.seed, self._frame)
        return self._images


def add_noise(images: dict[str, np.ndarray], sigma: float, seed: int, frame: int) -> dict[str, np.ndarray]:
    """Zero-mean Gaussian pixel noise of `sigma` 8-bit levels on every channel, clipped to [0, 255]; the
    draw depends only on (seed, frame, camera order), so the same trial renders the same noisy frames.

    Each value is round(pixel + sigma z), z standard normal, clipped: the draw is float32 (numpy's
    ziggurat in single precision: sigma <= 6 levels needs no more than its 24-bit mantissa), scaled and
    shifted in place in that one buffer, then clipped and cast once into uint8, with no float64
    temporaries. Measured on a 640 x 480 x 3 image (CPU ms per image, one process, load 1-min 4.6):
    float64 normal + rint + clip + astype 17.3 -> 10.0 (the draw itself is 9 of it). The draw differs
    from the float64 one this replaced (same distribution, other pixel values): a campaign world with
    noise renders other noisy pixels than before; the default scene has noise 0 and is untouched."""
    if sigma <= 0.0:
        return images
    rng = np.random.default_rng([seed, frame])
    out = {}
    for name, img in images.items():
        noisy = rng.standard_normal(img.shape, dtype=np.float32)
        noisy *= np.float32(sigma)
        noisy += img
        np.clip(noisy, 0.0, 255.0, out=noisy)
        out[name] = np.rint(noisy, out=noisy).astype(np.uint8)
    return out
