"""Bus configuration: a frozen BusConfig read once from the environment, turned into a zenoh.Config.

Variables (ARCHITECTURE.md section 3):
    MF_CELL           cell name, the second chunk of every key (default "cell0")
    MF_ZENOH_MODE     peer | client | router (default: the file's mode, else peer)
    MF_ZENOH_CONNECT  comma-separated endpoints to connect to, e.g. "tcp/127.0.0.1:7447"
    MF_ZENOH_LISTEN   comma-separated endpoints to listen on
    MF_ZENOH_CONNECT_TIMEOUT_S  how long a client waits for its router at start-up (default 10 s)
    MF_ZENOH_CONFIG   path of a zenoh json5 config file; everything in it (TLS under
                      transport/link/tls, user/password under transport/auth/usrpwd, ...) passes to zenoh
                      unchanged; the variables above override its mode and endpoints.

The deployment of one host (compose.yaml reads the same variables; README "Running on several machines"):
    MF_ROUTER_HOST    where clients (services and tools) connect: the router of this host (default 127.0.0.1)
    MF_ROUTER_PORT    its port (default 7447)
    MF_BUS_PROTO      tcp | tls, the protocol of those endpoints (default tcp, as compose.yaml's default)
    MF_BUS_CERTS      a directory made by `mirrorfield certs`: TLS (mutual: every process shows its
                      certificate), user/password authentication and, for routers, the access-control
                      policy (bus/access.py) are taken from it
    MF_BUS_USER       the identity in that directory (default: the service name given to open_bus)
    MF_BUS_INSECURE   "1" to allow listening on a non-loopback address without TLS (refused otherwise)
    MF_BUS_SHM_POOL_MIB  the shared-memory pool for large payloads to processes on this host (bus.shm;
                      default 16); 0 turns zenoh's shared memory off for the session (sending and
                      receiving: everything then crosses the network), as does
                      transport/shared_memory/enabled: false in the json5 file
Tools (`topic`, `experiment`, `demo`, launcher health) use `client_of_router()`: without MF_ZENOH_CONNECT they
connect, as clients, to MF_BUS_PROTO/MF_ROUTER_HOST:MF_ROUTER_PORT, exactly where the services connect.

Multicast scouting is off unless the json5 file turns it on explicitly: it is unreliable in containers
and CI (PLATFORM.md), so every process is pointed at explicit endpoints (usually the router).
Errors are BusConfigError naming the variable or key.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import json5
import zenoh

from bus.errors import BusConfigError
from bus.shm import DEFAULT_POOL_BYTES, check_pool_bytes

MODES = ("peer", "client", "router")
DEFAULT_CELL = "cell0"
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_ROUTER_PORT = 7447
PROTOCOLS = ("tcp", "tls")
# protocols whose traffic is readable on the wire; listening on them beyond loopback needs MF_BUS_INSECURE=1
_CLEARTEXT = ("tcp", "udp", "ws")
_LOOPBACK_HOSTS = ("localhost", "[::1]", "::1")
_CELL_RE = re.compile(r"^[A-Za-z0-9_\-]+$")
# <protocol>/<address>[#config]; e.g. tcp/127.0.0.1:7447, tls/host:7447, unixsock-stream//tmp/z.sock
_ENDPOINT_RE = re.compile(r"^[a-z][a-z0-9\-]*/\S+$")


@dataclass(frozen=True)
class BusConfig:
    """Everything needed to open a bus session. `mode=None` means "the file's mode, else peer"."""

    cell: str = DEFAULT_CELL
    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    connect_timeout_s: float = 10.0  # how long opening a client waits for its router (it retries)
    router: str = DEFAULT_ROUTER_ENDPOINT  # where a client connects without `connect` (MF_ROUTER_HOST/PORT)
    certs: Path | None = None  # `mirrorfield certs` directory: TLS, credentials, access control
    user: str = ""  # the identity in `certs` ("" = the service name)
    insecure: bool = False  # allow cleartext listening beyond loopback
    shm_pool_bytes: int = DEFAULT_POOL_BYTES  # bus.shm: 0 = no shared memory (the network only)

    def __post_init__(self) -> None:
        object.__setattr__(self, "connect", tuple(self.connect))
        object.__setattr__(self, "listen", tuple(self.listen))
        if self.config_file is not None:
            object.__setattr__(self, "config_file", Path(self.config_file))
        if self.certs is not None:
            object.__setattr__(self, "certs", Path(self.certs))
            if not Path(self.certs, "ca.crt").is_file():
                raise BusConfigError(f"MF_BUS_CERTS: {str(self.certs)!r} has no ca.crt "
                                     "(make it with `mirrorfield certs DIR`)")
        if self.user and not _CELL_RE.match(self.user):
            raise BusConfigError(f"MF_BUS_USER: {self.user!r} is not an identity name (letters, digits, '_' or '-')")
        if not _ENDPOINT_RE.match(self.router):
            raise BusConfigError(f"MF_ROUTER_HOST / MF_ROUTER_PORT: {self.router!r} is not an endpoint")
        if not isinstance(self.cell, str) or not _CELL_RE.match(self.cell):
            raise BusConfigError(f"MF_CELL: {self.cell!r} is not a cell name (letters, digits, '_' or '-')")
        if self.mode is not None and self.mode not in MODES:
            raise BusConfigError(f"MF_ZENOH_MODE: {self.mode!r} is not one of {', '.join(MODES)}")
        for var, endpoints in (("MF_ZENOH_CONNECT", self.connect), ("MF_ZENOH_LISTEN", self.listen)):
            for endpoint in endpoints:
                if not _ENDPOINT_RE.match(endpoint):
                    raise BusConfigError(
                        f"{var}: {endpoint!r} is not an endpoint like 'tcp/127.0.0.1:7447'")
        if self.config_file is not None and not Path(self.config_file).is_file():
            raise BusConfigError(f"MF_ZENOH_CONFIG: no such file {str(self.config_file)!r}")
        check_pool_bytes(self.shm_pool_bytes)
        if not self.connect_timeout_s >= 0:
            raise BusConfigError(f"MF_ZENOH_CONNECT_TIMEOUT_S: {self.connect_timeout_s!r} must be >= 0 seconds")
        if self.mode == "client" and not self.connect and self.config_file is None:
            raise BusConfigError("MF_ZENOH_CONNECT: client mode needs at least one endpoint to connect to")
        if not self.insecure:
            for endpoint in self.listen:
                refuse_cleartext_beyond_loopback(endpoint, "MF_ZENOH_LISTEN")

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> BusConfig:
        """Read MF_CELL, MF_ZENOH_MODE, MF_ZENOH_CONNECT, MF_ZENOH_LISTEN, MF_ZENOH_CONFIG once."""
        env = os.environ if env is None else env
        config_file = env.get("MF_ZENOH_CONFIG", "").strip()
        certs = env.get("MF_BUS_CERTS", "").strip()
        return cls(
            cell=env.get("MF_CELL", "").strip() or DEFAULT_CELL,
            mode=env.get("MF_ZENOH_MODE", "").strip().lower() or None,
            connect=_endpoints(env.get("MF_ZENOH_CONNECT", "")),
            listen=_endpoints(env.get("MF_ZENOH_LISTEN", "")),
            config_file=Path(config_file) if config_file else None,
            connect_timeout_s=_seconds(env.get("MF_ZENOH_CONNECT_TIMEOUT_S", ""), 10.0),
            router=router_endpoint(env),
            certs=Path(certs) if certs else None,
            user=env.get("MF_BUS_USER", "").strip(),
            insecure=_flag(env.get("MF_BUS_INSECURE", ""), "MF_BUS_INSECURE"),
            shm_pool_bytes=_mib(env.get("MF_BUS_SHM_POOL_MIB", ""), DEFAULT_POOL_BYTES),
        )

    def client_of_router(self, user: str | None = None) -> BusConfig:
        """A tool's config: as given when it names endpoints (or a file, or router mode), else a client of
        `router` (MF_ROUTER_HOST/PORT), where the services connect. `user`: the identity when none is set."""
        config = self if self.user or user is None else self.replace(user=user)
        if config.connect or config.config_file is not None or config.mode == "router":
            return config
        return config.replace(mode=config.mode or "client", connect=(config.router,))

    def replace(self, **changes: Any) -> BusConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def env(self) -> dict[str, str]:
        """The MF_* variables that reproduce this config in a child process."""
        out = {"MF_CELL": self.cell, "MF_ZENOH_CONNECT": ",".join(self.connect),
               "MF_ZENOH_LISTEN": ",".join(self.listen), "MF_ZENOH_MODE": self.mode or "",
               "MF_ZENOH_CONFIG": str(self.config_file) if self.config_file else "",
               "MF_ZENOH_CONNECT_TIMEOUT_S": str(self.connect_timeout_s),
               "MF_BUS_CERTS": str(self.certs) if self.certs else "", "MF_BUS_USER": self.user,
               "MF_BUS_INSECURE": "1" if self.insecure else "",
               "MF_BUS_SHM_POOL_MIB": _mib_text(self.shm_pool_bytes)}
        return out

    def file_settings(self) -> dict[str, Any]:
        """The json5 file parsed (empty without a file); BusConfigError if it is not a json5 object."""
        if self.config_file is None:
            return {}
        try:
            data = json5.loads(Path(self.config_file).read_text())
        except (OSError, ValueError) as exc:
            raise BusConfigError(f"MF_ZENOH_CONFIG: cannot read {str(self.config_file)!r}: {exc}") from exc
        if not isinstance(data, dict):
            raise BusConfigError(f"MF_ZENOH_CONFIG: {str(self.config_file)!r} must hold a json5 object")
        return data

    def shm_enabled(self) -> bool:
        """Whether the session uses zenoh's shared memory: a pool, and the json5 file does not turn it off."""
        shared = self.file_settings().get("transport", {}).get("shared_memory", {})
        return self.shm_pool_bytes > 0 and shared.get("enabled", True) is not False

    def effective_mode(self) -> str:
        if self.mode is not None:
            return self.mode
        mode = self.file_settings().get("mode", "peer")
        if mode not in MODES:
            raise BusConfigError(f"MF_ZENOH_CONFIG: key 'mode': {mode!r} is not one of {', '.join(MODES)}")
        return mode

    def to_zenoh(self, service: str = "") -> zenoh.Config:
        """The zenoh.Config: the file's settings unchanged, then mode, endpoints and scouting on top, then
        (with `certs`) TLS, credentials of `user` (default `service`) and a router's access control."""
        settings = self.file_settings()
        mode = self.effective_mode()
        if not self.insecure:
            for endpoint in settings.get("listen", {}).get("endpoints", []) if not self.listen else ():
                refuse_cleartext_beyond_loopback(str(endpoint), "MF_ZENOH_CONFIG listen/endpoints")
        try:
            conf = zenoh.Config.from_file(str(self.config_file)) if settings else zenoh.Config()
        except Exception as exc:  # zenoh rejects an unknown or mistyped key; its text names the key
            raise BusConfigError(f"MF_ZENOH_CONFIG: zenoh rejects {str(self.config_file)!r}: {exc}") from exc
        multicast = settings.get("scouting", {}).get("multicast", {}).get("enabled", False)
        _insert(conf, "mode", mode, "MF_ZENOH_MODE")
        _insert(conf, "scouting/multicast/enabled", bool(multicast), "MF_ZENOH_CONFIG")
        if self.connect:
            _insert(conf, "connect/endpoints", list(self.connect), "MF_ZENOH_CONNECT")
        if settings.get("connect", {}).get("timeout_ms") is None:
            # a client started before its router retries for this long instead of failing at once
            _insert(conf, "connect/timeout_ms", int(self.connect_timeout_s * 1000), "MF_ZENOH_CONNECT_TIMEOUT_S")
        shared = settings.get("transport", {}).get("shared_memory", {})
        _insert(conf, "transport/shared_memory/enabled", self.shm_enabled(), "MF_BUS_SHM_POOL_MIB")
        if "transport_optimization" not in shared:
            # one pool per process, bus.shm's, of a stated size: not zenoh's implicit second pool
            _insert(conf, "transport/shared_memory/transport_optimization/enabled", False, "MF_BUS_SHM_POOL_MIB")
        if self.listen:
            _insert(conf, "listen/endpoints", list(self.listen), "MF_ZENOH_LISTEN")
        elif mode == "peer" and not settings.get("listen", {}).get("endpoints"):
            # zenoh's peer default listens on every interface (tcp/[::]:0); a peer is reachable on loopback
            # unless told otherwise, like the router
            _insert(conf, "listen/endpoints", ["tcp/127.0.0.1:0"], "MF_ZENOH_LISTEN")
        if self.certs is not None:
            from bus import credentials  # only deployments with certificates read them

            for key, value in credentials.zenoh_settings(self.certs, self.user or service, mode).items():
                _insert(conf, key, value, "MF_BUS_CERTS")
        return conf


