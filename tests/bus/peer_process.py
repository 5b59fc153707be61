"""A tiny bus service run as its own process by tests/test_bus_processes.py (`python -m tests.bus.peer_process`).

It echoes Clock messages from `mf/<cell>/peer/ping` to `mf/<cell>/peer/pong` (step + 1000) and answers
requests on `mf/<cell>/peer/echo` with an Ack; it is alive as service "peer".
"""

from __future__ import annotations

import sys

from bus.messages import Ack, Clock, Ping
from bus.process import run
from bus.session import Queue, open_bus


async def main() -> None:
    async with open_bus(service="peer", alive=False) as bus:
        keys = bus.keys

        async def echo(req: Ping) -> Ack:
            if req.seq == 13:
                raise ValueError("unlucky 13")
            return Ack(t=req.t, note=f"echo {req.seq}")

        bus.serve(keys.key("peer", "echo"), Ping, echo)
        pings = bus.subscribe(keys.key("peer", "ping"), Clock, Queue(1000))
        bus.declare_alive()
        async for msg in pings:
            await bus.publish(keys.key("peer", "pong"), Clock(t=msg.t, step=msg.step + 1000, dt=msg.dt))


if __name__ == "__main__":
    sys.exit(run(main))
