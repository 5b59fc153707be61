"""The compose file as the launcher reads it: interpolation, durations, validation, order, selection."""

from __future__ import annotations

import textwrap

import pytest

from deploy.launcher.compose import Backoff, RestartPolicy, from_data, load
from deploy.launcher.errors import ComposeError
from deploy.launcher.health import parse_healthcheck
from deploy.launcher.values import interpolate, parse_duration

ENV = {"SET": "x", "EMPTY": ""}


@pytest.mark.parametrize("text, expected", [
    ("$SET", "x"), ("${SET}", "x"), ("a${SET}b", "axb"), ("$$SET", "$SET"), ("${UNSET}", ""),
    ("${UNSET:-d}", "d"), ("${EMPTY:-d}", "d"), ("${EMPTY-d}", ""), ("${UNSET-d}", "d"), ("${SET:-d}", "x"),
    ("${SET:+r}", "r"), ("${EMPTY:+r}", ""), ("${EMPTY+r}", "r"), ("${UNSET+r}", ""),
    ("tcp/127.0.0.1:${PORT:-7447}", "tcp/127.0.0.1:7447"),
], ids=lambda v: repr(v))
def test_interpolation_follows_compose(text, expected):
    assert interpolate(text, ENV, "k") == expected


def test_unset_variables_are_reported():
    missing: set[str] = set()
    interpolate("${A} $B ${C:-c}", {}, "k", missing)
    assert missing == {"A", "B"}


@pytest.mark.parametrize("text, message", [
    ("${UNSET:?give a port}", "required variable UNSET is not set: give a port"),
    ("${EMPTY:?e}", "required variable EMPTY"),
    ("${A:-${B}}", "nested interpolation"),
    ("${1BAD}", "bad interpolation"),
])
def test_bad_interpolation_names_the_key(text, message):
    with pytest.raises(ComposeError, match="services.x.command") as err:
        interpolate(text, ENV, "services.x.command")
    assert message in str(err.value)


@pytest.mark.parametrize("value, seconds", [
    ("2s", 2.0), ("500ms", 0.5), ("1m30s", 90.0), ("1.5s", 1.5), ("1h", 3600.0), (3, 3.0), (0.25, 0.25)])
def test_durations(value, seconds):
    assert parse_duration(value, "k") == pytest.approx(seconds)


@pytest.mark.parametrize("value", ["2", "s", "2 s", "-1s", True, None, -1])
def test_bad_durations_are_rejected(value):
    with pytest.raises(ComposeError, match="k:"):
        parse_duration(value, "k")


def compose(services: str, top: str = ""):
    import yaml
    return from_data(yaml.safe_load(textwrap.dedent(top) + "services:\n" + textwrap.indent(
        textwrap.dedent(services), "  ")), project_dir=__import__("pathlib").Path("/proj"))


def test_start_order_puts_dependencies_first_keeping_file_order_for_ties():
    c = compose("""
        c: {command: [c], depends_on: [a, b]}
        b: {command: [b], depends_on: [a]}
        a: {command: [a]}
        d: {command: [d]}
    """)
    assert c.start_order() == ("a", "d", "b", "c")


def test_a_dependency_cycle_is_named():
    with pytest.raises(ComposeError, match="cycle"):
        compose("""
            a: {command: [a], depends_on: [b]}
            b: {command: [b], depends_on: [a]}
        """)


@pytest.mark.parametrize("spec, message", [
    ("a: {command: [a], comand: [x]}", "services.a: unknown key 'comand'"),
    ("a: {image: x}", "services.a: needs a 'command'"),
    ("a: {command: [a], depends_on: [zz]}", "services.a.depends_on: no service 'zz'"),
    ("a: {command: [a], restart: sometimes}", "services.a.restart: 'sometimes'"),
    ("a: {command: [a], restart: 'always:3'}", "services.a.restart"),
    ("a: {command: [a], stop_signal: SIGNOPE}", "services.a.stop_signal"),
    ("a: {command: [a], environment: {DEBUG: true}}", "services.a.environment.DEBUG: quote booleans"),
    ("a: {command: [a], depends_on: {b: {condition: service_ready}}}\nb: {command: [b]}",
     "services.a.depends_on.b.condition"),
    ("a: {command: [a], depends_on: {b: {condition: service_healthy}}}\nb: {command: [b]}",
     "b has no healthcheck"),
    ("a: {command: [a], healthcheck: {test: [CMD, python, -m, deploy.probe, tcp, nohost]}}", "HOST:PORT"),
    ("a: {command: [a], healthcheck: {test: [CMD, python, -m, deploy.probe, ping, x]}}", "unknown deploy.probe kind"),
    ("a: {command: [a], healthcheck: {test: [RUN, x]}}", "must start with 'CMD'"),
    ("a: {command: [a], healthcheck: {test: [CMD, x], retries: 0}}", "retries"),
    ("a: {command: [a], healthcheck: {test: [CMD, x], intervl: 1s}}", "unknown key 'intervl'"),
])
def test_invalid_services_are_rejected_naming_service_and_key(spec, message):
    with pytest.raises(ComposeError) as err:
        compose(spec)
    assert message in str(err.value)