def router_endpoint(env: Mapping[str, str]) -> str:
    """Where clients connect: `<MF_BUS_PROTO>/<MF_ROUTER_HOST>:<MF_ROUTER_PORT>` (default tcp/127.0.0.1:7447,
    the same defaults as compose.yaml's, so tools and services meet at the same endpoint)."""
    proto = env.get("MF_BUS_PROTO", "").strip().lower() or "tcp"
    if proto not in PROTOCOLS:
        raise BusConfigError(f"MF_BUS_PROTO: {proto!r} is not one of {', '.join(PROTOCOLS)}")
    host = env.get("MF_ROUTER_HOST", "").strip() or "127.0.0.1"
    port = env.get("MF_ROUTER_PORT", "").strip() or str(DEFAULT_ROUTER_PORT)
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise BusConfigError(f"MF_ROUTER_PORT: {port!r} is not a port number")
    if not re.match(r"^[A-Za-z0-9.\-]+$|^\[[0-9A-Fa-f:]+\]$", host):
        raise BusConfigError(f"MF_ROUTER_HOST: {host!r} is not a host name or address")
    return f"{proto}/{host}:{port}"


def refuse_cleartext_beyond_loopback(endpoint: str, source: str) -> None:
    """BusConfigError when `endpoint` listens in cleartext (tcp, udp, ws) on an address other than loopback:
    anyone who reaches that address could join the bus unseen. TLS (tls/, quic/) or MF_BUS_INSECURE=1."""
    proto, _, rest = endpoint.partition("/")
    if proto not in _CLEARTEXT:
        return
    host = rest.split("#", 1)[0].rsplit(":", 1)[0]
    if host.startswith("127.") or host in _LOOPBACK_HOSTS:
        return
    raise BusConfigError(
        f"{source}: {endpoint!r} listens without TLS on a non-loopback address; listen on tls/ with "
        "MF_BUS_CERTS (make them with `mirrorfield certs DIR`), or set MF_BUS_INSECURE=1 to allow it explicitly")


