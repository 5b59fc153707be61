"""Health tokens name their process: pid and zenoh id in the key, duplicates seen, a bare name is not enough."""

from __future__ import annotations

import os

import pytest

from bus.config import BusConfig
from bus.health import Incarnation, duplicates, parse_token
from bus.session import open_bus
from tests.bus.bus_testing import free_port

pytestmark = pytest.mark.asyncio

PREFIX = "mf/c/health/"


@pytest.mark.parametrize("key, expected", [
    ("mf/c/health/twin/123/abc", Incarnation("twin", 123, "abc")),
    ("mf/c/health/twin", Incarnation("twin", 0, "")),  # a bare name (an older peer): pid unknown
    ("mf/c/health/twin/x/abc", None), ("mf/c/health/twin/1", None), ("mf/d/health/twin/1/a", None),
], ids=["full", "bare", "pid-not-a-number", "no-zid", "other-cell"])
async def test_token_keys_parse_to_the_process_that_holds_them(key, expected):
    assert parse_token(PREFIX, key) == expected


def config(router_endpoint) -> BusConfig:
    return BusConfig(cell=f"h{free_port()}", mode="client", connect=(router_endpoint,))


async def test_a_token_carries_this_processs_pid_and_zenoh_id(router_endpoint):
    cfg = config(router_endpoint)
    async with open_bus(cfg, service="planner") as a, open_bus(cfg, service="probe", alive=False) as b:
        found = await until(b, lambda m: "planner" in m)
        (inc,) = found["planner"]
        assert inc.pid == os.getpid() and inc.zid == a.health.incarnation.zid and len(inc.zid) >= 16
        watch = b.watch_alive()
        assert await watch.next(3.0) == ("planner", True)
        assert watch.incarnations("planner") == {inc}
        watch.close()


async def test_a_second_token_of_the_same_name_is_a_duplicate_and_does_not_mask_an_exit(router_endpoint):
    cfg = config(router_endpoint)
    async with open_bus(cfg, service="probe", alive=False) as probe:
        watch = probe.watch_alive()
        async with open_bus(cfg, service="cognition") as real:
            assert await watch.next(3.0) == ("cognition", True)
            async with open_bus(cfg, service="spoofer", alive=False) as spoofer:
                spoofer.declare_alive("cognition")  # a peer claiming the name
                found = await until(probe, lambda m: len(m.get("cognition", ())) == 2)  # the token has travelled
                assert set(duplicates(found)) == {"cognition"}
                real_zid = real.health.incarnation.zid
                await real.close()  # the real service exits: its token is gone, whatever the spoofer claims
                spoof_zid = spoofer.health.incarnation.zid
                left = await until(probe, lambda m: {i.zid for i in m.get("cognition", ())} == {spoof_zid})
                assert real_zid not in {i.zid for i in left["cognition"]}
        watch.close()


async def until(bus, predicate, timeout: float = 5.0):
    """bus.members() once `predicate` holds for it (re-asked until then, at most `timeout` s)."""
    import asyncio
    import time

    deadline = time.monotonic() + timeout
    while True:
        found = await bus.members(0.5)
        if predicate(found) or time.monotonic() > deadline:
            assert predicate(found), found
            return found
        await asyncio.sleep(0.02)
