"""A bus service run as its own process by tests/bus/test_shm.py (`python -m tests.bus.shm_peer NAME`).

It subscribes to Frames on `mf/<cell>/peer/frame` and, for each one decoded, publishes on
`mf/<cell>/peer/seen/<NAME>` an Ack whose note is "<frame index> <sha256 of the frame's data> <frames
this subscription received through shared memory so far>"; alive as service NAME once subscribed.
Its shared memory is whatever its environment says (MF_BUS_SHM_POOL_MIB=0: off).
"""

from __future__ import annotations

import hashlib
import sys

from bus.messages import Ack, Frame
from bus.process import run
from bus.session import Queue, open_bus


async def main(name: str) -> None:
    async with open_bus(service=name, alive=False) as bus:
        frames = bus.subscribe(bus.keys.key("peer", "frame"), Frame, Queue(10))
        seen = bus.keys.key("peer", "seen", name)
        bus.declare_alive()
        async for frame in frames:
            digest = hashlib.sha256(frame.data).hexdigest()
            note = f"{frame.index} {digest} {frames.stats.shared}"
            await bus.publish(seen, Ack(t=frame.t, note=note), block=True)


if __name__ == "__main__":
    sys.exit(run(lambda: main(sys.argv[1])))
