"""The zenoh router of one host: mode router, listening on MF_ZENOH_LISTEN (default: where this host's
clients connect, MF_BUS_PROTO/MF_ROUTER_HOST:MF_ROUTER_PORT, i.e. tcp/127.0.0.1:7447) and connecting to the
routers of the other hosts in MF_ZENOH_CONNECT (compose.yaml: MF_ROUTER_PEERS), so a deployment is a mesh
of one router per host; zenoh re-establishes a lost router link by itself (retrying every few seconds).

Every other process connects to it (peers do not relay for each other since zenoh 1.9, PLATFORM.md).
With MF_BUS_CERTS it talks mutual TLS, checks logins against the directory's users.txt and enforces the
access-control policy of bus/access.py (bus/credentials.py); listening on a non-loopback address without
TLS is refused (BusConfigError) unless MF_BUS_INSECURE=1. It declares only its health token
`mf/<cell>/health/router`, so the launcher can wait for it like any other service.
`python -m services.nodes.router`; stops cleanly on SIGTERM/SIGINT.
"""

from __future__ import annotations

import logging
import sys

from bus.config import BusConfig
from bus.process import forever, run
from bus.session import open_bus

log = logging.getLogger(__name__)


def router_config(config: BusConfig) -> BusConfig:
    """Router mode, listening where configured (default: where this host's clients connect); `connect`
    kept: the other routers of a mesh."""
    return config.replace(mode="router", listen=config.listen or (config.router,))


async def main() -> None:
    config = router_config(BusConfig.from_env())
    async with open_bus(config, service="router"):
        log.info("router of cell %s listening on %s%s%s", config.cell, ", ".join(config.listen),
                 f", linked to {', '.join(config.connect)}" if config.connect else "",
                 f", credentials {config.certs} as {config.user or 'router'}" if config.certs else "")
        await forever()


if __name__ == "__main__":
    sys.exit(run(main))
