"""The authenticated, access-controlled bus: mutual TLS, user/password logins and the access-control policy
of bus/access.py, enforced by a real zenoh router on the credentials `mirrorfield certs` makes."""

from __future__ import annotations

import asyncio
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh

from bus.access import policy, queryables_used_by
from bus.config import BusConfig
from bus.errors import BusConfigError, BusError
from bus.messages import Ack, Calibrate, Evidence, Reinforcement, Reset, Stage, TrialStart, Trajectory
from bus.session import open_bus
from services.commands import certs as certs_cmd
from tests.deploy.launcher_helpers import REPO, free_port, wait_for

pytestmark = pytest.mark.timeout(120)
DENIED_WAIT_S = 0.6  # a message the router drops never arrives; allowed ones arrive in ~1 ms here


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    root = tmp_path_factory.mktemp("certs")
    certs_cmd.make(root, {"router": ("127.0.0.1",)})
    return root


@pytest.fixture(scope="module")
def router(certs):
    """A secured router in this process: mutual TLS on loopback, logins, default-deny access control."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    session = zenoh.open(BusConfig(mode="router", listen=(endpoint,), certs=certs).to_zenoh("router"))
    yield endpoint
    session.close()


def client(router, certs, cell, user, **changes):
    return open_bus(BusConfig(cell=cell, mode="client", connect=(router,), certs=certs, connect_timeout_s=2.0,
                              **changes), service=user)


@pytest.fixture
def cell():
    return f"sec{free_port()}"


# ------------------------------------------------------------------------------ credentials and policy

def test_certs_makes_a_ca_identities_and_a_login_dictionary_and_keeps_them_on_a_second_run(tmp_path):
    from cryptography import x509

    made = certs_cmd.make(tmp_path, {"router-a": ("10.213.1.1",)})
    assert made[0] == "ca" and {"router-a", "twin", "trial", "observer"} <= set(made)
    assert (tmp_path / "ca.key").stat().st_mode & 0o077 == 0
    assert (tmp_path / "identities" / "twin.key").stat().st_mode & 0o077 == 0
    cert = x509.load_pem_x509_certificate((tmp_path / "identities" / "router-a.crt").read_bytes())
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(ip) for ip in names.get_values_for_type(x509.IPAddress)} == {"10.213.1.1", "127.0.0.1"}
    ca_before = (tmp_path / "ca.crt").read_bytes()
    assert certs_cmd.make(tmp_path, {"router-b": ("10.213.2.1",)}) == ["router-b"]
    assert (tmp_path / "ca.crt").read_bytes() == ca_before
    users = dict(line.split(":", 1) for line in (tmp_path / "users.txt").read_text().split())
    assert {"router-a", "router-b", "twin", "observer"} <= set(users)


@pytest.mark.parametrize("text, error", [("router", "NAME=HOST"), ("twin=10.0.0.1", "must start with 'router'"),
                                         ("router-a=", "NAME=HOST")])
def test_certs_rejects_a_bad_router_argument(text, error):
    with pytest.raises(ValueError, match=error):
        certs_cmd.parse_router(text)


def test_an_unknown_identity_is_named(certs):
    with pytest.raises(BusConfigError, match="no identity 'intruder'.*mirrorfield certs"):
        BusConfig(mode="client", connect=("tls/127.0.0.1:1",), certs=certs, user="intruder").to_zenoh()


def test_the_policy_comes_from_the_registry():
    assert queryables_used_by("trial") == sorted(
        f"mf/*/{k}" for k in ("cognition/trial", "planner/plan", "tracking/calibration", "tracking/scene_query",
                              "tracking/trial", "twin/demo", "twin/execute", "twin/reset", "twin/stage",
                              "twin/stop"))
    assert queryables_used_by("tracking") == ["mf/*/twin/calibrate"]
    assert queryables_used_by("observer") == []
    acl = policy(["router", "twin", "observer"])
    assert acl["default_permission"] == "deny"
    observer = next(p for p in acl["policies"] if p["id"] == "observer")
    rules = {r["id"]: r for r in acl["rules"]}
    assert [rules[r]["key_exprs"] for r in observer["rules"]] == [["mf/*/observer/**"],
                                                                 ["mf/*/health/observer", "mf/*/health/observer/**"]]


# ------------------------------------------------------------------------------ authentication

@pytest.mark.asyncio
async def test_a_client_without_credentials_cannot_connect(router, cell):
    plain = "tcp/" + router.split("/", 1)[1]  # the same port, no TLS, no login
    with pytest.raises(BusError, match="cannot open a zenoh session"):
        async with open_bus(BusConfig(cell=cell, mode="client", connect=(plain,), connect_timeout_s=1.0),
                            service="anonymous"):
            pass


@pytest.mark.asyncio
async def test_a_client_with_a_valid_certificate_but_a_wrong_password_cannot_connect(router, certs, cell, tmp_path):
    forged = tmp_path / "forged"
    shutil.copytree(certs, forged)
    (forged / "identities" / "planner.password").write_text("guessed")
    with pytest.raises(BusError, match="cannot open a zenoh session"):
        async with client(router, forged, cell, "planner"):
            pass


@pytest.mark.asyncio
async def test_a_certificate_from_another_ca_is_refused(router, cell, tmp_path):
    other = tmp_path / "other"
    certs_cmd.make(other, {"router": ("127.0.0.1",)})
    with pytest.raises(BusError, match="cannot open a zenoh session"):
        async with client(router, other, cell, "planner"):
            pass


# ------------------------------------------------------------------------------ access control

async def _arrives(sub, wait: float) -> bool:
    try:
        await asyncio.wait_for(sub.__anext__(), wait)
        return True
    except asyncio.TimeoutError:
        return False


EVIDENCE = Evidence(index=0, grip="FG", grip_confidence=1.0, grip_visible=True, transport=None,
                    transport_confidence=0.0, transport_visible=False, goal=None, goal_confidence=0.0,
                    goal_visible=False, color=None, color_confidence=0.0, hand=None, object=None, t=0.0)


@pytest.mark.asyncio
@pytest.mark.parametrize("key, msg, owner", [
    ("planner_reinforcement", Reinforcement(t=0.0, r=1.0, goal="high"), "planner"),
    ("tracking_evidence", EVIDENCE, "tracking"),
], ids=["reinforcement", "evidence"])
async def test_only_the_owner_publishes_reinforcement_and_evidence(router, certs, cell, key, msg, owner):
    async with client(router, certs, cell, "cognition") as cognition:
        sub = cognition.subscribe(getattr(cognition.keys, key), type(msg))
        for intruder in ("observer", "trial", "camera"):
            async with client(router, certs, cell, intruder) as bus:
                await asyncio.sleep(0.2)
                await bus.publish(getattr(bus.keys, key), msg)
                assert not await _arrives(sub, DENIED_WAIT_S), f"{intruder} could publish on {key}"
        async with client(router, certs, cell, owner) as bus:
            await asyncio.sleep(0.2)
            await bus.publish(getattr(bus.keys, key), msg)
            assert await _arrives(sub, 5.0), f"{owner} could not publish on {key}"


TRAJECTORY = Trajectory(times=np.array([0.0, 1.0]), q=np.zeros((2, 6)))
COMMANDS = [("twin_execute", TRAJECTORY, "twin", "trial"), ("twin_stage", Stage(), "twin", "trial"),
            ("twin_reset", Reset(), "twin", "trial"), ("twin_calibrate", Calibrate(), "twin", "tracking"),
            ("cognition_trial", TrialStart(trial=1, experiment="x"), "cognition", "trial"),
            ("tracking_trial", TrialStart(trial=1, experiment="x"), "tracking", "trial")]


@pytest.mark.asyncio
@pytest.mark.parametrize("key, msg, server, caller", COMMANDS, ids=[c[0] for c in COMMANDS])
async def test_only_the_caller_meant_to_commands_the_twin_and_starts_trials(router, certs, cell, key, msg,
                                                                            server, caller):
    calls = []

    async def handle(req):
        calls.append(req)
        return Ack(note="done")

    async with client(router, certs, cell, server) as bus:
        bus.serve(getattr(bus.keys, key), type(msg), handle)
        for intruder in ("observer", "camera", "planner"):
            async with client(router, certs, cell, intruder) as other:
                with pytest.raises(BusError):
                    await other.request(getattr(other.keys, key), msg, Ack, timeout=DENIED_WAIT_S)
        assert calls == []
        async with client(router, certs, cell, caller) as allowed:
            assert (await allowed.request(getattr(allowed.keys, key), msg, Ack, timeout=5.0)).note == "done"
        assert len(calls) == 1


@pytest.mark.asyncio
async def test_only_the_twin_serves_twin_commands(router, certs, cell):
    """An impostor cannot declare the twin's queryable: the trial's request reaches nobody."""
    async with client(router, certs, cell, "camera") as impostor:
        impostor.serve(impostor.keys.twin_execute, Trajectory, lambda req: asyncio.sleep(0, Ack()))
        async with client(router, certs, cell, "trial") as trial:
            with pytest.raises(BusError):
                await trial.request(trial.keys.twin_execute, TRAJECTORY, Ack, timeout=DENIED_WAIT_S)


# ------------------------------------------------------------------------------ a real service

@pytest.mark.slow
def test_injected_reinforcement_teaches_cognition_nothing(router, certs, cell, tmp_path):
    """The cognition service learns and saves its links after R(t) rises and falls (Eq. 3): from the
    planner it does, from an authenticated intruder nothing is learned or saved."""
    weights = tmp_path / "links.npz"
    env = {**{k: v for k, v in __import__("os").environ.items() if not k.startswith("MF_")},
           "MF_CELL": cell, "MF_ZENOH_MODE": "client", "MF_ZENOH_CONNECT": router, "MF_BUS_CERTS": str(certs),
           "MF_COGNITION_WEIGHTS": str(weights), "MF_RERUN": "off"}
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "serve", "cognition"], env=env, cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        async def inject(user: str) -> None:
            async with client(router, certs, cell, user) as bus:
                deadline = time.monotonic() + 60
                while "cognition" not in await bus.alive(1.0):
                    assert time.monotonic() < deadline and proc.poll() is None, "cognition did not come up"
                for r in (1.0, 1.0, 0.0):
                    await bus.publish(bus.keys.planner_reinforcement, Reinforcement(t=0.0, r=r, goal="high"))
                    await asyncio.sleep(0.1)
                await asyncio.sleep(DENIED_WAIT_S)

        asyncio.run(inject("observer"))
        assert not weights.exists(), "cognition learned from an intruder's reinforcement"
        asyncio.run(inject("planner"))
        wait_for(weights.exists, 10.0, "cognition to save what the planner's R(t) taught it")
    finally:
        proc.terminate()
        proc.wait(10)


# ------------------------------------------------------------------------------ a mesh of secured routers

@pytest.mark.asyncio
async def test_secured_routers_in_a_mesh_carry_health_commands_and_reinforcement_both_ways(tmp_path):
    """Router b dials router a: each knows the other (by login, by certificate) and relays for its clients."""
    certs = tmp_path / "mesh"
    certs_cmd.make(certs, {"router-a": ("127.0.0.1",), "router-b": ("127.0.0.1",)})
    a, b = f"tls/127.0.0.1:{free_port()}", f"tls/127.0.0.1:{free_port()}"
    ra = zenoh.open(BusConfig(mode="router", listen=(a,), certs=certs, user="router-a").to_zenoh())
    rb = zenoh.open(BusConfig(mode="router", listen=(b,), connect=(a,), certs=certs, user="router-b").to_zenoh())
    cell = f"mesh{free_port()}"
    try:
        async with client(a, certs, cell, "twin") as twin, client(b, certs, cell, "trial") as trial, \
                client(b, certs, cell, "planner") as planner, client(a, certs, cell, "cognition") as cognition:
            twin.serve(twin.keys.twin_reset, Reset, lambda req: asyncio.sleep(0, Ack(note="reset")))
            deadline = time.monotonic() + 20
            while not {"twin", "cognition"} <= await trial.alive(1.0):
                assert time.monotonic() < deadline, "health did not cross the router link"
            assert (await trial.request(trial.keys.twin_reset, Reset(), Ack, timeout=5.0)).note == "reset"
            sub = cognition.subscribe(cognition.keys.planner_reinforcement, Reinforcement)
            await asyncio.sleep(0.2)
            await planner.publish(planner.keys.planner_reinforcement, Reinforcement(t=0.0, r=1.0))
            assert await _arrives(sub, 5.0)
    finally:
        rb.close()
        ra.close()
