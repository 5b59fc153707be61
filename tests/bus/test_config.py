"""BusConfig: read once from MF_* variables, mapped onto zenoh's config, clear errors naming the variable."""

import json

import pytest

from bus.config import BusConfig
from bus.errors import BusConfigError
from bus.keys import Keys, parse


def _json(conf, key):
    return json.loads(conf.get_json(key))


def test_defaults_are_cell0_peer_and_no_multicast():
    config = BusConfig.from_env({})
    conf = config.to_zenoh()
    assert config.cell == "cell0"
    assert _json(conf, "mode") == "peer"
    assert _json(conf, "scouting/multicast/enabled") is False


def test_environment_sets_mode_and_endpoints():
    config = BusConfig.from_env({"MF_CELL": "cellA", "MF_ZENOH_MODE": "client",
                                 "MF_ZENOH_CONNECT": "tcp/127.0.0.1:7447, tcp/10.0.0.2:7447",
                                 "MF_ZENOH_LISTEN": "tcp/127.0.0.1:0"})
    conf = config.to_zenoh()
    assert config.cell == "cellA"
    assert _json(conf, "mode") == "client"
    assert _json(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447", "tcp/10.0.0.2:7447"]
    assert _json(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]


@pytest.mark.parametrize("env, variable", [
    ({"MF_ZENOH_MODE": "server"}, "MF_ZENOH_MODE"),
    ({"MF_ZENOH_CONNECT": "127.0.0.1:7447"}, "MF_ZENOH_CONNECT"),
    ({"MF_ZENOH_LISTEN": "tcp/"}, "MF_ZENOH_LISTEN"),
    ({"MF_CELL": "cell/0"}, "MF_CELL"),
    ({"MF_CELL": "cell*"}, "MF_CELL"),
    ({"MF_ZENOH_MODE": "client"}, "MF_ZENOH_CONNECT"),
    ({"MF_ZENOH_CONFIG": "/no/such/file.json5"}, "MF_ZENOH_CONFIG"),
])
def test_bad_variables_are_named(env, variable):
    with pytest.raises(BusConfigError, match=variable):
        BusConfig.from_env(env)


def test_json5_file_passes_through_tls_and_user_password(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text("""{
      // comments are fine: json5
      mode: "client",
      connect: { endpoints: ["tls/localhost:7447"] },
      transport: {
        link: { tls: { root_ca_certificate: "/etc/mf/ca.pem" } },
        auth: { usrpwd: { user: "robot", password: "secret" } },
      },
    }""")
    conf = BusConfig.from_env({"MF_ZENOH_CONFIG": str(path)}).to_zenoh()
    assert _json(conf, "mode") == "client"
    assert _json(conf, "connect/endpoints") == ["tls/localhost:7447"]
    assert _json(conf, "transport/link/tls/root_ca_certificate") == "/etc/mf/ca.pem"
    assert _json(conf, "transport/auth/usrpwd/user") == "robot"
    assert _json(conf, "scouting/multicast/enabled") is False


def test_environment_overrides_the_file(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{mode: "client", connect: {endpoints: ["tcp/10.0.0.1:7447"]}}')
    conf = BusConfig.from_env({"MF_ZENOH_CONFIG": str(path), "MF_ZENOH_MODE": "peer",
                               "MF_ZENOH_CONNECT": "tcp/127.0.0.1:7447"}).to_zenoh()
    assert _json(conf, "mode") == "peer"
    assert _json(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]


def test_file_may_turn_multicast_on_explicitly(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{scouting: {multicast: {enabled: true}}}')
    conf = BusConfig.from_env({"MF_ZENOH_CONFIG": str(path)}).to_zenoh()
    assert _json(conf, "scouting/multicast/enabled") is True


@pytest.mark.parametrize("text, expected", [
    ('{bogus: 1}', "bogus"),
    ('{mode: ', "cannot read"),
    ('[1, 2]', "json5 object"),
    ('{mode: "server"}', "key 'mode'"),
], ids=["unknown-key", "syntax", "not-object", "bad-mode"])
def test_bad_files_are_reported_with_the_variable_and_key(tmp_path, text, expected):
    path = tmp_path / "zenoh.json5"
    path.write_text(text)
    with pytest.raises(BusConfigError, match=f"MF_ZENOH_CONFIG.*{expected}"):
        BusConfig.from_env({"MF_ZENOH_CONFIG": str(path)}).to_zenoh()


def test_env_round_trips_through_a_child_environment():
    config = BusConfig(cell="c2", mode="client", connect=("tcp/127.0.0.1:9000",))
    assert BusConfig.from_env(config.env()) == config


def test_keys_follow_the_contract():
    keys = Keys("cell0")
    assert keys.twin_clock == "mf/cell0/twin/clock"
    assert keys.camera_frame("left") == "mf/cell0/camera/frame/left"
    assert keys.health("planner") == "mf/cell0/health/planner"
    assert keys.health_all == "mf/cell0/health/**"
    assert keys.health_token("planner", 42, "ab12") == "mf/cell0/health/planner/42/ab12"
    assert parse(keys.camera_frame("left")) == ("cell0", "camera", "frame/left")


@pytest.mark.parametrize("bad", ["a/b", "*", "**", "", "a b"])
def test_key_chunks_are_validated(bad):
    with pytest.raises(BusConfigError):
        Keys("cell0").key("twin", bad)
