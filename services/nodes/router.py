"""The zenoh router of a cell: mode router, listening on MF_ZENOH_LISTEN (default tcp/127.0.0.1:7447).

Every other process connects to it (peers do not relay for each other since zenoh 1.9, PLATFORM.md).
It declares only its health token `mf/<cell>/health/router`, so the launcher can wait for it like any
other service. `python -m services.nodes.router`; stops cleanly on SIGTERM/SIGINT.
"""

from __future__ import annotations

import logging
import sys

from bus.config import DEFAULT_ROUTER_ENDPOINT, BusConfig
from bus.process import forever, run
from bus.session import open_bus

log = logging.getLogger(__name__)


def router_config(config: BusConfig) -> BusConfig:
    """Router mode, listening where configured (default loopback 7447); connect kept for router meshes."""
    return config.replace(mode="router", listen=config.listen or (DEFAULT_ROUTER_ENDPOINT,))


async def main() -> None:
    config = router_config(BusConfig.from_env())
    async with open_bus(config, service="router"):
        log.info("router of cell %s listening on %s", config.cell, ", ".join(config.listen))
        await forever()


if __name__ == "__main__":
    sys.exit(run(main))
