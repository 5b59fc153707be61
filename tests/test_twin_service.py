"""The twin service on the in-memory bus: stage, demonstrate, execute, stream frames bounded by acks."""

import asyncio
import contextlib

import cv2
import numpy as np
import pytest
import pytest_asyncio

from bus.errors import BadMessage, RemoteError
from bus.fake import FakeNetwork, open_fake_bus
from bus.messages import (Ack, Calibrate, CameraInfo, CheckerboardShown, Clock, DemoDone, Frame, FrameAck, Outcome,
                          PlayDemo, Progress, Reset, Stage, Stop, Trajectory)
from services.nodes.tracking import decode_frame
from services.nodes.twin import TwinConfig, TwinService, build_sim

pytestmark = [pytest.mark.render, pytest.mark.slow]

CFG = TwinConfig(fps=5.0, state_hz=10.0, paced=False, ack_from=("tester",), max_lag=1, ack_timeout=5.0)


@pytest.fixture(scope="module")
def sim():
    return build_sim(CFG)


async def drain(inbox, into: list):
    async for msg in inbox:
        into.append(msg)


class Harness:
    def __init__(self, twin_bus, tester, service):
        self.twin_bus, self.tester, self.service = twin_bus, tester, service


@pytest_asyncio.fixture
async def harness(sim):
    network = FakeNetwork()
    async with open_fake_bus(network, service="twin") as twin_bus, open_fake_bus(network, service="tester") as tester:
        service = TwinService(twin_bus, sim, CFG)
        task = asyncio.create_task(service.run())
        await asyncio.sleep(0.05)
        try:
            yield Harness(twin_bus, tester, service)
        finally:
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task


@pytest.mark.asyncio
async def test_a_demonstration_streams_acknowledged_frames_and_reports_the_goal(harness):
    tester, keys = harness.tester, harness.tester.keys
    frames, clocks, progress, infos = [], [], [], []
    lag = []

    async def consume():
        async for frame in tester.subscribe(keys.twin_frames, Frame):
            frames.append(frame)
            if frame.camera == "right":  # a stereo pair is complete: acknowledge it
                lag.append(frame.index - harness.service.acked.get("tester", -1))
                await tester.publish(keys.frame_ack("tester"), FrameAck(t=frame.t, consumer="tester", index=frame.index))

    tasks = [asyncio.create_task(consume()),
             asyncio.create_task(drain(tester.subscribe(keys.twin_clock, Clock), clocks)),
             asyncio.create_task(drain(tester.subscribe(keys.twin_progress, Progress), progress)),
             asyncio.create_task(drain(tester.subscribe(keys.twin_infos, CameraInfo), infos))]
    await asyncio.sleep(0)
    assert isinstance(await tester.request(keys.twin_stage, Stage(), Ack), Ack)
    done = await tester.request(keys.twin_demo, PlayDemo(lead_in=0.4), DemoDone, timeout=120.0)
    await asyncio.sleep(0.05)
    for task in tasks:
        task.cancel()
    assert done.placed_at == "high"  # the default demonstration: PG, AT, to the high target
    assert done.frames == len({f.index for f in frames})
    # frames every 1/fps of sim time, both cameras per index, consecutive, decodable at the set size
    lefts = [f for f in frames if f.camera == "left"]
    assert [f.index for f in lefts] == list(range(lefts[0].index, lefts[0].index + len(lefts)))
    np.testing.assert_allclose(np.diff([f.t for f in lefts]), 1.0 / CFG.fps, atol=0.005)
    assert lefts[0].encoding == "rgb8"  # the default on one host: raw pixels through shared memory
    img = decode_frame(lefts[0])
    assert img.shape == (CFG.height, CFG.width, 3)
    assert max(lag) <= CFG.max_lag + 1  # never more than max_lag frames ahead of the consumer
    times = [c.t for c in clocks]
    assert times == sorted(times) and times[-1] >= done.duration
    assert {p.activity for p in progress} == {"demonstration"} and max(p.progress for p in progress) == 1.0
    assert {i.camera for i in infos} == {"left", "right"}


