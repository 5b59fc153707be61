"""The cognition service: model time from message timestamps, decisions out, weights saved, bad input counted."""

import asyncio

import pytest

from bus.fake import FakeNetwork, open_fake_bus
from bus.messages import Decision, Evidence, FieldSnapshot, Reinforcement, Scene, TrialStart
from cognition.errors import NoLinks
from services.nodes.cognition import CognitionConfig, CognitionService, serve

FPS = 25.0


def scene(t: float = 0.0, color: str = "red") -> Scene:
    return Scene(t=t, bridge_position=[0.55, 0.0], bar_height=0.16, bar_top=0.18,
                 targets={"high": [0.55, 0.22, 0.12], "low": [0.62, 0.22, 0.0]}, object_position=[0.55, -0.25],
                 object_color=color, markers_seen=4)


def evidence(i: int, t: float, grip=None, transport=None, goal=None, color="red") -> Evidence:
    return Evidence(t=t, index=i, grip=grip, grip_confidence=0.9 if grip else 0.0, grip_visible=grip is not None,
                    transport=transport, transport_confidence=0.9 if transport else 0.0,
                    transport_visible=transport is not None, goal=goal, goal_confidence=0.9 if goal else 0.0,
                    goal_visible=goal is not None, color=color, color_confidence=1.0, hand=None, object=None)


def demonstration(t0: float, grip, transport, goal, end: float = 2.2):
    """Evidence frames at 25 Hz: grasp 0.3-0.8 s, transport 0.8-1.3 s, placed 1.3-1.8 s (trials.py timing)."""
    frames, i, t = [], 0, 0.0
    while t < end:
        g = grip if 0.3 <= t < 0.8 else None
        tr = transport if 0.8 <= t < 1.3 else None
        go = goal if 1.3 <= t < 1.8 else None
        frames.append(evidence(i, t0 + t, g, tr, go))
        i, t = i + 1, round(t + 1 / FPS, 9)
    return frames


def run(service: CognitionService, messages):
    out = []
    for msg in messages:
        out += service.handle(msg)
    return out


def test_copy_means_decision_learning_and_saved_weights(tmp_path):
    cfg = CognitionConfig(weights_path=str(tmp_path / "w.npz"))
    svc = CognitionService(cfg)
    out = run(svc, [scene(10.0)] + demonstration(10.0, "PG", "AT", "high"))
    decisions = [m for m in out if isinstance(m, Decision)]
    final = decisions[-1]
    assert (final.goal, final.grip, final.transport, final.complete) == ("high", "PG", "AT", True)
    assert 10.8 < final.t_grip < 11.3  # sim time, not model time
    run(svc, [Reinforcement(t=12.2, r=1.0), Reinforcement(t=12.7, r=0.0)])
    assert svc.counters["saves"] == 1 and (tmp_path / "w.npz").exists()
    restarted = CognitionService(cfg)
    assert restarted.model.weights["PFC-PF"].rank == 1
    assert restarted.counters["weights_unreadable"] == 0


def test_without_reinforcement_nothing_is_saved(tmp_path):
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    run(svc, [scene(0.0)] + demonstration(0.0, "PG", "AT", "high"))
    assert svc.counters["saves"] == 0 and not (tmp_path / "w.npz").exists()


def test_snapshots_are_rate_limited_in_sim_time(tmp_path):
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz"), snapshot_period=0.1))
    out = run(svc, [scene(0.0)] + demonstration(0.0, "FG", None, None, end=2.0))
    snaps = [m for m in out if isinstance(m, FieldSnapshot)]
    assert 18 <= len(snaps) <= 21
    assert snaps[0].u.shape == (7, 64) and snaps[0].fields[2] == "PF"


def test_decisions_follow_timestamps_not_arrival_pace(tmp_path):
    msgs = [scene(0.0)] + demonstration(0.0, "PG", "AT", "high")
    a = [m for m in run(CognitionService(CognitionConfig(str(tmp_path / "a.npz")), incarnation="one"), msgs)
         if isinstance(m, Decision)]
    b = [m for m in run(CognitionService(CognitionConfig(str(tmp_path / "b.npz")), incarnation="one"), msgs)
         if isinstance(m, Decision)]
    assert a == b


