"""`mirrorfield certs DIR [--router NAME=HOST[,HOST...]]... [--user NAME]... [--days N]`: a deployment's
development CA, certificates and credentials (bus/credentials.py describes the layout), made with the
`cryptography` package.

Every identity gets an EC P-256 key, a certificate signed by the CA (CN = the identity; routers also carry
their host names and addresses, plus localhost and 127.0.0.1, as subject alternative names, because
clients check the name they dialled) and a random password; users.txt is the routers' login dictionary.
Running it again on the same DIR keeps the CA and every identity already there and adds the new ones,
so a host added later trusts and is trusted by the others. Copy DIR to every host (a development
deployment: in production each host gets only its own identities and ca.crt, never ca.key).
Default identities: one router "router" on 127.0.0.1, the services (bus/registry.py), "trial" (the protocol:
`experiment`, `demo` log in as it) and "observer" (read-only tools: `topic`, the launcher's health).
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import re
import secrets
import sys
from pathlib import Path

_NAME_RE = re.compile(r"^[A-Za-z0-9_\-]+$")
DEFAULT_IDENTITIES = ("twin", "camera", "tracking", "cognition", "planner", "trial", "observer")


def add_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    parser.add_argument("dir", type=Path, help="where to write (created; existing identities are kept)")
    parser.add_argument("--router", action="append", default=[], metavar="NAME=HOST[,HOST...]",
                        help="a router identity and the names/addresses clients reach it by (repeatable; "
                             "default router=127.0.0.1); NAME must start with 'router'")
    parser.add_argument("--user", action="append", default=[], metavar="NAME",
                        help="an extra identity (repeatable; the services, trial and observer are always made)")
    parser.add_argument("--days", type=int, default=365, help="validity of new certificates (default 365)")


def parse_router(text: str) -> tuple[str, tuple[str, ...]]:
    """'router-a=10.0.0.1,host-a' -> ('router-a', ('10.0.0.1', 'host-a')); ValueError naming what is wrong."""
    name, sep, hosts = text.partition("=")
    names = tuple(h.strip() for h in hosts.split(",") if h.strip())
    if not sep or not names:
        raise ValueError(f"--router {text!r}: expected NAME=HOST[,HOST...]")
    if not _NAME_RE.match(name) or not name.startswith("router"):
        raise ValueError(f"--router {text!r}: the name must start with 'router' (letters, digits, '_', '-')")
    return name, names


def _write(path: Path, data: bytes, private: bool) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _san(host: str):
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


class Authority:
    """The development CA of DIR (loaded when DIR has one, else made)."""

    def __init__(self, root: Path, days: int) -> None:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID

        self.root, self.days = root, days
        crt, key = root / "ca.crt", root / "ca.key"
        if crt.is_file() and key.is_file():
            self.cert = x509.load_pem_x509_certificate(crt.read_bytes())
            self.key = serialization.load_pem_private_key(key.read_bytes(), password=None)
            self.made = False
            return
        self.key = ec.generate_private_key(ec.SECP256R1())
        name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "mirrorfield development CA")])
        now = datetime.datetime.now(datetime.timezone.utc)
        self.cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
                     .public_key(self.key.public_key()).serial_number(x509.random_serial_number())
                     .not_valid_before(now - datetime.timedelta(minutes=5))
                     .not_valid_after(now + datetime.timedelta(days=10 * days))
                     .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                     .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                                  content_commitment=False, key_encipherment=False,
                                                  data_encipherment=False, key_agreement=False,
                                                  encipher_only=False, decipher_only=False), critical=True)
                     .sign(self.key, hashes.SHA256()))
        _write(key, self.key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()), private=True)
        _write(crt, self.cert.public_bytes(serialization.Encoding.PEM), private=False)
        self.made = True

    def issue(self, name: str, hosts: tuple[str, ...] = ()) -> bool:
        """Key, certificate and password of identity `name` (kept when already there); True when made."""
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

        base = self.root / "identities"
        crt, key, password = base / f"{name}.crt", base / f"{name}.key", base / f"{name}.password"
        if crt.is_file() and key.is_file() and password.is_file():
            return False
        private = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.timezone.utc)
        alt = [_san(h) for h in dict.fromkeys((*hosts, "localhost", "127.0.0.1"))] if hosts else [x509.DNSName(name)]
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
                .issuer_name(self.cert.subject).public_key(private.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=self.days))
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.SubjectAlternativeName(alt), critical=False)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                .sign(self.key, hashes.SHA256()))
        _write(key, private.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                          serialization.NoEncryption()), private=True)
        _write(crt, cert.public_bytes(serialization.Encoding.PEM), private=False)
        _write(password, secrets.token_urlsafe(24).encode(), private=True)
        return True


def make(root: Path, routers: dict[str, tuple[str, ...]], users: tuple[str, ...] = (), days: int = 365) -> list[str]:
    """Write (or complete) the credentials directory `root`; the identities made now."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for name in users:
        if not _NAME_RE.match(name):
            raise ValueError(f"--user {name!r}: letters, digits, '_' or '-' only")
    ca = Authority(root, days)
    made = ["ca"] if ca.made else []
    for name, hosts in routers.items():
        if ca.issue(name, hosts):
            made.append(name)
    for name in dict.fromkeys((*DEFAULT_IDENTITIES, *users)):
        if ca.issue(name):
            made.append(name)
    lines = [f"{p.stem}:{p.read_text().strip()}" for p in sorted((root / "identities").glob("*.password"))]
    _write(root / "users.txt", ("\n".join(lines) + "\n").encode(), private=True)
    return made


def run(args: argparse.Namespace) -> int:
    try:
        routers = dict(parse_router(r) for r in args.router) or {"router": ("127.0.0.1",)}
        if args.days < 1:
            raise ValueError(f"--days {args.days}: must be >= 1")
        made = make(args.dir, routers, tuple(args.user), args.days)
    except (ValueError, OSError) as exc:
        print(f"mirrorfield certs: {exc}", file=sys.stderr)
        return 1
    print(f"{args.dir}: made {', '.join(made) if made else 'nothing new'}; identities in {args.dir / 'identities'}")
    return 0
