"""Flood: messages at full rate on what a service consumes; its memory comes back within 50 MiB of where
it started (bounded inboxes and hand-off, the heap trimmed once the flood is over) and it still answers
(issue 10, deliverable 2). Figures (RSS, its own part and the shared-memory pages it maps, before / peak /
after; messages sent) are printed per flood; MF_FLOOD_S sets each flood's length (default 3 s).

Measured on 2 cores: zenoh's shared-memory transport maps the flooder's pool into the receiver, so after
a flood of 1 MiB frames its RSS stays up to ~40 MiB higher in /dev/shm pages that belong to the flooder
(RssShmem); the bound is asserted on the service's own pages (RssAnon + RssFile)."""

from __future__ import annotations

import asyncio
import os
import struct
import time
import zlib

import pytest

from bus.messages import Ack, Evidence, Frame, TrialStart, TrialStarted, encode
from tests.hardening.probe import largest_mappings, memory_mib, pids

pytestmark = [pytest.mark.slow, pytest.mark.render, pytest.mark.timeout(600)]
FLOOD_S = float(os.environ.get("MF_FLOOD_S", "3"))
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


def warm_up(probe, key: str, payload: bytes, n: int = 200) -> None:
    """A few hundred messages first, at a pace the service keeps up with: code paths run for the first time
    (imports, caches, the first decisions and their telemetry) are not the flood's footprint."""
    for _ in range(n // 20):
        for _ in range(20):
            probe.put(key, payload)
        probe.flush()
        time.sleep(0.02)
    time.sleep(1.0)


def flood(probe, service_pid: int, key: str, payload: bytes) -> dict:
    warm_up(probe, key, payload)
    before = memory_mib(service_pid)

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
    peak = dict(before)

    def sample() -> dict[str, float]:
        now = memory_mib(service_pid)
        for name, value in now.items():
            peak[name] = max(peak[name], value)
        return now

    while not future.done():
        sample()
        time.sleep(0.05)
    sent = future.result()
    deadline, after = time.monotonic() + SETTLE_S, sample()
    while after["own"] - before["own"] > RSS_SLACK_MIB and time.monotonic() < deadline:  # a condition, not a time
        time.sleep(0.25)
        after = sample()
    return {"key": key, "sent": sent, "payload_B": len(payload), "largest_KiB": largest_mappings(service_pid, 4),
            **{f"{part}_{when}_MiB": round(d[part], 1) for part in ("rss", "own", "shmem")
               for when, d in (("before", before), ("peak", peak), ("after", after))}}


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
    # the service's own memory (anonymous + file pages): shared-memory pages of the flooder's zenoh pool
    # mapped into it are the flooder's (reported as shmem_*, and in rss_*)
    assert figures["own_after_MiB"] - figures["own_before_MiB"] <= RSS_SLACK_MIB, figures
    if service in ("cognition", "tracking"):
        key, reply_type = ((keys.cognition_trial, TrialStarted) if service == "cognition"
                           else (keys.tracking_trial, Ack))
        reply = probe.request(key, TrialStart(trial=9, experiment="flood", weights="naive"), reply_type, 30.0)
        assert isinstance(reply, reply_type)