@pytest.mark.asyncio
async def test_without_acks_an_unpaced_twin_stops_max_lag_frames_ahead(harness):
    tester, keys = harness.tester, harness.tester.keys
    frames = []
    task = asyncio.create_task(drain(tester.subscribe(keys.twin_frames, Frame), frames))
    await asyncio.sleep(0)
    start = harness.service.index
    request = asyncio.create_task(tester.request(keys.twin_demo, PlayDemo(lead_in=0.0), DemoDone, timeout=60.0))
    await asyncio.sleep(1.5)
    held = {f.index for f in frames}
    acked = harness.service.acked.get("tester", -1)
    assert max(held) - max(acked, start - 1) <= CFG.max_lag + 1  # waiting, not running ahead
    assert not request.done()
    await tester.publish(keys.frame_ack("tester"), FrameAck(t=0.0, consumer="tester", index=10**6))
    done = await request
    assert done.placed_at == "high"
    task.cancel()


@pytest.mark.asyncio
async def test_a_broken_scenario_is_refused_naming_the_key(harness):
    tester = harness.tester
    with pytest.raises(RemoteError, match=r"object\.color"):
        await tester.request(tester.keys.twin_stage, Stage(scenario='[object]\ncolor = "purple"\n'), Ack)


@pytest.mark.asyncio
async def test_a_held_posture_executes_without_collisions_and_is_published(harness, sim):
    from twin.robot import HOME

    tester, keys = harness.tester, harness.tester.keys
    outcomes = []
    task = asyncio.create_task(drain(tester.subscribe(keys.twin_outcome, Outcome), outcomes))
    await tester.publish(keys.frame_ack("tester"), FrameAck(t=0.0, consumer="tester", index=10**6))
    assert isinstance(await tester.request(keys.twin_reset, Reset(), Ack), Ack)
    traj = Trajectory(times=np.array([0.0, 0.5]), q=np.stack([HOME, HOME]))
    outcome = await tester.request(keys.twin_execute, traj, Outcome, timeout=60.0)
    await asyncio.sleep(0.05)
    task.cancel()
    assert outcome.collisions == 0 and outcome.placed_at is None and outcome.upright
    np.testing.assert_allclose(outcome.object_position[:2], sim.scenario.object.position, atol=0.005)
    assert outcomes and outcomes[-1].duration == outcome.duration


@pytest.mark.asyncio
async def test_a_malformed_trajectory_is_refused_naming_the_field(harness):
    tester = harness.tester
    bad = Trajectory(times=np.array([0.0, 0.5, 0.2]), q=np.zeros((3, 6)))
    with pytest.raises(RemoteError, match="times"):
        await tester.request(tester.keys.twin_execute, bad, Outcome, timeout=10.0)


@pytest.mark.parametrize("env, key", [({"MF_TWIN_FPS": "0"}, "MF_TWIN_FPS"), ({"MF_TWIN_SIZE": "big"}, "MF_TWIN_SIZE"),
                                      ({"MF_TWIN_PACED": "yes"}, "MF_TWIN_PACED"),
                                      ({"MF_TWIN_PIPELINE": "on"}, "MF_TWIN_PIPELINE"),
                                      ({"MF_TWIN_ENCODING": "bmp"}, "MF_TWIN_ENCODING"),
                                      ({"MF_TWIN_SIZE": "2000x1500"}, "MF_TWIN_ENCODING: rgb8 frames")],
                         ids=["fps", "size", "paced", "pipeline", "encoding", "raw-too-big"])
def test_bad_environment_is_refused_naming_the_variable(env, key):
    with pytest.raises(ValueError, match=key):
        TwinConfig.from_env(env)


@pytest.mark.asyncio
async def test_calibration_shows_a_findable_checkerboard_in_each_frame(harness):
    tester, keys = harness.tester, harness.tester.keys
    frames = []
    task = asyncio.create_task(drain(tester.subscribe(keys.twin_frames, Frame), frames))
    await asyncio.sleep(0)
    t_before = harness.service.sim.t
    await tester.publish(keys.frame_ack("tester"), FrameAck(t=0.0, consumer="tester", index=10**6))
    reply = await tester.request(keys.twin_calibrate, Calibrate(n=3, seed=1), CheckerboardShown, timeout=60.0)
    await asyncio.sleep(0.05)
    task.cancel()
    assert harness.service.sim.t == t_before  # sim time stood still
    assert len(frames) == 6
    assert sorted({f.index for f in frames}) == list(range(reply.first, reply.last + 1))  # typed, not a note
    for frame in frames:
        gray = cv2.cvtColor(decode_frame(frame), cv2.COLOR_RGB2GRAY)
        found, _ = cv2.findChessboardCorners(gray, (7, 5))
        assert found, (frame.camera, frame.index)


