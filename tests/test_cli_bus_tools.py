"""`mirrorfield msg`, and the bus tools' refusals that need no stack (the rest runs in tests/e2e/test_replay.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bus.messages import REGISTRY
from services import cli

REPO = Path(__file__).resolve().parents[1]


def mf(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=60)


def test_the_new_verbs_are_registered():
    assert {"logs", "ps", "stop", "start", "restart", "msg", "call", "record", "replay"} <= set(cli.COMMANDS)


def test_msg_list_shows_every_type_with_its_version_and_keys():
    out = mf("msg", "list")
    assert out.returncode == 0, out.stderr
    for name, cls in REGISTRY.items():
        if cls.__module__ != "bus.messages":  # test-only types of other test modules are not in a fresh process
            continue
        assert f"\n{name} " in "\n" + out.stdout, name
    assert "mf/cell0/camera/frame/* (stream)" in out.stdout and "mf/cell0/twin/stage (request)" in out.stdout


def test_msg_show_gives_fields_units_version_and_keys():
    out = mf("msg", "show", "frame")  # names are case-insensitive
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("Frame (version 1)")
    assert "width" in out.stdout and "px" in out.stdout and "'png' | 'jpeg'" in out.stdout
    assert "mf/cell0/camera/frame/* (stream)" in out.stdout
    schema = json.loads(mf("msg", "show", "Decision", "--json").stdout)
    assert schema["title"] == "Decision" and "goal" in schema["required"]


def test_msg_show_of_an_unknown_type_names_it():
    out = mf("msg", "show", "Nope")
    assert out.returncode == 1 and "'Nope'" in out.stderr and "Frame" in out.stderr


@pytest.mark.parametrize("args, says", [
    (["replay", "no-such-file.mcap"], "no such file"),
    (["replay", "tests/e2e/data/demo_pg_at_high.mcap", "--speed", "-1"], "--speed"),
], ids=["missing-file", "negative-speed"])
def test_replay_refuses_bad_input(args, says):
    out = mf(*args)
    assert out.returncode == 1 and says in out.stderr, out.stderr


def test_record_subscribes_once_to_overlapping_expressions():
    from services.commands.record import distinct

    assert distinct(["mf/c/camera/**", "mf/c/camera/frame/*", "mf/c/twin/state", "mf/c/twin/state"]) == [
        "mf/c/camera/**", "mf/c/twin/state"]
    assert distinct(["mf/c/twin/*", "mf/c/camera/*"]) == ["mf/c/twin/*", "mf/c/camera/*"]
