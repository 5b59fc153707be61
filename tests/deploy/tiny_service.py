"""A tiny bus service for the launcher tests: opens a bus (config from MF_*), declares its health token, waits.

    python tiny_service.py NAME [--fail-first N] [--child]

--fail-first N   exit 3 on its first N starts (counted in $MF_RUN_DIR/NAME.starts), then stay up
--child          start a sleeping child process first (same process group), to check group clean-up
Each start appends its pid to $MF_RUN_DIR/NAME.pids (the child's too, as "child PID").
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from bus.config import BusConfig
from bus.process import forever, run
from bus.session import open_bus


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("name")
    parser.add_argument("--fail-first", type=int, default=0)
    parser.add_argument("--child", action="store_true")
    args = parser.parse_args()
    run_dir = Path(os.environ["MF_RUN_DIR"])
    counter = run_dir / f"{args.name}.starts"
    starts = int(counter.read_text()) + 1 if counter.exists() else 1
    counter.write_text(str(starts))
    with open(run_dir / f"{args.name}.pids", "a") as pids:
        pids.write(f"{os.getpid()}\n")
        if args.child:  # before the bus opens: never fork after zenoh.open
            child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
            pids.write(f"child {child.pid}\n")
    if starts <= args.fail_first:
        print(f"{args.name}: failing on purpose (start {starts})", flush=True)
        return 3

    async def serve() -> None:
        async with open_bus(BusConfig.from_env(), service=args.name):
            print(f"{args.name}: up (start {starts})", flush=True)
            await forever()

    return run(serve)


if __name__ == "__main__":
    sys.exit(main())
