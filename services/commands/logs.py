"""`mirrorfield logs [-f] [--since T] [--tail N] [-t] [SERVICE...]`: the services' logs, like `docker compose logs`.

Reads the per-service files the launcher writes (`<run dir>/logs/<service>.log`, each line stamped with
the UTC time it was read, deploy/launcher/logs.py) and prints them interleaved in time order, each line
prefixed `service | ` (padded, one colour per service on a terminal or with --color; never with
--no-color or NO_COLOR set). The run directory is the running stack's (its state file, the one source of
truth), else the newest `var/runs/<project>-*` (so the logs of a stack that is down can still be read),
or --run-dir. `-f` follows: new lines as they come, new services as they start, until the stack is down
(or Ctrl-C). `--since` takes a duration back from now (`90s`, `10m`, `1h30m`) or a UTC time
(`2026-12-15T07:20:00`). The compose file is `--file` here: `-f` means follow, as in compose.
"""

from __future__ import annotations

import argparse
import datetime as dt
import heapq
import os
import signal
import sys
import time
from pathlib import Path
from typing import IO

from deploy.launcher import state as st
from deploy.launcher.cli import DEFAULT_COMPOSE
from deploy.launcher.compose import load
from deploy.launcher.errors import LaunchError, StackError
from deploy.launcher.logs import colour_prefixes, parse_line, stamp
from deploy.launcher.values import parse_duration

FOLLOW_POLL_S = 0.2  # how often -f looks for new lines (as `tail -f` does)


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("services", nargs="*", metavar="SERVICE", help="services to show (default: all)")
    parser.add_argument("-f", "--follow", action="store_true", help="follow new lines until the stack is down")
    parser.add_argument("--since", help="only lines since a duration ago (10m, 90s) or a UTC time (ISO 8601)")
    parser.add_argument("--tail", type=int, default=None, help="only the last N lines of each service")
    parser.add_argument("-t", "--timestamps", action="store_true", help="show each line's UTC time")
    colour = parser.add_mutually_exclusive_group()
    colour.add_argument("--color", "--colour", dest="color", action="store_true", default=None,
                        help="colour the prefixes even when not on a terminal")
    colour.add_argument("--no-color", "--no-colour", dest="color", action="store_false", help="never colour")
    parser.add_argument("--file", type=Path, default=Path(os.environ.get("MF_COMPOSE_FILE") or DEFAULT_COMPOSE),
                        help="compose file (default: $MF_COMPOSE_FILE or deploy/compose.yaml)")
    parser.add_argument("--state-dir", help="where the state file lives (default: $MF_STATE_DIR or var/launcher)")
    parser.add_argument("--run-dir", type=Path, help="read this run's logs (default: the running stack's, "
                        "else the newest run)")


def run(args: argparse.Namespace) -> int:
    try:
        since = parse_since(args.since, time.time()) if args.since else None
        if args.tail is not None and args.tail < 0:
            raise StackError(f"--tail: {args.tail} is negative")
        project = load(args.file, os.environ).name
        state_file = st.state_path(project, args.state_dir)
        run_dir, order = find_run(project, state_file, args.run_dir)
        names = pick_services(run_dir, order, args.services)
        colour = (sys.stdout.isatty() and not os.environ.get("NO_COLOR")) if args.color is None else args.color
        printer = Printer(sys.stdout, names, colour, args.timestamps)
        upto = None
        if args.follow:
            stop_on_signals()  # before the first line: whoever sees output may Ctrl-C at once
            # where the history ends and the follow begins, fixed before either reads: a line written meanwhile
            # is printed once, by the follow (reading history and then sizing the files would lose it)
            upto = {n: _complete(run_dir / "logs" / f"{n}.log") for n in names}
        for name, t, text in merged(run_dir, names, since, args.tail, upto):
            printer.line(name, t, text)
        if args.follow:
            follow(run_dir, names, printer, state_file, explicit=bool(args.services), offsets=upto)
        return 0
    except LaunchError as exc:
        print(f"mirrorfield logs: {exc}", file=sys.stderr)
        return 1


def parse_since(text: str, now: float) -> float:
    """UNIX time from `--since`: a duration back from `now`, or an ISO 8601 time (UTC unless it says)."""
    try:
        when = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return now - parse_duration(text, "--since")
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.timezone.utc)
    return when.timestamp()


