"""The campaign's pure parts: the world distribution, Wilson intervals, failure classes, the resumable log."""

import json
import math

import numpy as np
import pytest

from services.protocol import campaign as cmp
from services.protocol.experiments import EXPERIMENTS, preset
from twin.scenario import check, default


@pytest.fixture(scope="module")
def worlds():
    return [cmp.draw_world(3, i) for i in range(4)]


def test_world_i_depends_only_on_the_seed_and_i(worlds):
    assert cmp.draw_world(3, 3) == worlds[3]  # drawn alone, not after worlds 0..2
    assert cmp.draw_world(4, 3) != worlds[3]
    assert len({w.seed for w in worlds}) == len(worlds)


def test_worlds_move_the_scene_by_centimetres_and_stay_playable(worlds):
    base, d = default(), cmp.WorldDistribution()
    shifts = np.array([np.subtract(w.object.position, base.object.position) for w in worlds])
    assert np.abs(shifts).max() <= d.scene_shift + d.object_shift + 1e-9 and np.abs(shifts).max() > 0.01
    for w in worlds:
        assert d.bar_height[0] <= w.bridge.bar_height <= d.bar_height[1]
        assert d.brightness[0] <= w.render.brightness <= d.brightness[1] and d.noise[0] <= w.render.noise <= d.noise[1]
        for name in ("train", *EXPERIMENTS):
            for sc in preset(name, w):
                check(sc)  # every preset's demonstration plays in every world


def test_targets_land_on_either_side_of_the_transport_axis():
    base = default()
    assert (base.targets["high"].position[1] > base.bridge.position[1]) != (base.targets["low"].position[1] > base.bridge.position[1])
    for swap in (0.0, 1.0):
        w = cmp.draw_world(11, 0, cmp.WorldDistribution(swap_sides=swap))
        assert (w.targets["high"].position[1] > w.bridge.position[1]) == (swap == 0.0)
        assert (w.targets["low"].position[1] > w.bridge.position[1]) == (swap == 1.0)


@pytest.mark.parametrize("k, n, low, high", [(8, 10, 0.4902, 0.9433), (0, 5, 0.0, 0.4345), (20, 20, 0.8389, 1.0),
                                             (1, 2, 0.0945, 0.9055)], ids=["8of10", "0of5", "20of20", "1of2"])
def test_wilson_interval_matches_hand_computed_values(k, n, low, high):
    lo, hi = cmp.wilson(k, n)
    assert lo == pytest.approx(low, abs=1e-4) and hi == pytest.approx(high, abs=1e-4)
    # the formula, written out: (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)
    z, p = 1.959964, k / n
    c, h = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert lo == pytest.approx(max(0.0, (c - h) / (1 + z * z / n)), abs=1e-6)


def test_no_trials_give_no_interval():
    assert all(math.isnan(v) for v in cmp.wilson(0, 0))


def facts(**over):
    base = {"experiment": "infer-goal",
            "demonstration": {"grip": "FG", "transport": "BT", "goal": "low", "bar": True, "occlusion": "after-grasp"},
            "observed": {"grip": "FG", "transport": None, "goal": None},
            "decision": {"goal": "low", "grip": "FG", "transport": "BT", "t_decision": 0.6},
            "plan": {"ok": True, "reason": "ok"},
            "outcome": {"placed_at": "low", "collisions": 0, "contacts": [], "upright": True},
            "success": True, "scene_error_cm": {"object": 0.3, "max": 0.3, "missing": []}, "wall_s": 10.0}
    base.update(over)
    return base


@pytest.mark.parametrize("change, cls, words", [
    (dict(observed={"grip": "PG", "transport": None, "goal": None}), "perception", "saw PG"),
    (dict(observed={"grip": None, "transport": None, "goal": None}), "perception", "never classified"),
    (dict(scene_error_cm={"object": 3.5, "max": 3.5, "missing": []}), "perception", "3.5 cm (object)"),
    (dict(decision={"goal": None, "grip": "FG", "transport": None, "t_decision": None}), "decision", "no complete"),
    (dict(decision={"goal": "high", "grip": "PG", "transport": "AT", "t_decision": 1.0}), "decision", "goal high"),
    (dict(decision={"goal": "low", "grip": "PG", "transport": "BT", "t_decision": 1.0},
          plan={"ok": False, "reason": "palm hits bar"}), "decision", "PG+BT for low"),
    (dict(plan={"ok": False, "reason": "no BT transport path"}, outcome=None), "plan", "no BT transport path"),
    (dict(outcome={"placed_at": None, "collisions": 0, "contacts": [], "upright": True}), "physics", "on no target"),
    (dict(outcome={"placed_at": "low", "collisions": 2, "contacts": ["palm/bar", "a/b"], "upright": True}),
     "physics", "palm/bar"),
], ids=["wrong-grip", "no-grip", "scene", "no-decision", "wrong-goal", "wrong-means", "plan", "fell", "collided"])
def test_each_failure_gets_its_class_and_reason(change, cls, words):
    got, why = cmp.classify(facts(success=False, **change))
    assert got == cls and words in why
    assert cmp.classify(facts()) == (None, "")


