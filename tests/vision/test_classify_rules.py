"""The classification rules on hand-made observations (positions in m), one behaviour per test."""

import numpy as np
import pytest

from services.vision.classify import ClassifierParams, classify
from services.vision.observe import Seen, StereoObservation
from services.vision.scene import SceneEstimate, TargetEstimate

SCENE = SceneEstimate(bridge_position=(0.56, 0.0), bar_top=0.18, bar_height=0.16, bridge_x=(0.50, 0.62),
                      targets={"high": TargetEstimate((0.69, 0.07), 0.12), "low": TargetEstimate((0.56, -0.08), 0.004)},
                      object_position=(0.36, 0.0, 0.04), object_color="red", markers_seen=4,
                      object_color_confidence=1.0)
START = np.array([0.36, 0.0, 0.04])


def frame(t, hand=None, obj=START, palm=0, back=1000):
    seen = {"object": Seen("object", None if obj is None else np.asarray(obj, float), (500, 500)),
            "palm": Seen("palm", None if hand is None or not palm else np.asarray(hand, float), (palm, palm)),
            "back": Seen("back", None if hand is None or not back else np.asarray(hand, float), (back, back))}
    return StereoObservation(t, seen, np.zeros((0, 3)), {}, {}, {})


def demo(grasp_offset, path, palm=0, back=1000, end=None):
    """Approach, a grasp pause with the hand at START + grasp_offset, then carry the object along `path`."""
    obs = [frame(0.0, START + [0.3, 0, 0.3]), frame(0.1, START + np.asarray(grasp_offset) * 2)]
    obs += [frame(0.2 + 0.1 * i, START + grasp_offset, palm=palm, back=back) for i in range(3)]
    for i, p in enumerate(path):
        obs.append(frame(0.5 + 0.1 * i, np.asarray(p) + grasp_offset, p, palm=palm, back=back))
    rest = path[-1] if end is None else end
    obs += [frame(2.0 + 0.1 * i, [0.8, 0.1, 0.34], rest) for i in range(5)]
    return obs


OVER = [[0.36, 0, 0.27], [0.45, 0.02, 0.27], [0.56, 0.04, 0.27], [0.69, 0.07, 0.27], [0.69, 0.07, 0.162]]
UNDER = [[0.36, 0, 0.052], [0.45, -0.03, 0.052], [0.52, -0.06, 0.052], [0.56, -0.08, 0.052], [0.56, -0.08, 0.044]]


def test_hand_above_with_its_back_to_the_cameras_is_PG_and_a_path_over_the_bar_AT():
    v = classify(demo([-0.03, 0, 0.08], OVER), SCENE, 0.08)
    assert (v.grip.label, v.transport.label, v.goal.label) == ("PG", "AT", "high")
    assert min(v.grip.confidence, v.transport.confidence, v.goal.confidence) > 0.8


def test_hand_beside_with_its_palm_in_view_is_FG_and_a_path_under_the_bar_BT():
    v = classify(demo([-0.04, 0.04, 0.01], UNDER, palm=1400, back=600), SCENE, 0.08)
    assert (v.grip.label, v.transport.label, v.goal.label) == ("FG", "BT", "low")
    assert min(v.grip.confidence, v.transport.confidence, v.goal.confidence) > 0.8


def test_disagreeing_grip_cues_give_an_uncertain_verdict():
    v = classify(demo([-0.03, 0, 0.08], OVER, palm=1400, back=600), SCENE, 0.08)  # above, but palm seen
    assert v.grip.confidence < ClassifierParams().uncertain_below


def test_a_path_through_the_bar_is_a_transport_without_confidence():
    through = [[0.36, 0, 0.17], [0.5, 0, 0.17], [0.56, 0, 0.17], [0.69, 0.07, 0.17], [0.69, 0.07, 0.162]]
    assert classify(demo([-0.03, 0, 0.08], through), SCENE, 0.08).transport.confidence == 0.0


def test_nothing_seen_after_the_grasp_means_transport_and_goal_not_visible():
    obs = demo([-0.03, 0, 0.08], OVER)[:5]
    obs += [frame(0.5 + 0.1 * i, None, None) for i in range(10)]
    v = classify(obs, SCENE, 0.08)
    assert v.grip.label == "PG"
    assert not v.transport.visible and not v.goal.visible and v.goal.label is None


def test_an_object_set_down_away_from_both_targets_has_no_goal():
    v = classify(demo([-0.03, 0, 0.08], OVER, end=[0.45, 0.25, 0.04]), SCENE, 0.08)
    assert v.goal.visible and v.goal.label is None


def test_an_object_never_seen_gives_only_unseen_verdicts():
    obs = [frame(0.1 * i, [0.5, 0, 0.3], None) for i in range(5)]
    v = classify(obs, SCENE, 0.08)
    assert not (v.grip.visible or v.transport.visible or v.goal.visible)


def test_the_hand_occluding_the_object_before_the_lift_is_not_a_lift():
    # the centroid shifts 2 cm towards the cameras (-x, -y) under the hand: not towards the bridge
    obs = demo([-0.03, 0, 0.08], OVER)
    shifted = START + [-0.02, -0.02, 0.01]
    obs[2:5] = [frame(o.t, o.seen["back"].position, shifted) for o in obs[2:5]]
    assert classify(obs, SCENE, 0.08).grip.label == "PG"


@pytest.mark.parametrize("goal", ["high", "low"])
def test_goal_confidence_falls_with_distance_from_the_target(goal):
    place = SCENE.place_position(goal, 0.08)
    near = classify(demo([-0.03, 0, 0.08], OVER, end=place), SCENE, 0.08).goal
    off = classify(demo([-0.03, 0, 0.08], OVER, end=place + [0.03, 0, 0]), SCENE, 0.08).goal
    assert near.label == off.label == goal
    assert near.confidence > off.confidence