def test_a_goal_that_is_no_target_is_counted_and_dropped(tmp_path):
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    bad = Evidence(t=0.5, index=3, grip=None, grip_confidence=0.0, grip_visible=False, transport=None,
                   transport_confidence=0.0, transport_visible=False, goal="high", goal_confidence=1.0,
                   goal_visible=True, color="red", color_confidence=1.0, hand=None, object=None)
    bad_scene = Scene(t=0.0, bridge_position=[0.5, 0.0], bar_height=0.16, bar_top=0.18,
                      targets={"high": [0.5, 0.2, 2.0]}, object_position=None, object_color=None, markers_seen=1)
    run(svc, [bad_scene, bad])   # height 2 m cannot be a PFC goal: the task stays empty, "high" unknown
    assert svc.counters["bad_Scene"] == 1 and svc.counters["bad_Evidence"] == 1
    out = run(svc, [scene(1.0)] + demonstration(1.0, "PG", "AT", "high"))
    assert [m for m in out if isinstance(m, Decision)][-1].complete


@pytest.mark.asyncio
async def test_service_on_the_fake_bus_survives_garbage_and_decides(tmp_path):
    network = FakeNetwork()
    svc = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    async with (open_fake_bus(network, service="cognition") as cbus,
                open_fake_bus(network, service="tracking") as tb):
        keys = tb.keys
        decisions = tb.subscribe(keys.cognition_decision, Decision)
        task = asyncio.create_task(serve(cbus, svc))
        await asyncio.sleep(0.01)
        tb.put_raw(keys.tracking_evidence, b"\x93not msgpack at all")
        await tb.publish(keys.tracking_scene, scene(0.0))
        await asyncio.sleep(0.01)
        for ev in demonstration(0.0, "FG", "BT", "low"):
            await tb.publish(keys.tracking_evidence, ev)
        last = None
        for _ in range(50):
            try:
                last = await asyncio.wait_for(decisions.__anext__(), 2.0)
            except asyncio.TimeoutError:
                break
            if last.complete:
                break
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        assert last is not None and (last.goal, last.grip, last.transport) == ("low", "FG", "BT")
        assert cbus.bad_counts.get(keys.tracking_evidence) == 1


def test_config_from_env_reads_and_checks_numbers():
    cfg = CognitionConfig.from_env({"MF_COGNITION_WEIGHTS": "/x/w.npz", "MF_COGNITION_SNAPSHOT_HZ": "10"})
    assert cfg.weights_path == "/x/w.npz" and cfg.snapshot_period == pytest.approx(0.1)
    with pytest.raises(ValueError, match="SNAPSHOT_HZ"):
        CognitionConfig.from_env({"MF_COGNITION_SNAPSHOT_HZ": "fast"})


def _learn_once(svc: CognitionService, t0: float) -> None:
    run(svc, [scene(t0)] + demonstration(t0, "PG", "AT", "high")
        + [Reinforcement(t=t0 + 2.2, r=1.0), Reinforcement(t=t0 + 2.7, r=0.0)])


def test_trial_start_takes_naive_persisted_or_kept_links(tmp_path):
    cfg = CognitionConfig(weights_path=str(tmp_path / "w.npz"))
    svc = CognitionService(cfg)
    with pytest.raises(NoLinks, match="no links persisted"):
        svc.start_trial(TrialStart(trial=1, experiment="infer-goal", weights="links"))
    svc.start_trial(TrialStart(trial=1, experiment="train", weights="naive", persist=True))
    _learn_once(svc, 0.0)
    assert (tmp_path / "w.npz").exists() and svc.model.weights["PFC-PF"].rank == 1
    svc.start_trial(TrialStart(trial=2, experiment="copy-means", weights="naive"))
    assert svc.model.weights["PFC-PF"].rank == 0
    _learn_once(svc, 10.0)  # persist False: learns, but leaves the file alone
    assert svc.counters["saves"] == 1
    svc.start_trial(TrialStart(trial=3, experiment="infer-goal", weights="links"))
    assert svc.model.weights["PFC-PF"].rank == 1
    svc.start_trial(TrialStart(trial=4, experiment="goal-override", weights="keep"))
    assert svc.model.weights["PFC-PF"].rank == 1 and svc.model.engine.max_u().max() < 0


def test_the_scene_preshapes_with_the_memorized_goal_probabilities(tmp_path):
    service = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    service.model.goal_counts = {"low": 3.0, "high": 1.0}
    service.handle(scene(0.0))
    p = {g.label: g.probability for g in service.model.goals}
    assert p == pytest.approx({"high": 2 / 6, "low": 4 / 6})


def test_the_cue_field_knows_the_colours_vision_reports(tmp_path):
    from services.vision.pipeline import OBJECT_COLORS

    service = CognitionService(CognitionConfig(weights_path=str(tmp_path / "w.npz")))
    assert service.model.layout.colours == OBJECT_COLORS
    from cognition.params import ModelParams

    assert ModelParams().colours == OBJECT_COLORS        # the library's default agrees with the palette
