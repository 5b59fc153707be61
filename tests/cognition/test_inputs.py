"""Bad input through the public API is refused with an error naming what was wrong."""

import pytest

from cognition.errors import InputError
from cognition.model import Goal, Model


@pytest.mark.parametrize("call, message", [
    (lambda m: m.set_grip("XX"), "unknown grip"),
    (lambda m: m.set_transport("PG"), "unknown transport"),
    (lambda m: m.set_grip("PG", 1.5), "confidence"),
    (lambda m: m.set_placed("high"), "unknown placed goal"),
    (lambda m: m.set_cue("mauve"), "unknown colour"),
    (lambda m: m.set_reinforcement(2.0), "reinforcement"),
    (lambda m: m.step(-0.1), "duration"),
    (lambda m: m.set_task([Goal("a", 0.1), Goal("a", 0.0)]), "unique"),
    (lambda m: m.set_task([Goal("a", 0.10), Goal("b", 0.11)]), "cannot tell them apart"),
    (lambda m: m.set_task([Goal("a", 3.0)]), "outside the PFC range"),
    (lambda m: m.set_task([Goal("a", 0.1, 1.5)]), "probability"),
], ids=["grip", "transport", "confidence", "placed-without-task", "colour", "R", "duration", "labels",
        "too-close", "height", "probability"])
def test_bad_input_raises_input_error(call, message):
    with pytest.raises(InputError, match=message):
        call(Model())


def test_step_carries_fractions_of_dt_over():
    model = Model()
    for _ in range(4):
        model.step(0.0005)  # a quarter of dt each
    assert model.steps == 1
