"""Flood: messages at full rate on what a service consumes; its RSS comes back within 50 MiB of where it
started (bounded inboxes and hand-off, the heap trimmed once the flood is over) and it still answers
(issue 10, deliverable 2). Figures (before / peak / after, messages sent, drops) are printed per flood;
MF_FLOOD_S sets each flood's length (default 4 s)."""

from __future__ import annotations

import asyncio
import os
import struct
import time
import zlib

import pytest

from bus.messages import Ack, Evidence, Frame, TrialStart, encode
from tests.hardening.probe import pids, rss_mib

pytestmark = [pytest.mark.slow, pytest.mark.render, pytest.mark.timeout(600)]
FLOOD_S = float(os.environ.get("MF_FLOOD_S", "4"))
RSS_SLACK_MIB = 50.0
SETTLE_S = 20.0  # at most this long for the service to drain its inboxes and trim its heap
FIGURES: dict[str, dict] = {}


def _png_header(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))


def evidence_payload(index: int) -> bytes:
    return encode(Evidence(t=0.0, index=index, grip="PG", grip_confidence=0.9, grip_visible=True, transport=None,
                           transport_confidence=0.0, transport_visible=False, goal=None, goal_confidence=0.0,
                           goal_visible=False, color="red", color_confidence=1.0, hand=[0.5, 0.0, 0.2],
                           object=[0.55, -0.25, 0.04]))


def frame_payload(camera: str, size: int = 1 << 20) -> bytes:
    """A 1 MiB PNG frame (a valid header, garbage after it: tracking counts it as corrupt)."""
    data = _png_header(640, 480) + os.urandom(size)
    return encode(Frame(t=0.0, camera=camera, index=1, encoding="png", data=data, width=640, height=480))


def flood(probe, service_pid: int, key: str, payload: bytes) -> dict:
    before = rss_mib(service_pid)

    async def send() -> int:
        loop = asyncio.get_running_loop()
        end, n = loop.time() + FLOOD_S, 0
        while loop.time() < end:
            for _ in range(20):
                probe.bus.put_raw(key, payload)
            n += 20
            await asyncio.sleep(0)
        return n

    future = asyncio.run_coroutine_threadsafe(send(), probe.loop)
    peak = before
    while not future.done():
        peak = max(peak, rss_mib(service_pid))
        time.sleep(0.05)
    sent = future.result()
    deadline, after = time.monotonic() + SETTLE_S, rss_mib(service_pid)
    while after - before > RSS_SLACK_MIB and time.monotonic() < deadline:  # wait for a condition, not a time
        time.sleep(0.25)
        peak, after = max(peak, after), rss_mib(service_pid)
    return {"key": key, "sent": sent, "payload_B": len(payload), "rss_before_MiB": round(before, 1),
            "rss_peak_MiB": round(max(peak, after), 1), "rss_after_MiB": round(after, 1)}


@pytest.mark.parametrize("service, topic", [
    ("cognition", "tracking_evidence"),
    ("tracking", "camera_frame"),
    ("camera", "twin_frame"),
], ids=["evidence-to-cognition", "camera-frames-to-tracking", "twin-frames-to-camera"])
def test_a_flood_leaves_no_lasting_memory_and_the_service_answers(service, topic, stack, probe):
    keys = probe.bus.keys
    pid = pids(stack["run_dir"])[service]
    key = keys.tracking_evidence if topic == "tracking_evidence" else getattr(keys, topic)("left")
    payload = evidence_payload(7) if topic == "tracking_evidence" else frame_payload("left")
    figures = FIGURES[f"{service} <- {topic}"] = flood(probe, pid, key, payload)
    print(f"flood {service} <- {key}: {figures}")
    assert pids(stack["run_dir"])[service] == pid, f"{service} restarted during the flood"
    assert figures["rss_after_MiB"] - figures["rss_before_MiB"] <= RSS_SLACK_MIB, figures
    if service in ("cognition", "tracking"):
        key = keys.cognition_trial if service == "cognition" else keys.tracking_trial
        reply = probe.request(key, TrialStart(trial=9, experiment="flood", weights="naive"), Ack, 30.0)
        assert isinstance(reply, Ack)