FEASIBLE = {"high": {"ok": True, "reason": ""}, "low": {"ok": True, "reason": ""}}


def test_a_world_the_robot_cannot_do_with_full_knowledge_is_not_counted_as_its_failure():
    vp = {"success": False, "class": "perception", "why": "nothing to follow"}
    good = cmp.rows(0, facts(viapoint=vp), FEASIBLE, "cell0")
    bad = cmp.rows(1, facts(success=False, viapoint=vp, plan={"ok": False, "reason": "x"}),
                   {"high": FEASIBLE["high"], "low": {"ok": False, "reason": "no goal posture with full knowledge"}},
                   "cell1")
    assert [r["robot"] for r in good] == ["goal-directed", "via-point"] and bad[0]["class"] == "infeasible"
    s = cmp.summarize(good + bad)["table"]["infer-goal"]
    assert s["goal-directed"]["success"] == 1 and s["goal-directed"]["trials"] == 1
    assert s["goal-directed"]["infeasible"] == 1 and s["via-point"]["failures"]["perception"] == 1


def test_the_log_resumes_a_killed_campaign_dropping_only_the_torn_line(tmp_path):
    path = tmp_path / "trials.jsonl"
    log = cmp.Log(path, seed=1)
    rows = cmp.rows(0, facts(viapoint={"success": True, "class": None, "why": ""}), FEASIBLE, "cell0")
    log.add(rows)
    with path.open("a") as f:
        f.write('{"world": 1, "experiment": "infer-g')  # the kill came mid-write
    again = cmp.Log(path, seed=1)
    assert again.done() == {(0, "infer-goal")} and len(again.trial_lines()) == 2
    again.add(cmp.rows(1, facts(viapoint={"success": True, "class": None, "why": ""}), FEASIBLE, "cell0"))
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert lines[0]["kind"] == "campaign" and len(lines) == 5  # header + two trials' rows, nothing torn
    with pytest.raises(ValueError, match="seed 1"):
        cmp.Log(path, seed=2)


def test_an_experiment_is_done_only_when_both_robots_rows_are_in(tmp_path):
    log = cmp.Log(tmp_path / "t.jsonl", seed=1)
    rows = cmp.rows(0, facts(viapoint={"success": True, "class": None, "why": ""}), FEASIBLE, "cell0")
    log.add(rows[:1])
    assert log.done() == set()
    log.add(rows[1:])
    assert log.done() == {(0, "infer-goal")}


def test_full_knowledge_says_whether_the_goal_has_goal_postures_on_the_true_scene():
    from dataclasses import replace

    from services.commands.campaign import oracle

    assert oracle(default(), "high") == {"ok": True, "reason": ""}
    far = default()
    far = replace(far, targets={**far.targets, "low": replace(far.targets["low"], position=(0.56, 0.17))})
    verdict = oracle(far, "low")  # the low target against the pillar: no FG place posture beside it
    assert not verdict["ok"] and verdict["reason"].startswith("no goal posture with full knowledge")


def test_a_bar_seen_wrongly_is_a_perception_failure_and_the_object_size_is_scored():
    from tests.scenes import scene_message_of
    from twin.scenario import default

    s = default()
    err = cmp.scene_error_cm(scene_message_of(s, object_size=[0.05, 0.05, 0.09], bar=False), s)
    assert err["object_size"] == pytest.approx(1.0) and err["bar_wrong"] and not err["bar_seen"]
    assert cmp.scene_error_cm(scene_message_of(s), s)["bar_wrong"] is False
    f = facts(success=False, scene_error_cm=err)
    assert cmp.classify(f) == ("perception", "saw the bar missing where it was there")


