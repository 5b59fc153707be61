"""One deployment per host: where a router listens vs where clients connect, router meshes, the hub's bind
address, tools that connect where the services do, and `--only` on a host whose router runs apart."""

from __future__ import annotations

from pathlib import Path

import pytest

from bus.config import BusConfig, router_endpoint
from bus.errors import BusConfigError
from deploy.launcher.compose import ComposeError, from_data, load
from services.commands.topic import tool_config
from services.nodes.router import router_config

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
HOST_B = {"MF_ROUTER_BIND": "10.213.2.1", "MF_ROUTER_HOST": "10.213.2.1", "MF_ROUTER_PORT": "7600",
          "MF_ROUTER_PEERS": "tls/10.213.1.1:7600,tls/10.213.3.1:7600", "MF_BUS_PROTO": "tls",
          "MF_ROUTER_NAME": "router-b", "MF_RERUN_HOST": "10.213.1.1", "MF_RERUN_BIND": "10.213.2.1",
          "MF_RUN_DIR": "/r"}


def test_router_listens_on_its_bind_address_and_links_to_the_other_routers():
    c = load(DEPLOY / "compose.yaml", HOST_B)
    env = c.services["router"].env
    assert env["MF_ZENOH_LISTEN"] == "tls/10.213.2.1:7600"
    assert env["MF_ZENOH_CONNECT"] == "tls/10.213.1.1:7600,tls/10.213.3.1:7600"
    assert env["MF_BUS_USER"] == "router-b"
    assert c.services["router"].healthcheck.target == ("10.213.2.1", "7600")


def test_services_connect_to_their_host_router_and_send_telemetry_to_the_hub_host():
    c = load(DEPLOY / "compose.yaml", HOST_B)
    for name in ("twin", "cognition", "planner"):
        env = c.services[name].env
        assert env["MF_ZENOH_CONNECT"] == "tls/10.213.2.1:7600"
        assert env["MF_RERUN_URL"] == "rerun+http://10.213.1.1:9876/proxy"
        assert env["MF_BUS_USER"] == ""  # each logs in as itself
    assert c.services["rerun"].command[3:5] == ("--bind", "10.213.2.1")
    assert c.bus_env()["MF_BUS_USER"] == "observer"  # the launcher's liveliness watch only reads


def test_one_service_on_a_host_starts_without_what_runs_elsewhere():
    c = load(DEPLOY / "compose.yaml", {})
    assert c.select(["cognition"]) == ("router", "rerun", "cognition")  # docker compose up cognition: deps too
    assert c.select(["cognition", "planner"], ["router"]) == ("router", "cognition", "planner")  # hub elsewhere
    assert c.select(["cognition"], ["host-b"]) == ("cognition",)  # router and hub elsewhere
    assert c.select([], ["router"]) == ("router",)
    assert set(c.select()) >= {"router", "rerun", "twin"}  # a plain `up`: everything, as before
    assert c.select(["trial"]) == c.start_order()  # trial depends on every other service


def test_required_must_be_a_boolean():
    data = {"services": {"a": {"command": ["x"]},
                         "b": {"command": ["y"], "depends_on": {"a": {"condition": "service_started",
                                                                      "required": "no"}}}}}
    with pytest.raises(ComposeError, match=r"services.b.depends_on.a.required"):
        from_data(data, DEPLOY)


@pytest.mark.parametrize("env, expected", [
    ({}, "tcp/127.0.0.1:7447"),
    ({"MF_ROUTER_HOST": "10.213.1.1", "MF_ROUTER_PORT": "7600"}, "tcp/10.213.1.1:7600"),
    ({"MF_ROUTER_HOST": "10.213.1.1", "MF_BUS_PROTO": "tls"}, "tls/10.213.1.1:7447"),
], ids=["default", "host-and-port", "tls"])
def test_tools_connect_where_the_services_connect(env, expected):
    config = tool_config(BusConfig.from_env(env))
    assert (config.mode, config.connect) == ("client", (expected,))
    assert router_endpoint(env) == expected