@pytest.mark.asyncio
async def test_paced_time_does_not_run_ahead_of_the_wall_clock(sim):
    import time

    network = FakeNetwork()
    async with open_fake_bus(network, service="twin") as twin_bus:
        service = TwinService(twin_bus, sim, TwinConfig(fps=5.0, paced=True))
        t0, wall0 = sim.t, time.perf_counter()
        await service._play(lambda: False, 0.6)
        assert sim.t - t0 == pytest.approx(0.6, abs=sim.dt)
        assert time.perf_counter() - wall0 >= 0.6 - 0.02  # real-time factor at most 1


@pytest.mark.asyncio
async def test_an_impossible_demonstration_is_refused_and_the_twin_stays_usable(harness):
    tester, keys = harness.tester, harness.tester.keys
    toml = '[demonstration]\ngrip = "PG"\ntransport = "BT"\ngoal = "low"\n'
    await tester.request(keys.twin_stage, Stage(scenario=toml), Ack, timeout=30.0)
    with pytest.raises(RemoteError, match="hits bar"):
        await tester.request(keys.twin_demo, PlayDemo(), DemoDone, timeout=30.0)
    assert isinstance(await tester.request(keys.twin_stage, Stage(), Ack, timeout=30.0), Ack)
    assert harness.service.sim.activity().kind == "idle"


async def _execute_held_posture(harness, seconds: float):
    """Start executing HOME held for `seconds` (s); return the request task once the execution moves."""
    from twin.robot import HOME

    tester, keys = harness.tester, harness.tester.keys
    await tester.publish(keys.frame_ack("tester"), FrameAck(t=0.0, consumer="tester", index=10**6))
    progress = tester.subscribe(keys.twin_progress, Progress)
    await asyncio.sleep(0)
    traj = Trajectory(times=np.array([0.0, seconds]), q=np.stack([HOME, HOME]))
    task = asyncio.create_task(tester.request(keys.twin_execute, traj, Outcome, timeout=120.0))
    async for p in progress:  # a condition, not a sleep: the execution has begun
        if p.activity == "execution":
            break
    progress.close()
    return task


@pytest.mark.asyncio
@pytest.mark.parametrize("command", ["reset", "stop", "stage"])
async def test_a_reset_stop_or_stage_preempts_a_running_execution_and_is_answered_at_once(harness, command):
    import time

    tester, keys = harness.tester, harness.tester.keys
    execution = await _execute_held_posture(harness, 20.0)
    request = {"reset": (keys.twin_reset, Reset()), "stop": (keys.twin_stop, Stop()),
               "stage": (keys.twin_stage, Stage())}[command]
    wall = time.perf_counter()
    await tester.request(*request, Ack, timeout=30.0)
    answered = time.perf_counter() - wall
    outcome = await asyncio.wait_for(execution, 5.0)
    assert outcome.preempted and outcome.preempted_by == command
    assert outcome.duration < 20.0  # it ended early, where the physics was
    assert answered < 2.0, f"{command} took {answered:.3f} s"  # not the 20 s of the trajectory
    assert harness.service.sim.activity().kind == "idle"


@pytest.mark.asyncio
async def test_an_execution_queued_before_a_reset_is_preempted_before_it_begins(harness):
    from twin.robot import HOME

    tester, keys = harness.tester, harness.tester.keys
    running = await _execute_held_posture(harness, 20.0)
    queued = asyncio.create_task(tester.request(
        keys.twin_execute, Trajectory(times=np.array([0.0, 20.0]), q=np.stack([HOME, HOME])), Outcome, timeout=60.0))
    await asyncio.sleep(0.05)  # let the second request reach the twin's queue before the reset
    await tester.request(keys.twin_reset, Reset(), Ack, timeout=30.0)
    assert (await asyncio.wait_for(running, 5.0)).preempted_by == "reset"
    with pytest.raises(RemoteError, match="Preempted.*before it began"):
        await asyncio.wait_for(queued, 5.0)