def find_run(project: str, state_file: Path, explicit: Path | None) -> tuple[Path, list[str]]:
    """The run directory to read and the services in their start order (from the state file when up)."""
    if explicit is not None:
        if not (explicit / "logs").is_dir():
            raise StackError(f"--run-dir: {explicit} has no logs/ directory")
        return explicit, []
    state = st.read(state_file)
    if state is not None:
        return Path(state["run_dir"]), list(state.get("selected", []))
    base = Path(os.environ.get("MF_RUNS_DIR") or st.DEFAULT_RUNS_DIR)
    runs = sorted((p for p in base.glob(f"{project}-*") if (p / "logs").is_dir()), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise StackError(f"{project} is not up and {base} holds no run of it")
    print(f"mirrorfield logs: {project} is not up; the logs of its last run, {runs[-1]}", file=sys.stderr)
    return runs[-1], []


def pick_services(run_dir: Path, order: list[str], wanted: list[str]) -> list[str]:
    have = {p.stem for p in (run_dir / "logs").glob("*.log")}
    known = list(order) + sorted(have - set(order))
    unknown = [n for n in wanted if n not in known]
    if unknown:
        raise StackError(f"no service {', '.join(map(repr, unknown))} in this run "
                         f"(services: {', '.join(known) or 'none'})")
    return list(wanted) if wanted else known


def read_lines(path: Path, upto: int | None = None) -> list[tuple[float, bytes]]:
    """(time, text) of each complete line (of the first `upto` bytes); a line without a stamp takes the
    previous line's time."""
    try:
        with open(path, "rb") as f:
            data = f.read() if upto is None else f.read(upto)
    except FileNotFoundError:
        return []
    out, last = [], 0.0
    for raw in data.split(b"\n")[:-1]:  # the last item is a partial line (or empty)
        t, text = parse_line(raw)
        last = last if t is None else t
        out.append((last, text))
    return out


def merged(run_dir: Path, names: list[str], since: float | None, tail: int | None,
           upto: dict[str, int] | None = None):
    """(service, time, text) of every line of `names`, in time order (ties: the services' order); of each
    file only its first `upto[name]` bytes where given."""
    streams = []
    for rank, name in enumerate(names):
        lines = [(t, text) for t, text in read_lines(run_dir / "logs" / f"{name}.log", (upto or {}).get(name))
                 if since is None or t >= since]
        if tail is not None:
            lines = lines[len(lines) - tail:] if tail else []
        streams.append([(t, rank, i, name, text) for i, (t, text) in enumerate(lines)])
    for t, _, _, name, text in heapq.merge(*streams):
        yield name, t, text


class Printer:
    """Writes `name | text` lines (with the time when asked) to `out`."""

    def __init__(self, out: IO[str], names: list[str], colour: bool, timestamps: bool) -> None:
        self.out, self.colour, self.timestamps = out, colour, timestamps
        self.names = list(names)
        self.width = max([len(n) for n in names] + [8])
        self.prefix = colour_prefixes(self.names, colour, self.width)

    def line(self, name: str, t: float, text: bytes) -> None:
        if name not in self.prefix:  # a service that started after `logs -f` began
            self.names.append(name)
            self.prefix = colour_prefixes(self.names, self.colour, self.width)
        when = stamp(t).decode() if self.timestamps else ""
        self.out.write(f"{self.prefix[name]}{when}{text.decode('utf-8', 'replace')}\n")
        self.out.flush()


def follow(run_dir: Path, names: list[str], printer: Printer, state_file: Path, explicit: bool,
           offsets: dict[str, int] | None = None) -> None:
    """Print lines as they are appended (from `offsets`, else the files' ends) until the stack's launcher is
    gone (one last read after that)."""
    offsets = dict(offsets) if offsets is not None else {n: _size(run_dir / "logs" / f"{n}.log") for n in names}
    partial: dict[str, bytes] = {n: b"" for n in names}
    while True:
        state = st.read(state_file)
        sup = (state or {}).get("supervisor", {})
        up = state is not None and Path(state["run_dir"]) == run_dir and st.is_running(sup.get("pid"),
                                                                                         sup.get("create_time"))
        if not explicit:  # services started later (`mirrorfield up SERVICE`) join
            for path in sorted((run_dir / "logs").glob("*.log")):
                if path.stem not in offsets:
                    offsets[path.stem], partial[path.stem] = 0, b""
        for name in list(offsets):
            path = run_dir / "logs" / f"{name}.log"
            if _size(path) <= offsets[name]:
                continue
            with open(path, "rb") as f:
                f.seek(offsets[name])
                data = partial[name] + f.read()
                offsets[name] = f.tell()
            *lines, partial[name] = data.split(b"\n")
            for raw in lines:
                t, text = parse_line(raw)
                printer.line(name, time.time() if t is None else t, text)
        if not up:
            return
        time.sleep(FOLLOW_POLL_S)


def stop_on_signals() -> None:
    """Ctrl-C (SIGINT) and SIGTERM end a follow (exit 130). Installed on purpose: a process started in the
    background of a non-interactive shell inherits SIGINT *ignored* and Python keeps it so, which would leave
    a follower started by a script or a test deaf to the Ctrl-C that ends compose's `logs -f`."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _complete(path: Path) -> int:
    """The length of `path`'s complete lines now (up to and with its last newline; 0 when absent)."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        return 0
    return data.rfind(b"\n") + 1


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0