def test_the_scene_error_bench_scores_the_bar_and_the_measured_size():
    from services.bench.scene_error import errors
    from tests.scenes import scene_message_of
    from twin.scenario import default

    s = default()
    e = errors(scene_message_of(s, object_size=[0.05, 0.052, 0.08], bar=False), s)
    assert e["bar_wrong"] == 1.0 and e["object_size_y"] == pytest.approx(0.002) and e["deck_front"] == 0.0
    assert errors(scene_message_of(s), s)["bar_wrong"] == 0.0


def _train_row(k, goal, **over):
    d = ({"grip": "PG", "transport": "AT", "goal": "high", "bar": True, "occlusion": "none"},
         {"grip": "FG", "transport": "BT", "goal": "low", "bar": True, "occlusion": "none"})[k]
    f = facts(experiment="train", demonstration=d, observed={k2: d[k2] for k2 in ("grip", "transport", "goal")},
              decision={"goal": d["goal"], "grip": d["grip"], "transport": d["transport"], "t_decision": 1.0})
    f.update(over)
    r = cmp.rows(4, f, FEASIBLE, "c")[0]
    return {**r, "trial": k}


def test_a_failure_on_links_never_learned_is_classified_at_the_train_trial_that_failed():
    """World 1 of seed 1: train's FG + BT trial found no place posture (R = 0, nothing learned), so
    infer-goal had no FG -> low link and no complete decision; the summary puts it at the plan."""
    no_plan = _train_row(1, "low", success=False, plan={"ok": False, "reason": "forearm hits bar"}, outcome=None)
    assert no_plan["class"] == "plan"
    failed = cmp.rows(4, facts(success=False, decision={"goal": None, "grip": None, "transport": None,
                                                         "t_decision": None}), FEASIBLE, "c")
    log = [_train_row(0, "high"), no_plan]
    got = cmp.attribute_training(failed, log)[0]
    assert got["class"] == "plan" and "train trial 2 (FG+BT to low)" in got["reason"] and "forearm" in got["reason"]
    assert got["own_class"] == "decision" and got["own_reason"] == "no complete decision"
    # a train trial that planned the act (R = 1) and then failed physically taught the link: not to blame
    fell = _train_row(1, "low", success=False, outcome={"placed_at": None, "collisions": 0, "contacts": [],
                                                         "upright": True})
    assert cmp.attribute_training(failed, [_train_row(0, "high"), fell])[0]["class"] == "decision"
    # another goal's train failure is not to blame either, nor is a success touched
    assert cmp.attribute_training(failed, [_train_row(0, "high", success=False, plan={"ok": False, "reason": "x"},
                                                      outcome=None)])[0]["class"] == "decision"
    ok = cmp.rows(4, facts(), FEASIBLE, "c")
    assert cmp.attribute_training(ok, log) == ok


def test_local_cells_share_the_router_and_nothing_else(tmp_path):
    """`--local-cells N`: cell0 is the stack's own environment; every other cell joins its router (and its
    viewer) under its own cell name, run directory, launcher state and links file, so two cells never
    write each other's state or learn into each other's links."""
    from services.commands.campaign import local_cell_env
    from services.commands.demo import stack_env

    base = stack_env(tmp_path / "stack", paced=False, base={})
    envs = [local_cell_env(tmp_path, k, base) for k in range(3)]
    assert [e["MF_CELL"] for e in envs] == ["cell0", "cell1", "cell2"]
    assert envs[0]["MF_RUN_DIR"] == str(tmp_path / "stack")
    for key in ("MF_CELL", "MF_RUN_DIR", "MF_STATE_DIR", "MF_COGNITION_WEIGHTS"):
        assert len({e[key] for e in envs}) == 3, key
    for key in ("MF_ROUTER_PORT", "MF_ZENOH_CONNECT", "MF_ZENOH_MODE", "MF_RERUN_URL", "MF_TWIN_PACED"):
        assert len({e[key] for e in envs}) == 1, key
    assert envs[1]["MF_TWIN_PACED"] == "0"  # a campaign's twin runs as fast as it can, as cell0's


def test_the_campaign_refuses_fewer_than_one_local_cell(tmp_path, capsys):
    from services.commands import campaign

    parser = __import__("argparse").ArgumentParser()
    campaign.add_arguments(parser, "campaign")
    args = parser.parse_args(["--worlds", "1", "--seed", "1", "--out", str(tmp_path), "--local-cells", "0"])
    assert campaign.run(args) == 2
    assert "--local-cells 0" in capsys.readouterr().err
    assert not (tmp_path / "trials.jsonl").exists()  # refused before anything was written
