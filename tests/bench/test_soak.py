"""services/bench/soak.py's end-of-soak checks: each passes on what is intact and fails on what is lost."""

import json

import numpy as np

from cognition.model import Model
from services.bench import soak


def test_links_equal_what_train_saved_and_a_changed_array_is_caught(tmp_path):
    model = Model()
    model.save(tmp_path / "links.npz")
    model.save(tmp_path / "trained.npz")
    ok = soak.check_links(tmp_path / "links.npz", tmp_path / "trained.npz")
    assert ok["load"] and ok["equal"] and ok["arrays"] >= 1
    with np.load(tmp_path / "links.npz") as z:
        arrays = {k: z[k].copy() for k in z.files}
    arrays.update(goal_labels=np.array(["A"]), goal_counts=np.array([1.0]))  # a goal memorized since train
    np.savez(tmp_path / "links.npz", **arrays)
    assert soak.check_links(tmp_path / "links.npz", tmp_path / "trained.npz")["equal"] is False
    (tmp_path / "links.npz").write_bytes(b"")
    broken = soak.check_links(tmp_path / "links.npz", tmp_path / "trained.npz")
    assert broken["load"] is False and broken["error"]


def test_log_lines_are_counted_against_what_the_launcher_wrote(tmp_path):
    (tmp_path / "twin.log").write_text("a\nb\n")
    (tmp_path / "twin.log.1").write_text("c\n")
    (tmp_path / "lines.json").write_text(json.dumps({"lines": {"twin": 3}, "rotations": 1}))
    assert soak.check_log_lines(tmp_path)["ok"]
    (tmp_path / "twin.log.1").unlink()  # a rotation that lost its file
    assert soak.check_log_lines(tmp_path) == {"ok": False, "written": {"twin": 3}, "in_files": {"twin": 2}}
    (tmp_path / "lines.json").unlink()
    assert soak.check_log_lines(tmp_path)["ok"] is False


def test_recording_rows_are_counted_against_the_published_messages(tmp_path):
    import rerun as rr

    rec = rr.RecordingStream("mirrorfield", recording_id="soak-test")
    rec.save(tmp_path / "run.rrd")
    for i in range(7):
        rec.set_time("sim", duration=i * 0.1)
        rec.log("cognition/decision", rr.TextLog(f"decision {i}"))
        if i < 4:
            rec.log("cognition/fields/PF", rr.BarChart(np.arange(5, dtype=np.float32)))
    rec.flush()
    del rec
    ok = soak.check_recording(tmp_path / "run.rrd", {"decisions": 7, "snapshots": {"PF": 4}})
    assert ok["ok"] and ok["recorded"] == {"/cognition/decision": 7, "/cognition/fields/PF": 4}
    lost = soak.check_recording(tmp_path / "run.rrd", {"decisions": 8, "snapshots": {"PF": 4}})
    assert not lost["ok"]
    (tmp_path / "run.rrd").write_bytes(b"not an rrd")
    assert "error" in soak.check_recording(tmp_path / "run.rrd", {"decisions": 0, "snapshots": {}})


def test_the_curve_is_written_and_plotted(tmp_path):
    samples = [{"wall": 10.0 * i, "trials": i, "rrd_bytes": 1000 * i, "segments": 1, "rotated": 0,
                "rss": {"twin": 300.0 + i, "rerun": 200.0}} for i in range(5)]
    summary = {"hub_bound_mib": 343.1, "hub_memory_limit": "64MB", "hub_saver_limit": "128MB", "trials": 4,
               "failed": 0, "minutes": 0.7}
    soak.write_curve(tmp_path, samples, summary, [])
    header = (tmp_path / "soak.csv").read_text().splitlines()[0]
    assert header == "wall_s,trials,rrd_bytes,segments,rotated,rerun_mib,twin_mib"
    assert (tmp_path / "soak.png").stat().st_size > 10_000
    assert soak.summarise(samples, 20.0)["twin"] == {"min": 302.0, "max": 304.0, "last": 304.0, "drift": 0.007}


def test_a_service_s_rss_includes_descendants_in_groups_of_their_own():
    """The hub's proxy and saver run in sessions of their own: the soak must still count them."""
    import os
    import subprocess
    import sys
    import time

    import psutil

    from deploy.launcher.state import start_time

    code = ("import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'],"
            " start_new_session=True); time.sleep(60)")
    leader = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    try:
        deadline = time.monotonic() + 20
        while not psutil.Process(leader.pid).children() and time.monotonic() < deadline:
            time.sleep(0.05)
        child = psutil.Process(leader.pid).children()[0]
        assert os.getpgid(child.pid) != leader.pid  # not in the leader's group: only the tree finds it
        state = {"services": {"hub": {"pgid": leader.pid, "create_time": start_time(leader.pid)}}}
        counted = soak.service_rss(state)["hub"]
        leader_only = psutil.Process(leader.pid).memory_info().rss / 2**20
        assert counted > leader_only + 0.5 * child.memory_info().rss / 2**20  # the child is in the sum
    finally:
        for proc in psutil.Process(leader.pid).children():
            proc.kill()
        leader.kill()
        leader.wait()
