"""Service logs: one file per service in the run directory, and the console with a `name | ` prefix.

The launcher's own events (started, healthy, exited, restarting) go to both as `name | [launcher] ...`
lines, so a service's file tells its whole story, restarts included. Each line of a file starts with
the UTC time it was read from the service (`2026-12-15T07:27:41.123Z `, see `stamp`/`parse_line`), which
`mirrorfield logs --since` and the interleaving of several services' logs go by.

Rotation: a file that reaches `max_bytes` is renamed `<service>.log.1` (the older ones shift to .2, ...,
the oldest beyond `backups` is removed) and a new one begins, so a long-running stack's logs stay within
(backups + 1) x max_bytes per service. `Rotation.from_env()` reads MF_LOG_MAX_BYTES (default 20 MiB;
0 turns rotation off) and MF_LOG_BACKUPS (default 3) once, where the launcher starts.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as _dt
import json
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO

_COLOURS = (36, 33, 32, 35, 34, 31, 96, 93, 92, 95, 94, 91)
STAMP_BYTES = len("2026-12-15T07:27:41.123Z ")


def stamp(t: float) -> bytes:
    """The time prefix of a log file line: UTC, milliseconds, then one space."""
    ms = int(round(t * 1000.0))
    when = _dt.datetime.fromtimestamp(ms // 1000, _dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{when}.{ms % 1000:03d}Z ".encode()


def parse_line(line: bytes) -> tuple[float | None, bytes]:
    """(UNIX time, text) of one log file line; time None for a line without the prefix."""
    head = line[:STAMP_BYTES]
    if len(head) == STAMP_BYTES and head.endswith(b"Z ") and head[10:11] == b"T":
        try:
            when = _dt.datetime.strptime(head[:19].decode(), "%Y-%m-%dT%H:%M:%S")
            millis = int(head[20:23])
        except ValueError:
            return None, line
        return when.replace(tzinfo=_dt.timezone.utc).timestamp() + millis / 1000.0, line[STAMP_BYTES:]
    return None, line


def colour_prefixes(names: list[str], colour: bool, width: int | None = None) -> dict[str, str]:
    """`name | ` per service, padded to one width, each in its own colour when `colour`."""
    width = width or max([len(n) for n in names] + [8])
    out = {}
    for i, name in enumerate(names):
        text = f"{name:<{width}} | "
        out[name] = f"\x1b[{_COLOURS[i % len(_COLOURS)]}m{text}\x1b[0m" if colour else text
    return out


@dataclass(frozen=True)
class Rotation:
    """Log files rotate at `max_bytes` (0: never), keeping `backups` older files."""

    max_bytes: int = 20 * 1024 * 1024
    backups: int = 3

    @staticmethod
    def from_env(env: Mapping[str, str] = os.environ) -> "Rotation":
        from deploy.launcher.errors import LaunchError

        try:
            rotation = Rotation(int(env.get("MF_LOG_MAX_BYTES", Rotation.max_bytes)),
                                int(env.get("MF_LOG_BACKUPS", Rotation.backups)))
        except ValueError:
            raise LaunchError("MF_LOG_MAX_BYTES / MF_LOG_BACKUPS: not an integer") from None
        if rotation.max_bytes < 0 or rotation.backups < 1:
            raise LaunchError(f"MF_LOG_MAX_BYTES must be >= 0 and MF_LOG_BACKUPS >= 1, got {rotation}")
        return rotation


class LogSink:
    """Writes service output to `<log_dir>/<service>.log` and, prefixed, to `console` (None: files only)."""

    def __init__(self, log_dir: Path, names: list[str], console: IO[str] | None = sys.stdout,
                 colour: bool | None = None, rotation: Rotation = Rotation()) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.console = console
        self.rotation = rotation
        self.rotations = 0  # files rotated so far
        self.lines: dict[str, int] = {}  # lines written per service (what a rotation must not lose)
        self.width = max([len(n) for n in names] + [8])
        colour = bool(console is not None and console.isatty()) if colour is None else colour
        self._prefix = colour_prefixes(names, colour, self.width)
        self._files: dict[str, IO[bytes]] = {}

    def path(self, name: str) -> Path:
        return self.log_dir / f"{name}.log"

    def _file(self, name: str) -> IO[bytes]:
        if name not in self._files:
            self._files[name] = open(self.path(name), "ab")  # noqa: SIM115 - closed in close()
        return self._files[name]

    def _emit(self, name: str, lines: list[bytes]) -> None:
        out = self._file(name)
        now = stamp(time.time())
        out.write(b"".join(now + line + b"\n" for line in lines))
        out.flush()
        self.lines[name] = self.lines.get(name, 0) + len(lines)
        if self.rotation.max_bytes and out.tell() >= self.rotation.max_bytes:
            self._rotate(name)
        if self.console is not None:
            prefix = self._prefix.get(name, f"{name:<{self.width}} | ")
            self.console.write("".join(prefix + line.decode("utf-8", "replace") + "\n" for line in lines))
            self.console.flush()

    def _rotate(self, name: str) -> None:
        """<name>.log -> .log.1 -> .log.2 ...; the oldest beyond `backups` goes; the next write starts afresh."""
        self._files.pop(name).close()
        base = self.path(name)
        with contextlib.suppress(FileNotFoundError):
            os.remove(f"{base}.{self.rotation.backups}")
        for i in range(self.rotation.backups - 1, 0, -1):
            with contextlib.suppress(FileNotFoundError):
                os.replace(f"{base}.{i}", f"{base}.{i + 1}")
        os.replace(base, f"{base}.1")
        self.rotations += 1

    def event(self, name: str, text: str) -> None:
        """A launcher event about `name`, time-stamped."""
        stamp = time.strftime("%H:%M:%S")
        self._emit(name, [f"[launcher {stamp}] {text}".encode()])

    def begin(self, name: str, pid: int, restarts: int) -> None:
        self.event(name, f"started pid {pid}" + (f" (restart {restarts})" if restarts else ""))

    async def pump(self, name: str, reader: asyncio.StreamReader) -> None:
        """Copy the process output until EOF, line by line (a final partial line included)."""
        pending = b""
        while chunk := await reader.read(65536):
            pending += chunk
            *lines, pending = pending.split(b"\n")
            if lines:
                self._emit(name, [line.rstrip(b"\r") for line in lines])
        if pending:
            self._emit(name, [pending])

    def close(self) -> None:
        """Close the files and leave `<log_dir>/lines.json`: the lines written per service, which the files
        (current + backups) hold all of while no backup has been dropped (services/bench/soak.py counts)."""
        for f in self._files.values():
            f.close()
        self._files.clear()
        if self.lines:
            with contextlib.suppress(OSError):
                (self.log_dir / "lines.json").write_text(json.dumps({"lines": self.lines,
                                                                     "rotations": self.rotations}))
