"""Fixtures: a pair of connected buses, on the in-memory fake or on real zenoh through a router."""

from __future__ import annotations

import pytest
import pytest_asyncio
import zenoh

from bus.config import BusConfig
from bus.fake import FakeNetwork, open_fake_bus
from bus.session import open_bus
from tests.bus.bus_testing import Pair, free_port


@pytest.fixture(scope="module")
def router_endpoint():
    """A zenoh router in this process on a random loopback port (one per test module)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(BusConfig(mode="router", listen=(endpoint,)).to_zenoh())
    yield endpoint
    session.close()


@pytest_asyncio.fixture(params=["fake", "zenoh"])
async def pair(request):
    if request.param == "fake":
        network = FakeNetwork()
        async with open_fake_bus(network, service="alpha") as a, open_fake_bus(network, service="beta") as b:
            yield Pair(a, b, "fake")
    else:
        endpoint = request.getfixturevalue("router_endpoint")
        cell = f"t{free_port()}"  # a fresh cell per test: no cross-talk through the shared router
        config = BusConfig(cell=cell, mode="client", connect=(endpoint,))
        async with open_bus(config, service="alpha") as a, open_bus(config, service="beta") as b:
            yield Pair(a, b, "zenoh")
