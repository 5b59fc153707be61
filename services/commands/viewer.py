"""`mirrorfield viewer`: serve the Rerun web viewer on the live recording of the stack's hub.

Runs `rerun --web-viewer --web-viewer-port P <hub url>` bound to 127.0.0.1 until Ctrl-C: open
http://127.0.0.1:P in a browser. The hub is the one `mirrorfield up` / `mirrorfield demo` started
(MF_RERUN_URL, else rerun+http://127.0.0.1:$MF_RERUN_PORT/proxy); `--rrd FILE` shows a saved recording.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("--port", type=int, default=9090, help="web viewer port on 127.0.0.1 (default 9090)")
    parser.add_argument("--url", help="the hub (default: $MF_RERUN_URL or "
                                      "rerun+http://$MF_RERUN_HOST:$MF_RERUN_PORT/proxy, host 127.0.0.1)")
    parser.add_argument("--rrd", type=Path, help="view a saved recording instead of the live hub")


def hub_url(env=os.environ) -> str:
    host = env.get("MF_RERUN_HOST") or "127.0.0.1"  # the hub may run on another host (README, several machines)
    return env.get("MF_RERUN_URL") or f"rerun+http://{host}:{env.get('MF_RERUN_PORT', '9876')}/proxy"


def command(args: argparse.Namespace) -> list[str]:
    """The rerun command line (the binary next to this Python, else on PATH)."""
    exe = Path(sys.executable).with_name("rerun")
    rerun = str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")
    source = str(args.rrd) if args.rrd else (args.url or hub_url())
    return [rerun, "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(args.port), source]


def run(args: argparse.Namespace) -> int:
    if args.rrd is not None and not args.rrd.exists():
        print(f"mirrorfield viewer: no recording at {args.rrd}", file=sys.stderr)
        return 1
    argv = command(args)
    print(f"web viewer on http://127.0.0.1:{args.port} ({argv[-1]}); Ctrl-C to stop", file=sys.stderr)
    try:
        return subprocess.call(argv)
    except FileNotFoundError:
        print("mirrorfield viewer: the rerun binary is not installed (pip install rerun-sdk)", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
