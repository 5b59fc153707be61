"""The control path of a running stack: `restart`, `stop`, `start` and `up SERVICE` ask its supervisor.

The supervising launcher (`up`, foreground or `-d`) listens on a Unix socket whose path it writes into
the state file (`control`); nothing else knows the socket, so the state file stays the one source of
truth: the CLI reads it to find the supervisor, asks it over the socket, and the supervisor (the only
writer of the state file) changes its services and rewrites the file before it answers.

Protocol: one JSON line each way. Request `{"op": "stop"|"start"|"restart"|"up", "services": [...],
"no_deps": bool}`; reply `{"ok": true, "services": {name: what happened}}` or `{"ok": false, "error":
{"kind": ..., "message": ...}}`, the kind one of ERROR_KINDS, raised on the CLI side as ControlError.
A socket is used rather than a signal because a request has arguments and an answer (which service,
did it work), and a signal can carry neither.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import os
import socket
import tempfile
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from deploy.launcher.errors import StackError

OPS = ("stop", "start", "restart", "up")
ERROR_KINDS = ("BadRequest", "UnknownService", "NotInStack", "Failed")
MAX_REQUEST = 64 * 1024
_SUN_PATH_MAX = 100  # sockaddr_un.sun_path holds 108 bytes on Linux; leave room


class ControlError(StackError):
    """The supervisor refused or failed a control request; `kind` is one of ERROR_KINDS."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def socket_path(state_file: Path) -> Path:
    """`<state dir>/<project>.sock`, or a short path in the temp dir when that would be too long."""
    path = Path(state_file).with_suffix(".sock")
    if len(str(path)) <= _SUN_PATH_MAX:
        return path
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / f"mf-{digest}.sock"


Handler = Callable[[str, list[str], bool], Awaitable[dict[str, str]]]


class ControlServer:
    """Serves control requests with `handler(op, services, no_deps) -> {service: what happened}`, one
    request at a time (two restarts of one service never interleave)."""

    def __init__(self, path: Path, handler: Handler) -> None:
        self.path = Path(path)
        self.handler = handler
        self._server: asyncio.AbstractServer | None = None
        self._lock = asyncio.Lock()

    async def start(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()  # left by a launcher that died (the state file said it was dead)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._server = await asyncio.start_unix_server(self._serve, path=str(self.path))
        os.chmod(self.path, 0o600)  # only this user may steer the stack

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            line = await asyncio.wait_for(reader.readline(), 10.0)
            reply = await self._answer(line)
            writer.write(json.dumps(reply).encode() + b"\n")
            await writer.drain()
        except (asyncio.TimeoutError, ConnectionError):
            pass  # a client that went away: nothing to answer
        finally:
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()

    async def _answer(self, line: bytes) -> dict[str, Any]:
        try:
            op, services, no_deps = parse_request(line)
        except ControlError as exc:
            return error_reply(exc.kind, str(exc))
        async with self._lock:
            try:
                return {"ok": True, "services": await self.handler(op, services, no_deps)}
            except ControlError as exc:
                return error_reply(exc.kind, str(exc))
            except Exception as exc:  # a failed request must never take the supervisor down
                return error_reply("Failed", f"{type(exc).__name__}: {exc}")

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(Exception):
                await self._server.wait_closed()
            self._server = None
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


def error_reply(kind: str, message: str) -> dict[str, Any]:
    return {"ok": False, "error": {"kind": kind, "message": message}}


def parse_request(line: bytes) -> tuple[str, list[str], bool]:
    """(op, services, no_deps) from one request line; ControlError("BadRequest") naming what is wrong."""
    if len(line) > MAX_REQUEST:
        raise ControlError("BadRequest", f"request of {len(line)} bytes (at most {MAX_REQUEST})")
    try:
        request = json.loads(line)
    except ValueError as exc:
        raise ControlError("BadRequest", f"request is not JSON: {exc}") from None
    if not isinstance(request, dict):
        raise ControlError("BadRequest", "request is not a JSON object")
    op, services, no_deps = request.get("op"), request.get("services"), request.get("no_deps", False)
    if op not in OPS:
        raise ControlError("BadRequest", f"op {op!r} is not one of {', '.join(OPS)}")
    if not isinstance(services, list) or not services or not all(isinstance(s, str) and s for s in services):
        raise ControlError("BadRequest", "services must be a non-empty list of service names")
    if not isinstance(no_deps, bool):
        raise ControlError("BadRequest", "no_deps must be true or false")
    return op, services, no_deps


def request(state: dict[str, Any], op: str, services: list[str], *, no_deps: bool = False,
            timeout: float = 120.0) -> dict[str, str]:
    """Ask the supervisor named in `state` (the state file's content); {service: what happened}.
    StackError when it cannot be reached, ControlError when it refuses or fails."""
    path = state.get("control")
    if not path:
        raise StackError(f"{state.get('project')}: its launcher has no control socket (started by an older "
                         "mirrorfield?); restart the stack with `mirrorfield down` and `up`")
    payload = json.dumps({"op": op, "services": services, "no_deps": no_deps}).encode() + b"\n"
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            sock.settimeout(timeout)
            sock.connect(path)
            sock.sendall(payload)
            data = b""
            while not data.endswith(b"\n"):
                chunk = sock.recv(65536)
                if not chunk:
                    break
                data += chunk
    except (FileNotFoundError, ConnectionRefusedError) as exc:
        raise StackError(f"{state.get('project')}: its launcher does not answer on {path} ({exc})") from exc
    except socket.timeout as exc:
        raise StackError(f"{state.get('project')}: no answer from its launcher within {timeout:g} s") from exc
    try:
        reply = json.loads(data)
    except ValueError:
        raise StackError(f"{state.get('project')}: the launcher's answer is not JSON: {data[:200]!r}") from None
    if not reply.get("ok"):
        error = reply.get("error") or {}
        raise ControlError(str(error.get("kind", "Failed")), str(error.get("message", "request failed")))
    return dict(reply.get("services") or {})
