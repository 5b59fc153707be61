"""The trial's liveliness monitor blames the router only when the router is gone (services.protocol.trial).

A router that dies takes every token with it, so a lost token may be the router's loss; the monitor asks
the session whether it still has a link to a router (Bus.routers, zenoh's own link state) rather than
a liveliness query, which a loaded machine once answered too late: a killed tracking was reported as
"router died" (tests/e2e/test_faults.py, CI under load).
"""

import asyncio

import pytest

from services.protocol.trial import Monitor


class StubBus:
    """Liveliness events from a list, a liveliness query that answers nothing (late), a router count."""

    def __init__(self, events, routers):
        self.events, self._routers = events, routers

    def watch_alive(self):
        events = self.events

        class Watch:
            def __init__(self):
                self.q = asyncio.Queue()
                for e in events:
                    self.q.put_nowait(e)

            def __aiter__(self):
                return self

            async def __anext__(self):
                return await self.q.get()

            def close(self):
                pass

        return Watch()

    async def alive(self, timeout=1.0):
        return set()  # the answer did not come in time

    def routers(self):
        return self._routers


@pytest.mark.asyncio
@pytest.mark.parametrize("routers, blamed", [(1, "tracking"), (0, "router"), (None, "router")])
async def test_a_lost_token_is_the_routers_only_when_no_router_is_linked(routers, blamed):
    events = [("router", True), ("tracking", True), ("cognition", True), ("tracking", False)]
    m = Monitor(StubBus(events, routers), {"router", "tracking", "cognition"})
    try:
        assert await asyncio.wait_for(m.fault, 10.0) == (blamed, "died")
    finally:
        await m.close()


@pytest.mark.asyncio
@pytest.mark.parametrize("routers, missing", [(1, None), (0, "router")])
async def test_a_late_liveliness_answer_with_a_router_linked_blames_no_one(routers, missing):
    m = Monitor(StubBus([("router", True), ("tracking", True)], routers), {"router", "tracking"})
    try:
        await asyncio.sleep(0.05)  # the watch has seen both alive
        assert await m.missing() == missing
    finally:
        await m.close()
