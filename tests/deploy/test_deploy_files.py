"""The shipped deploy/ files: compose.yaml follows its own convention; the zenoh configs load; serve works."""

from __future__ import annotations

import importlib.util
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from bus.config import BusConfig
from deploy.launcher.compose import load
from services.commands.serve import load_main

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
MF_SERVICES = ("twin", "camera", "tracking", "cognition", "planner", "trial")


@pytest.fixture(scope="module")
def compose():
    return load(DEPLOY / "compose.yaml", {})


def test_compose_declares_router_hub_and_every_service(compose):
    assert set(compose.services) == {"router", "rerun", *MF_SERVICES}
    assert compose.select(["router", "rerun"]) == ("router", "rerun")


def test_router_and_hub_are_probed_on_their_configurable_ports():
    c = load(DEPLOY / "compose.yaml", {"MF_ROUTER_PORT": "7500", "MF_RERUN_PORT": "9900", "MF_RUN_DIR": "/r"})
    assert c.services["router"].env["MF_ZENOH_LISTEN"] == "tcp/127.0.0.1:7500"
    assert c.services["router"].healthcheck.target == ("127.0.0.1", "7500")
    assert c.services["rerun"].command[:7] == ("python", "-m", "services.telemetry.hub", "--bind", "127.0.0.1",
                                                "--port", "9900")
    assert c.services["rerun"].command[-2:] == ("--save", "/r/run.rrd")
    assert c.services["rerun"].healthcheck.target == ("127.0.0.1", "9900")
    assert c.services["twin"].env["MF_ZENOH_CONNECT"] == "tcp/127.0.0.1:7500"


@pytest.mark.parametrize("name", MF_SERVICES)
def test_each_mirrorfield_service_follows_the_convention(compose, name):
    svc = compose.services[name]
    assert svc.command == ("mirrorfield", "serve", name)
    assert (svc.healthcheck.kind, svc.healthcheck.target) == ("alive", (name,))
    assert svc.env["MF_ZENOH_MODE"] == "client" and svc.env["MF_ZENOH_CONNECT"] == "tcp/127.0.0.1:7447"
    assert {d.service for d in svc.depends_on} & {"router", "twin"}
    assert svc.profiles in (("stack",), ("planned",))
    if svc.profiles == ("stack",):  # started by a plain `mirrorfield up`: the module must be there
        assert importlib.util.find_spec(f"services.nodes.{name}") is not None, f"services/nodes/{name}.py is missing"


@pytest.mark.parametrize("name", ["router", "client"])
def test_zenoh_configs_are_accepted_by_zenoh(name):
    config = BusConfig.from_env({"MF_ZENOH_CONFIG": str(DEPLOY / "zenoh" / f"{name}.json5")})
    assert config.effective_mode() == name
    config.to_zenoh()


def test_compose_bus_settings_resolve_the_client_config(compose):
    env = compose.bus_env()
    assert Path(env["MF_ZENOH_CONFIG"]) == DEPLOY / "zenoh" / "client.json5"
    assert BusConfig.from_env(env).effective_mode() == "client"


def test_serve_loads_a_service_main_and_rejects_what_is_not_one():
    assert load_main("router").__name__ == "main"
    with pytest.raises(ValueError, match="no service 'nosuch'"):
        load_main("nosuch")
    with pytest.raises(ValueError, match="no service 'cli'"):  # the CLI is not under services/nodes/
        load_main("cli")
    with pytest.raises(ValueError, match="not a service name"):
        load_main("../x")


def test_serve_of_an_unknown_service_exits_2_with_a_message():
    result = subprocess.run([sys.executable, "-m", "services.cli", "serve", "nosuch"], capture_output=True,
                            text=True, timeout=30)
    assert result.returncode == 2 and "no service 'nosuch'" in result.stderr


def test_dockerfile_installs_with_the_setup_script_on_bookworm():
    text = (DEPLOY / "Dockerfile").read_text()
    assert "FROM debian:bookworm" in text and "deploy/setup.sh" in text


def probe(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.probe", *args], capture_output=True, text=True,
                          timeout=30)


def test_tcp_probe_command_tells_an_open_port_from_a_closed_one():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        port = server.getsockname()[1]
        assert probe("tcp", f"127.0.0.1:{port}").returncode == 0
    closed = probe("tcp", f"127.0.0.1:{port}")
    assert closed.returncode == 1 and "nothing accepts TCP connections" in closed.stderr
    assert probe("tcp", "nohostport").returncode == 2


def test_alive_probe_command_fails_clearly_without_a_router():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    result = subprocess.run([sys.executable, "-m", "deploy.probe", "alive", "twin", "--timeout", "0.5"],
                            capture_output=True, text=True, timeout=30,
                            env={**os.environ, "MF_ZENOH_MODE": "client",
                                 "MF_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}"})
    assert result.returncode == 1 and "cannot query liveliness" in result.stderr
