"""`mirrorfield viewer [--rrd FILE] [--bind ADDR] [--port P]`: serve the Rerun web viewer.

Runs `rerun --serve-web --bind ADDR --web-viewer-port P SOURCE` (it opens no browser itself) until Ctrl-C
or SIGTERM (then its whole process group is stopped) and prints the page to open, http://ADDR:P/?url=<source>
(without `?url=` the page shows Rerun's welcome screen). SOURCE is the live recording of the stack's hub
(the one `mirrorfield up` / `mirrorfield demo` started: --url, else MF_RERUN_URL, else
rerun+http://127.0.0.1:$MF_RERUN_PORT/proxy), or a saved recording
(`--rrd FILE`, e.g. var/runs/<run>/run.rrd), which this command's own gRPC server (a free port on ADDR)
hands to the browser together with the layout of services/telemetry/blueprint.py as a .rbl file: a hub's
.rrd made before every process sent the layout opens with it too.

--bind defaults to 127.0.0.1 (this machine only); --bind 0.0.0.0 serves other machines, and then the live
hub must be reachable from the browser too (its URL is handed to the browser as it is).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import urllib.parse
from pathlib import Path

DEFAULT_PORT = 9090


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("--bind", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    parser.add_argument("--port", type=_port, default=DEFAULT_PORT,
                        help=f"web viewer port (default {DEFAULT_PORT}; 0: a free one)")
    parser.add_argument("--url", help="the hub (default: $MF_RERUN_URL or "
                                      "rerun+http://$MF_RERUN_HOST:$MF_RERUN_PORT/proxy, host 127.0.0.1)")
    parser.add_argument("--rrd", type=Path, help="view a saved recording instead of the live hub")


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range 0-65535: {port}")
    return port


def hub_url(env=os.environ) -> str:
    host = env.get("MF_RERUN_HOST") or "127.0.0.1"  # the hub may run on another host (README, several machines)
    return env.get("MF_RERUN_URL") or f"rerun+http://{host}:{env.get('MF_RERUN_PORT', '9876')}/proxy"


def free_port(bind: str) -> int:
    """A port nothing listens on at `bind` (the OS picks it)."""
    with socket.socket() as s:
        s.bind((bind if bind not in ("0.0.0.0", "::") else "127.0.0.1", 0))
        return s.getsockname()[1]


def rerun_binary() -> str:
    """The rerun binary next to this Python, else on PATH."""
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


def command(args: argparse.Namespace, grpc_port: int, layout: Path | None = None) -> list[str]:
    """The rerun command line; a saved recording is served on `grpc_port` with the layout file `layout`."""
    argv = [rerun_binary(), "--serve-web", "--bind", args.bind, "--web-viewer-port", str(args.port),
            "--hide-welcome-screen"]
    if args.rrd is not None:
        return argv + ["--port", str(grpc_port), str(args.rrd)] + ([str(layout)] if layout else [])
    return argv + [args.url or hub_url()]


def page_url(args: argparse.Namespace, grpc_port: int) -> str:
    """The address to open: the viewer's page told which source to show (`?url=`; without it the page
    shows Rerun's welcome screen)."""
    host = "127.0.0.1" if args.bind in ("0.0.0.0", "::") else args.bind
    source = f"rerun+http://{host}:{grpc_port}/proxy" if args.rrd is not None else (args.url or hub_url())
    return f"http://{host}:{args.port}/?url={urllib.parse.quote(source, safe='')}"


def run(args: argparse.Namespace) -> int:
    if args.rrd is not None and not args.rrd.is_file():
        print(f"mirrorfield viewer: no recording at {args.rrd}", file=sys.stderr)
        return 1
    if args.port == 0:
        args.port = free_port(args.bind)
    with tempfile.TemporaryDirectory(prefix="mf-viewer-") as tmp:
        layout = None
        if args.rrd is not None:
            from services.telemetry import blueprint

            layout = blueprint.save(Path(tmp) / "mirrorfield.rbl")
        grpc_port = free_port(args.bind) if args.rrd is not None else 0
        argv = command(args, grpc_port, layout)
        source = args.rrd if args.rrd is not None else argv[-1]
        print(f"web viewer of {source}: open {page_url(args, grpc_port)}  (Ctrl-C to stop)", file=sys.stderr,
              flush=True)
        try:
            child = subprocess.Popen(argv, start_new_session=True)  # the pip `rerun` wraps the real binary
        except FileNotFoundError:
            print("mirrorfield viewer: the rerun binary is not installed (pip install rerun-sdk)", file=sys.stderr)
            return 1
        previous = signal.signal(signal.SIGTERM, _terminated)
        try:
            return child.wait()
        except (KeyboardInterrupt, SystemExit):
            return 0
        finally:
            signal.signal(signal.SIGTERM, previous)
            _stop(child)


def _terminated(signum, frame) -> None:
    raise SystemExit(0)  # unwinds to run()'s `finally`, which stops the viewer


def _stop(child: subprocess.Popen, grace: float = 5.0) -> None:
    """End the viewer's process group: SIGTERM, then SIGKILL after `grace` s."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(child.pid, sig)
        except ProcessLookupError:
            return
        try:
            child.wait(grace)
            return
        except subprocess.TimeoutExpired:
            continue