def _flag(text: str, var: str) -> bool:
    value = text.strip().lower()
    if value in ("", "0", "false", "no"):
        return False
    if value in ("1", "true", "yes"):
        return True
    raise BusConfigError(f"{var}: {text!r} is not 1 or 0")


def _seconds(text: str, default: float) -> float:
    if not text.strip():
        return default
    try:
        return float(text)
    except ValueError:
        raise BusConfigError(f"MF_ZENOH_CONNECT_TIMEOUT_S: {text!r} is not a number of seconds") from None


def _mib(text: str, default: int) -> int:
    if not text.strip():
        return default
    try:
        mib = float(text)
    except ValueError:
        raise BusConfigError(f"MF_BUS_SHM_POOL_MIB: {text!r} is not a number of MiB") from None
    if not mib >= 0:
        raise BusConfigError(f"MF_BUS_SHM_POOL_MIB: {text!r} must be 0 (off) or more MiB")
    return round(mib * 1024 * 1024)


def _mib_text(n_bytes: int) -> str:
    return repr(n_bytes / (1024 * 1024))


def _endpoints(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(",") if part.strip())


def _insert(conf: zenoh.Config, key: str, value: Any, source: str) -> None:
    try:
        conf.insert_json5(key, json5.dumps(value))
    except Exception as exc:
        raise BusConfigError(f"{source}: zenoh rejects {key} = {value!r}: {exc}") from exc
