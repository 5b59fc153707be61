"""The stream classifier gives, after every frame, exactly the verdicts `classify` gives on all frames so far."""

import numpy as np
import pytest

from services.vision.classify import StreamClassifier, classify
from tests.vision.test_classify_rules import OVER, SCENE, START, UNDER, demo, frame


def _verdicts(c):
    return tuple((v.label, round(v.confidence, 12), v.visible, v.samples) for v in (c.grip, c.transport, c.goal,
                                                                                    c.color)) + (c.goal_pending,)


def _check_every_prefix(obs):
    stream = StreamClassifier(SCENE, 0.08)
    for n, o in enumerate(obs, 1):
        stream.add(o)
        assert _verdicts(stream.result()) == _verdicts(classify(obs[:n], SCENE, 0.08)), f"after frame {n}"


@pytest.mark.parametrize("obs", [
    demo([-0.03, 0, 0.08], OVER),
    demo([-0.04, 0.04, 0.01], UNDER, palm=1400, back=600),
    demo([-0.03, 0, 0.08], OVER, end=[0.45, 0.25, 0.04]),
    [frame(0.1 * i) for i in range(8)],  # the object seen, never a hand
    [frame(0.1 * i, obj=None) for i in range(8)],  # nothing seen
], ids=["PG over the bar", "FG under the bar", "put down elsewhere", "no hand", "no object"])
def test_stream_matches_the_batch_rules_after_every_frame(obs):
    _check_every_prefix(obs)


@pytest.mark.parametrize("seed", range(12))
def test_stream_matches_the_batch_rules_on_noisy_occluded_streams(seed):
    rng = np.random.default_rng(seed)
    base = demo([-0.03, 0, 0.08], OVER) if seed % 2 else demo([-0.04, 0.04, 0.01], UNDER, palm=1400, back=600)
    obs = []
    for o in base + base[-3:] * 3:  # a long rest at the end
        hand = None if rng.random() < 0.2 else (o.hand() if o.hand() is not None else None)
        obj = o.position("object")
        obj = None if obj is None or rng.random() < 0.25 else obj + rng.normal(0, 0.01, 3)
        if hand is not None:
            hand = hand + rng.normal(0, 0.01, 3)
        obs.append(frame(o.t, hand, obj, palm=int(rng.integers(0, 1500)), back=int(rng.integers(1, 1500))))
    _check_every_prefix(obs)


def test_stream_keeps_no_frames_once_the_start_is_fixed():
    stream = StreamClassifier(SCENE, 0.08)
    for i in range(200):
        stream.add(frame(0.1 * i, START + [0.1, 0, 0.1]))
    assert stream.fixed and stream.records == []
    assert stream.result().grip.label == "PG"