def test_a_tool_keeps_explicit_endpoints_and_takes_its_identity_unless_one_is_set():
    config = tool_config(BusConfig.from_env({"MF_ZENOH_CONNECT": "tcp/127.0.0.1:9"}), user="observer")
    assert config.connect == ("tcp/127.0.0.1:9",) and config.user == "observer"
    assert tool_config(BusConfig.from_env({"MF_BUS_USER": "trial"}), user="observer").user == "trial"


def test_the_router_listens_by_default_where_its_clients_connect():
    config = router_config(BusConfig.from_env({"MF_ROUTER_PORT": "7601"}))
    assert config.mode == "router" and config.listen == ("tcp/127.0.0.1:7601",)


@pytest.mark.parametrize("env, names", [
    ({"MF_ROUTER_PORT": "http"}, "MF_ROUTER_PORT"),
    ({"MF_BUS_PROTO": "udp"}, "MF_BUS_PROTO"),
    ({"MF_ROUTER_HOST": "a b"}, "MF_ROUTER_HOST"),
    ({"MF_BUS_INSECURE": "maybe"}, "MF_BUS_INSECURE"),
    ({"MF_BUS_CERTS": "/nonexistent"}, "MF_BUS_CERTS"),
    ({"MF_BUS_USER": "a/b"}, "MF_BUS_USER"),
], ids=["port", "proto", "host", "insecure", "certs", "user"])
def test_bad_deployment_settings_name_the_variable(env, names):
    with pytest.raises(BusConfigError, match=names):
        BusConfig.from_env(env)


@pytest.mark.parametrize("endpoint", ["tcp/0.0.0.0:7447", "tcp/10.213.1.1:7447", "tcp/[::]:7447", "udp/10.0.0.1:1"])
def test_listening_in_cleartext_beyond_loopback_is_refused(endpoint):
    with pytest.raises(BusConfigError, match="without TLS.*MF_BUS_INSECURE=1"):
        BusConfig(mode="router", listen=(endpoint,))
    assert BusConfig(mode="router", listen=(endpoint,), insecure=True).listen == (endpoint,)


@pytest.mark.parametrize("endpoint", ["tcp/127.0.0.1:7447", "tcp/localhost:7447", "tls/0.0.0.0:7447",
                                      "tcp/[::1]:7447", "unixsock-stream//tmp/z.sock"])
def test_loopback_and_tls_listening_are_allowed(endpoint):
    assert BusConfig(mode="router", listen=(endpoint,)).listen == (endpoint,)


def test_cleartext_listening_from_a_config_file_is_refused_too(tmp_path):
    path = tmp_path / "r.json5"
    path.write_text('{mode: "router", listen: {endpoints: ["tcp/0.0.0.0:7447"]}}')
    with pytest.raises(BusConfigError, match="MF_ZENOH_CONFIG listen/endpoints"):
        BusConfig(config_file=path).to_zenoh()


def test_a_peer_without_listen_endpoints_listens_on_loopback_only():
    import json

    conf = BusConfig(mode="peer").to_zenoh()
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]


@pytest.mark.parametrize("env", [{}, {"MF_BUS_CERTS": ""}, {"MF_ROUTER_HOST": "10.213.1.1", "MF_BUS_PROTO": "tls"},
                                 {"MF_ROUTER_PORT": "7601", "MF_BUS_PROTO": "tcp"}], ids=["default", "no-certs",
                                                                                          "tls", "port"])
def test_tools_and_compose_services_agree_on_the_endpoint(env):
    service = load(DEPLOY / "compose.yaml", env).services["planner"].env["MF_ZENOH_CONNECT"]
    assert tool_config(BusConfig.from_env(env)).connect == (service,)


def test_the_viewer_and_the_experiment_find_the_hub_on_its_host():
    from services.commands.experiment import telemetry_env
    from services.commands.viewer import hub_url

    env = {"MF_RERUN_HOST": "10.213.1.1", "MF_RERUN_PORT": "9900"}
    assert hub_url(env) == "rerun+http://10.213.1.1:9900/proxy"
    assert hub_url({}) == "rerun+http://127.0.0.1:9876/proxy"
    assert telemetry_env({**env, "MF_RERUN_URL": "rerun+http://x:1/proxy"})["MF_RERUN_URL"] == "rerun+http://x:1/proxy"
