"""A deployment's credentials directory (made by `mirrorfield certs DIR`) turned into zenoh settings.

    DIR/ca.crt                          the development CA every process trusts
    DIR/identities/<name>.crt|.key      one certificate per identity (services, tools, one per router)
    DIR/identities/<name>.password      its password for zenoh's user/password authentication
    DIR/users.txt                       "name:password" lines: the dictionary routers check logins against

Every process talks TLS with its own certificate (mutual TLS: a router refuses a peer without a certificate
signed by the CA), logs in as its identity (usrpwd), and a router enforces the access-control policy of
bus/access.py on the identities it knows. Identities whose name starts with "router" are routers.
Errors are BusConfigError naming the file or identity.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bus.errors import BusConfigError

ROUTER_PREFIX = "router"


def identity_files(certs: Path, name: str) -> tuple[Path, Path, Path]:
    """(certificate, private key, password file) of identity `name`; BusConfigError if one is missing."""
    base = Path(certs) / "identities"
    files = (base / f"{name}.crt", base / f"{name}.key", base / f"{name}.password")
    missing = [p.name for p in files if not p.is_file()]
    if missing:
        known = sorted(p.stem for p in base.glob("*.crt")) if base.is_dir() else []
        raise BusConfigError(f"MF_BUS_USER: no identity {name!r} in {str(certs)!r} (missing {', '.join(missing)}; "
                             f"identities there: {', '.join(known) or 'none'}); add it with "
                             f"`mirrorfield certs {certs} --user {name}`")
    return files


def users(certs: Path) -> dict[str, str]:
    """The login dictionary DIR/users.txt as {name: password}."""
    path = Path(certs) / "users.txt"
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise BusConfigError(f"MF_BUS_CERTS: cannot read {str(path)!r}: {exc}") from exc
    out = {}
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        name, sep, password = line.partition(":")
        if not sep or not name or not password:
            raise BusConfigError(f"MF_BUS_CERTS: {str(path)!r} line {n} is not 'name:password'")
        out[name] = password
    return out


def is_router(name: str) -> bool:
    return name.startswith(ROUTER_PREFIX)


def zenoh_settings(certs: Path, name: str, mode: str) -> dict[str, Any]:
    """zenoh config keys -> values for identity `name` in `mode` (client | peer | router)."""
    from bus import access

    if not name:
        raise BusConfigError("MF_BUS_USER: credentials are in use but no identity is named")
    crt, key, password_file = identity_files(certs, name)
    out: dict[str, Any] = {
        "transport/link/tls/root_ca_certificate": str(Path(certs) / "ca.crt"),
        "transport/link/tls/enable_mtls": True,
        "transport/link/tls/connect_certificate": str(crt),
        "transport/link/tls/connect_private_key": str(key),
        "transport/auth/usrpwd/user": name,
        "transport/auth/usrpwd/password": password_file.read_text().strip(),
    }
    if mode != "client":  # whoever listens shows the same certificate and checks logins
        out["transport/link/tls/listen_certificate"] = str(crt)
        out["transport/link/tls/listen_private_key"] = str(key)
        out["transport/auth/usrpwd/dictionary_file"] = str(Path(certs) / "users.txt")
    if mode == "router":
        out["access_control"] = access.policy(users(certs))
    return out
