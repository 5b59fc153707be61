"""services/telemetry/hub.py: the Rerun hub's memory bound (a saver rolled into segments past its RSS
limit), nothing lost across the segments, a clean stop, and no child left when the supervisor dies."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from services.telemetry import hub

ROOT = Path(__file__).resolve().parents[2]


def test_sizes_parse_in_rerun_units_and_a_bad_one_is_named():
    assert hub.parse_bytes("64MB") == 64_000_000 and hub.parse_bytes("1GiB") == 2**30
    assert hub.parse_bytes("512kb") == 512_000 and hub.parse_bytes("100") == 100
    for bad in ("lots", "12 parsecs", "", "-5MB"):
        with pytest.raises(ValueError, match="not a memory size"):
            hub.parse_bytes(bad)
    assert hub.hub_bound_bytes("64MB", "256MB") == 320_000_000 + hub.HUB_OVERHEAD_MIB * 2**20
    assert hub.saver_bytes("64MB", "auto") == hub.min_saver_bytes("64MB") == 128_000_000 + 112 * 2**20
    with pytest.raises(ValueError, match="below .* MiB"):  # it would roll as soon as it had the proxy's buffer
        hub.saver_bytes("512MB", "128MB")


def test_a_bad_limit_stops_the_hub_before_anything_starts(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        hub.main(["--save", str(tmp_path / "run.rrd"), "--saver-rss-limit", "lots"])
    assert exit_.value.code == 2 and "lots" in capsys.readouterr().err
    assert not (tmp_path / "run.rrd").exists()


def test_segments_are_listed_in_the_order_written(tmp_path):
    save = tmp_path / "run.rrd"
    assert hub.segments(save) == []
    for i in range(3):
        hub.segment_path(save, i).write_bytes(b"x")
    assert [p.name for p in hub.segments(save)] == ["run.rrd", "run.1.rrd", "run.2.rrd"]
    hub.segment_path(save, 4).write_bytes(b"x")  # a gap ends the recording's segments
    assert len(hub.segments(save)) == 3


def _start(tmp_path, saver_limit: str) -> tuple[subprocess.Popen, int]:
    port = hub.free_port()
    proc = subprocess.Popen([sys.executable, "-m", "services.telemetry.hub", "--port", str(port),
                             "--server-memory-limit", "16MB", "--saver-rss-limit", saver_limit,
                             "--save", str(tmp_path / "run.rrd")], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return proc, port


def _wait(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if value := condition():
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def _children(proc: subprocess.Popen) -> list[psutil.Process]:
    """The proxy and the saver(s): the rerun processes whose parent is the supervisor."""
    with_pid = psutil.Process(proc.pid)
    return [p for p in with_pid.children() if "rerun" in p.name()]


def test_the_saver_rolls_past_its_limit_and_the_segments_hold_every_row_once(tmp_path):
    """A real proxy and savers, run in-process; the roll threshold is lowered below the floor (2 MiB above a
    saver's start-up RSS) so that rolls come within seconds of data instead of the stack's tens of minutes."""
    import threading

    import rerun as rr

    port = hub.free_port()
    h = hub.Hub(hub.rerun_binary(), "127.0.0.1", port, "4MB", tmp_path / "run.rrd", "auto")
    h.saver_limit = 2**40  # until the first saver is up: then 2 MiB above its start-up RSS
    runner = threading.Thread(target=h.run, daemon=True)
    runner.start()
    try:
        _wait(lambda: h.saver is not None and (tmp_path / "run.rrd").exists(), 30, "proxy and saver")
        time.sleep(0.5)
        h.saver_limit = hub.rss_bytes(h.saver.pid) + 2 * 2**20
        rec = rr.RecordingStream("mirrorfield", recording_id="hub-test")
        rec.connect_grpc(f"rerun+http://127.0.0.1:{port}/proxy")
        sent = 0
        deadline = time.monotonic() + 60
        while h.rolls < 2 and time.monotonic() < deadline:
            for _ in range(400):  # a burst, then a pause: services flush batches every 2 s (sink.BATCH_TICK)
                rec.set_time("sim", duration=sent * 0.01)
                rec.log("events", rr.TextLog(f"row {sent}"))
                for j in range(8):
                    rec.log(f"joints/j{j}", rr.Scalars(float(sent + j)))
                sent += 1
            rec.flush()
            time.sleep(hub.QUIET_S + 0.2)
        assert h.rolls >= 2, f"the saver never rolled (at {hub.rss_bytes(h.saver.pid) / 2**20:.0f} MiB)"
        rec.flush()
        del rec
        children = [psutil.Process(p.pid) for p in (h.proxy, h.saver)]
        assert len([c for c in psutil.Process().children() if "--save" in c.cmdline()]) == 1  # one at a time
    finally:
        h.request_stop()
        runner.join(30)
    assert not runner.is_alive()
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
    assert len(hub.segments(tmp_path / "run.rrd")) == h.rolls + 1
    rows = sum(c.num_rows for c in hub.read_chunks(tmp_path / "run.rrd") if str(c.entity_path) == "/events")
    assert rows == sent  # overlapping segments (the proxy's buffer replayed) counted once, nothing missing


def test_the_hub_stops_cleanly_on_sigterm(tmp_path):
    proc, _port = _start(tmp_path, "auto")
    try:
        children = _wait(lambda: (c := _children(proc)) and len(c) == 2 and c, 30, "proxy and saver")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]


def test_no_child_outlives_a_killed_supervisor(tmp_path):
    proc, _port = _start(tmp_path, "auto")
    try:
        children = _wait(lambda: (c := _children(proc)) and len(c) == 2 and c, 30, "proxy and saver")
        proc.kill()  # SIGKILL: no shutdown of its own; PR_SET_PDEATHSIG ends the children
        proc.wait(10)
        _wait(lambda: not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE],
              10, "the children to end")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def _log_rows(rec, start: int, n: int) -> int:
    import rerun as rr

    for i in range(start, start + n):
        rec.set_time("sim", duration=i * 0.01)
        rec.log("events", rr.TextLog(f"row {i}"))
    rec.flush()
    return start + n


def test_a_saver_that_dies_is_replaced_on_the_next_segment_and_nothing_is_lost(tmp_path):
    import rerun as rr

    proc, port = _start(tmp_path, "auto")
    try:
        _wait(lambda: len(_children(proc)) == 2, 30, "proxy and saver")
        rec = rr.RecordingStream("mirrorfield", recording_id="hub-test")
        rec.connect_grpc(f"rerun+http://127.0.0.1:{port}/proxy")
        sent = _log_rows(rec, 0, 500)
        saved = tmp_path / "run.rrd"  # the saver creates it when the first rows reach it: none before then
        _wait(lambda: saved.exists() and saved.stat().st_size > 10_000, 20, "the first rows saved")
        saver = next(c for c in _children(proc) if "--save" in c.cmdline())
        saver.kill()
        _wait(lambda: (tmp_path / "run.1.rrd").exists(), 20, "a new saver on run.1.rrd")
        sent = _log_rows(rec, sent, 500)
        time.sleep(hub.QUIET_S)
        del rec
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert b"the saver exited" in proc.stderr.read()
    rows = sum(c.num_rows for c in hub.read_chunks(tmp_path / "run.rrd") if str(c.entity_path) == "/events")
    assert rows == sent  # what the dead saver had not written, the proxy's buffer replayed to the new one


def test_a_proxy_that_dies_ends_the_hub_with_an_error_and_its_saver(tmp_path):
    proc, _port = _start(tmp_path, "auto")
    try:
        children = _wait(lambda: (c := _children(proc)) and len(c) == 2 and c, 30, "proxy and saver")
        next(c for c in children if "--serve-grpc" in c.cmdline()).kill()
        assert proc.wait(30) == 1  # the launcher's restart policy (on-failure) brings the hub back
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert b"the rerun proxy exited" in proc.stderr.read()
    _wait(lambda: not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE], 10,
          "the saver to end")
