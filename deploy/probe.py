"""Health probes as a command, for compose healthchecks inside docker (the launcher runs the same in-process).

    python -m deploy.probe tcp HOST:PORT     exit 0 when HOST:PORT accepts a TCP connection
    python -m deploy.probe alive SERVICE     exit 0 when one process holds SERVICE's health token (bus from
                                             MF_*); 1 when none does, or several (a duplicate)

Exit 1 with a one-line reason on stderr otherwise; 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys

from deploy.launcher.health import alive_now, tcp_open


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deploy.probe", description=__doc__.splitlines()[0])
    parser.add_argument("kind", choices=("tcp", "alive"))
    parser.add_argument("target", help="HOST:PORT for tcp, a service name for alive")
    parser.add_argument("--timeout", type=float, default=2.0, help="seconds (default 2)")
    args = parser.parse_args(argv)
    if args.kind == "tcp":
        host, _, port = args.target.rpartition(":")
        if not host or not port.isdigit():
            parser.error(f"tcp: {args.target!r} is not HOST:PORT")
        if asyncio.run(tcp_open(host, int(port), args.timeout)):
            return 0
        print(f"probe: nothing accepts TCP connections on {args.target}", file=sys.stderr)
        return 1
    try:
        alive = asyncio.run(alive_now(dict(os.environ), args.timeout))
    except Exception as exc:  # no router: the service cannot be reachable either
        print(f"probe: cannot query liveliness: {exc}", file=sys.stderr)
        return 1
    holders = alive.get(args.target, set())
    if len(holders) > 1:  # health by name alone can be spoofed: two processes claiming one name is a fault
        print(f"probe: {args.target} is a DUPLICATE: held by pids "
              f"{', '.join(str(i.pid) for i in sorted(holders))}", file=sys.stderr)
        return 1
    if holders:
        return 0
    print(f"probe: {args.target} is not alive (alive: {', '.join(sorted(alive)) or 'none'})", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
