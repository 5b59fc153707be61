"""Hosts as Linux network namespaces for the multi-host tests: three namespaces joined pairwise by veth
links (a triangle), with addresses that exist only inside them (10.213.<link>.<1|2>), loopback up in each.

    with Hosts.triangle(tag) as hosts:           # namespaces and links made, removed on exit
        hosts.run("a", ["mirrorfield", "up", ...], env)   # a command inside host a's namespace
        hosts.link_down("a", "c"); hosts.link_up("a", "c")

Root only: `unavailable()` says why the tests must be skipped elsewhere.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import uuid
from dataclasses import dataclass, field

# link index -> (host, host): the third octet of the link's /24
LINKS = {1: ("a", "b"), 2: ("b", "c"), 3: ("a", "c")}


def _ip(*args: str, ns: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    argv = ["ip", "netns", "exec", ns, "ip", *args] if ns else ["ip", *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=30, check=check)


def unavailable() -> str | None:
    """Why network namespaces cannot be used here (None when they can)."""
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs as root)"
    if shutil.which("ip") is None:
        return "the `ip` command (iproute2) is not installed"
    probe = f"mfprobe{uuid.uuid4().hex[:6]}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` fails here: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


@dataclass
class Hosts:
    tag: str
    names: dict[str, str] = field(default_factory=dict)  # host -> namespace

    @classmethod
    def triangle(cls, tag: str | None = None) -> Hosts:
        return cls(tag or uuid.uuid4().hex[:6])

    def veth(self, link: int, host: str) -> str:
        return f"mf{self.tag}{link}{host}"  # <= 15 characters

    def address(self, host: str, peer: str) -> str:
        """The address of `host` on its link to `peer`."""
        for n, pair in LINKS.items():
            if set(pair) == {host, peer}:
                return f"10.213.{n}.{pair.index(host) + 1}"
        raise KeyError((host, peer))

    def addresses(self, host: str) -> list[str]:
        return [self.address(host, peer) for peer in "abc" if peer != host]

    def __enter__(self) -> Hosts:
        try:
            for host in "abc":
                ns = f"mf{self.tag}{host}"
                _ip("netns", "add", ns)
                self.names[host] = ns
                _ip("link", "set", "lo", "up", ns=ns)
            for n, (x, y) in LINKS.items():
                _ip("link", "add", self.veth(n, x), "type", "veth", "peer", "name", self.veth(n, y))
                for host in (x, y):
                    _ip("link", "set", self.veth(n, host), "netns", self.names[host])
                    peer = y if host == x else x
                    _ip("addr", "add", f"{self.address(host, peer)}/24", "dev", self.veth(n, host), ns=self.names[host])
                    _ip("link", "set", self.veth(n, host), "up", ns=self.names[host])
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        for ns in self.names.values():  # deleting a namespace deletes its ends of the veth links
            _ip("netns", "del", ns, check=False)
        self.names.clear()

    def argv(self, host: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.names[host], *argv]

    def run(self, host: str, argv: list[str], env: dict[str, str], timeout: float = 120.0,
            **kwargs) -> subprocess.CompletedProcess:
        return subprocess.run(self.argv(host, argv), env=env, capture_output=True, text=True, timeout=timeout,
                              **kwargs)

    def popen(self, host: str, argv: list[str], env: dict[str, str], **kwargs) -> subprocess.Popen:
        return subprocess.Popen(self.argv(host, argv), env=env, **kwargs)

    def _link(self, x: str, y: str, state: str) -> None:
        n = next(n for n, pair in LINKS.items() if set(pair) == {x, y})
        _ip("link", "set", self.veth(n, x), state, ns=self.names[x])

    def link_down(self, x: str, y: str) -> None:
        """Cut the link between hosts x and y (x's end goes down: nothing passes either way)."""
        self._link(x, y, "down")

    def link_up(self, x: str, y: str) -> None:
        self._link(x, y, "up")
