"""Shared fixtures: one robot model and one posture network for the planner tests (built once)."""

import pytest

from planner import network, robot


@pytest.fixture(scope="session")
def model():
    return robot.load_or_default()


@pytest.fixture(scope="session")
def net(model, tmp_path_factory):
    return network.load_or_build(model, network.NetworkParams(), tmp_path_factory.mktemp("network-cache"))