def test_unknown_top_level_and_launcher_keys_are_rejected():
    with pytest.raises(ComposeError, match="unknown top-level key 'servces'"):
        compose("a: {command: [a]}", "servces: {}\n")
    with pytest.raises(ComposeError, match="x-mirrorfield: unknown key 'bsu'"):
        compose("a: {command: [a]}", "x-mirrorfield: {bsu: {}}\n")


def test_docker_only_keys_and_extensions_are_accepted_and_environment_forms_agree():
    c = compose("""
        a: {command: "prog --flag 'two words'", image: img, network_mode: host, x-note: 1,
            environment: [A=1, B=x=y, FROM_HOST]}
        b: {command: [prog], environment: {A: 1, B: "x=y"}, restart: no}
    """)
    assert c.services["a"].command == ("prog", "--flag", "two words")
    assert c.services["a"].env == {"A": "1", "B": "x=y"} == c.services["b"].env
    assert c.services["b"].restart == RestartPolicy("no")  # YAML reads a bare `no` as false


@pytest.mark.parametrize("policy, code, restarts, again", [
    (RestartPolicy("no"), 1, 0, False), (RestartPolicy("no"), 0, 0, False),
    (RestartPolicy("always"), 0, 5, True), (RestartPolicy("always"), -9, 0, True),
    (RestartPolicy("on-failure"), 0, 0, False), (RestartPolicy("on-failure"), 3, 0, True),
    (RestartPolicy("on-failure"), -9, 0, True), (RestartPolicy("on-failure", 2), 1, 1, True),
    (RestartPolicy("on-failure", 2), 1, 2, False), (RestartPolicy("unless-stopped"), 0, 0, True),
], ids=lambda v: str(v) if not isinstance(v, RestartPolicy) else f"{v.mode}:{v.max_retries}")
def test_restart_policies(policy, code, restarts, again):
    assert policy.should_restart(code, restarts) is again


def test_backoff_doubles_up_to_its_cap():
    assert [Backoff(0.5, 3.0).delay(n) for n in range(5)] == [0.5, 1.0, 2.0, 3.0, 3.0]


def test_selection_by_name_brings_dependencies_and_profiles_gate_the_rest():
    c = compose("""
        router: {command: [r]}
        hub: {command: [h]}
        twin: {command: [t], profiles: [stack], depends_on: [router]}
        trial: {command: [x], profiles: [planned], depends_on: [twin, hub]}
    """, "x-mirrorfield: {default_profiles: [stack]}\n")
    assert c.select() == ("router", "hub", "twin")
    assert c.select(profiles=[]) == ("router", "hub")
    assert c.select(profiles=["planned"]) == ("router", "hub", "twin", "trial")
    assert c.select(["trial"]) == ("router", "hub", "twin", "trial")
    with pytest.raises(ComposeError, match="--only: no service 'nope'"):
        c.select(["nope"])


@pytest.mark.parametrize("test, kind, target", [
    (["CMD", "python", "-m", "deploy.probe", "tcp", "127.0.0.1:7447"], "tcp", ("127.0.0.1", "7447")),
    (["CMD", "python", "-m", "deploy.probe", "alive", "twin"], "alive", ("twin",)),
    (["CMD", "curl", "-f", "http://x"], "cmd", ("curl", "-f", "http://x")),
    (["CMD-SHELL", "test -e /tmp/x"], "cmd", ("/bin/sh", "-c", "test -e /tmp/x")),
    ("test -e /tmp/x", "cmd", ("/bin/sh", "-c", "test -e /tmp/x")),
])
def test_healthcheck_forms(test, kind, target):
    hc = parse_healthcheck({"test": test, "interval": "1s"}, "h")
    assert (hc.kind, hc.target, hc.interval) == (kind, target, 1.0)


def test_disabled_healthchecks():
    assert parse_healthcheck({"test": ["NONE"]}, "h") is None
    assert parse_healthcheck({"test": ["CMD", "x"], "disable": True}, "h") is None


def test_load_interpolates_from_the_given_environment(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("name: p\nservices:\n  a: {command: [serve, '${PORT:-1}'], environment: {X: '${X}'}}\n")
    c = load(path, {"PORT": "9"})
    assert c.services["a"].command == ("serve", "9") and c.services["a"].env == {"X": ""}
    assert c.missing_variables == {"X"} and c.project_dir == tmp_path and c.name == "p"
    path.write_text("services: [a\n")
    with pytest.raises(ComposeError, match="not valid YAML"):
        load(path, {})
