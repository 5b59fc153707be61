"""`mirrorfield topic`: readable rendering, and echo against a live router."""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bus.config import BusConfig
from bus.messages import Frame, encode
from bus.session import open_bus
from services.commands.topic import full_key, render, render_payload, show_message, tool_config

REPO = Path(__file__).resolve().parents[2]


def test_render_summarises_arrays_and_bytes():
    text = render({"v": 1, "t": 0.5, "img": np.zeros((480, 640, 3), np.uint8), "data": b"x" * 300,
                   "K": np.eye(2), "x": math.nan})
    assert text == ("{v: 1, t: 0.5, img: array(dtype=uint8, shape=(480, 640, 3)), data: <300 bytes>, "
                    "K: array([[1., 0.], [0., 1.]], float64), x: nan}")


def test_render_payload_of_a_frame_and_of_garbage():
    frame = Frame(t=1.0, camera="left", index=3, encoding="jpeg", data=b"\xff" * 10, width=4, height=2)
    assert render_payload(encode(frame)) == ("{v: 1, t: 1, camera: 'left', index: 3, encoding: 'jpeg', "
                                             "data: <10 bytes>, width: 4, height: 2}")
    assert render_payload(b"\xc1").startswith("<1 bytes, not a bus message")


def test_echo_decodes_by_the_key_type_and_says_why_a_payload_is_not_one():
    frame = encode(Frame(t=1.0, camera="left", index=3, encoding="jpeg", data=b"\xff" * 10, width=4, height=2))
    key = "mf/c1/camera/frame/left"
    assert show_message(key, "camera", frame, False).startswith(f"{key} [camera] Frame {{t: 1, camera: 'left'")
    wrong = show_message("mf/c1/twin/clock", "twin", frame, False)  # a Frame where a Clock belongs
    assert wrong.startswith("mf/c1/twin/clock [twin] <not a valid Clock: Clock: unknown field(s)")
    unknown = show_message("mf/c1/nobody/knows", "x", frame, False)  # no type registered: shown undecoded
    assert unknown == "mf/c1/nobody/knows [x] " + render_payload(frame)
    as_json = json.loads(show_message(key, "camera", frame, True))
    assert as_json["type"] == "Frame" and as_json["message"]["data"] == "/////////////w=="
    assert json.loads(show_message("mf/c1/twin/clock", "twin", b"\xc1", True))["error"]["kind"] == "BadMessage"


def test_keys_may_be_relative_to_the_cell():
    assert full_key("twin/clock", "cell3") == "mf/cell3/twin/clock"
    assert full_key("mf/cell0/twin/clock", "cell3") == "mf/cell0/twin/clock"


def test_tools_default_to_the_local_router():
    config = tool_config(BusConfig())
    assert config.mode == "client" and config.connect == ("tcp/127.0.0.1:7447",)
    assert tool_config(BusConfig(connect=("tcp/10.0.0.1:7447",))).connect == ("tcp/10.0.0.1:7447",)


@pytest.mark.asyncio
@pytest.mark.slow
async def test_echo_prints_messages_from_the_bus(router_endpoint):
    cell = f"topic{os.getpid()}"
    env = {**os.environ, "MF_CELL": cell, "MF_ZENOH_MODE": "client", "MF_ZENOH_CONNECT": router_endpoint}
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "services.cli", "topic", "echo", "camera/frame/*", "--count", "2",
        "--duration", "20", cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    config = BusConfig(cell=cell, mode="client", connect=(router_endpoint,))
    async with open_bus(config, service="camera") as bus:
        try:
            for index in range(200):  # until the echo process has seen two
                await bus.publish(bus.keys.camera_frame("left"), Frame(
                    t=0.0, camera="left", index=index, encoding="png", data=b"p" * 50, width=8, height=8))
                await asyncio.sleep(0.05)
                if proc.returncode is not None:
                    break
            out, err = await asyncio.wait_for(proc.communicate(), 20)
        finally:
            if proc.returncode is None:
                proc.kill()
    assert proc.returncode == 0, err.decode()
    lines = out.decode().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith(f"mf/{cell}/camera/frame/left [camera] Frame {{t: 0, camera: 'left', index: ")
    assert "data: <50 bytes>" in lines[0]


@pytest.mark.asyncio
@pytest.mark.slow
async def test_echo_keeps_listening_through_quiet_seconds(router_endpoint):
    """A quiet spell longer than echo's 1 s poll between two messages must not end the echo."""
    cell = f"quiet{os.getpid()}"
    env = {**os.environ, "MF_CELL": cell, "MF_ZENOH_MODE": "client", "MF_ZENOH_CONNECT": router_endpoint}
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "services.cli", "topic", "echo", "camera/frame/*", "--count", "2",
        "--duration", "60", cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    config = BusConfig(cell=cell, mode="client", connect=(router_endpoint,))
    frame = Frame(t=0.0, camera="left", index=0, encoding="png", data=b"p", width=8, height=8)
    async with open_bus(config, service="camera") as bus:
        try:
            first = asyncio.ensure_future(proc.stdout.readline())
            for _ in range(300):  # until the echo printed its first message
                await bus.publish(bus.keys.camera_frame("left"), frame)
                done, _ = await asyncio.wait({first}, timeout=0.1)
                if done:
                    break
            assert first.done() and first.result().startswith(f"mf/{cell}/camera/frame/left".encode())
            await asyncio.sleep(2.5)  # the scenario: two of echo's 1 s polls time out
            for _ in range(100):
                await bus.publish(bus.keys.camera_frame("left"), frame)
                try:
                    await asyncio.wait_for(proc.wait(), 0.2)
                    break
                except asyncio.TimeoutError:
                    continue
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
    out, err = await proc.stdout.read(), await proc.stderr.read()
    assert proc.returncode == 0, err.decode()
    assert out.decode().startswith(f"mf/{cell}/camera/frame/left [camera]")
