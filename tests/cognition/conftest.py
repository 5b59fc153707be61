"""Shared fixtures: a model trained on both demonstrations (the paper's 'previous trials')."""

import pytest

from cognition.model import Model
from cognition.trials import train


@pytest.fixture(scope="module")
def trained() -> Model:
    model = Model()
    train(model)
    return model