@pytest.mark.parametrize("times, match", [([0.0, 1e6], "lasts 1e\\+06 s, at most 60 s"),
                                          (np.linspace(0.0, 50.0, 3001), "3001 samples, at most 2048")],
                         ids=["duration", "samples"])
def test_an_oversized_trajectory_is_refused_before_any_physics_naming_the_cap(sim, times, match):
    from twin import execution
    from twin.robot import HOME

    times = np.asarray(times, float)
    traj = execution.Trajectory(times=times, q=np.repeat(HOME[None], len(times), axis=0))
    with pytest.raises(execution.ExecutionError, match=match):  # the library's own guard (in-process callers)
        execution.validate(traj, sim.robot)
    with pytest.raises(BadMessage, match="exceed"):  # and the message boundary: it never reaches the twin
        Trajectory(times=times, q=np.repeat(HOME[None], len(times), axis=0))


@pytest.mark.asyncio
@pytest.mark.parametrize("max_lag,ack_late,pipeline", [(0, False, True), (2, True, True), (1, True, False)],
                         ids=["lag0-prompt", "lag2-late-acks", "no-pipeline"])
async def test_the_frame_pipeline_keeps_every_pair_in_order_within_the_window(sim, max_lag, ack_late, pipeline):
    """Issue 15: pairs rendered while physics goes on are published later, but every index arrives once
    per camera, in order, at its sim time, and never more than max_lag pairs ahead of the acks (lag 0
    included: the pending pair goes out before the twin waits for its ack)."""
    cfg = TwinConfig(fps=5.0, state_hz=10.0, paced=False, ack_from=("tester",), max_lag=max_lag, ack_timeout=30.0,
                     pipeline=pipeline)
    network = FakeNetwork()
    async with open_fake_bus(network, service="twin") as twin_bus, open_fake_bus(network, service="tester") as tester:
        service = TwinService(twin_bus, sim, cfg)
        task = asyncio.create_task(service.run())
        keys, arrivals, ahead = tester.keys, [], []
        acked = [-1]

        async def ack(frame):
            acked[0] = frame.index
            await tester.publish(keys.frame_ack("tester"), FrameAck(t=frame.t, consumer="tester", index=frame.index))

        async def consume():
            last = None
            async for frame in tester.subscribe(keys.twin_frames, Frame):
                arrivals.append((frame.index, frame.camera, frame.t))
                if frame.camera == "left":
                    ahead.append(frame.index - acked[0])
                    if ack_late and last is not None:  # the previous pair, only once this one comes
                        await ack(last)
                if frame.camera == "right":
                    if ack_late:
                        last = frame
                    else:
                        await ack(frame)

        consumer = asyncio.create_task(consume())
        await asyncio.sleep(0)  # run() declares the queryables as it starts
        try:
            await tester.request(keys.twin_stage, Stage(), Ack, timeout=60.0)
            first = service.index
            done = await tester.request(keys.twin_demo, PlayDemo(lead_in=0.2), DemoDone, timeout=120.0)
            async with asyncio.timeout(30.0):  # a lost frame fails here, not by hanging
                while len(arrivals) < 2 * done.frames:  # noqa: ASYNC110 - the fake bus delivers on the loop
                    await asyncio.sleep(0.01)
        finally:
            consumer.cancel()
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
    indices = list(range(first, first + done.frames))
    assert [(i, c) for i, c, _ in arrivals] == [(i, c) for i in indices for c in ("left", "right")]
    assert all(arrivals[k][2] == arrivals[k + 1][2] for k in range(0, len(arrivals), 2))  # a pair, one sim time
    np.testing.assert_allclose(np.diff([t for _, _, t in arrivals[::2]]), 1.0 / cfg.fps, atol=sim.dt / 2)
    assert max(ahead) <= max_lag + 1  # the window: a new pair never more than max_lag past the last ack
    assert service.costs.frames == done.frames and service.costs.ack_wait_s >= 0.0
