"""What a recording holds: the layout from every process, the URDF's frames joined to the world frame,
and high-rate series in few chunks with every row (services/telemetry/)."""

import time
from collections import Counter

import numpy as np
import pytest
import rerun.chunk

from services.telemetry import recording, sink
from services.telemetry.sink import Telemetry, TelemetryConfig
from tests.telemetry import scene_recording


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The scene recording, every series held until close (no wall-time flush: the chunk count is exact)."""
    with pytest.MonkeyPatch.context() as mp:
        for name in ("SPAN", "IDLE", "MAX_WAIT", "BATCH_TICK"):
            mp.setattr(sink, name, 3600.0)
        return scene_recording.write(tmp_path_factory.mktemp("rec") / "scene.rrd")


def chunks(path):
    return list(rerun.chunk.RrdReader(path).stream())


def column(chunk, name):
    return chunk.to_record_batch().column(name).to_pylist()


def test_every_process_that_opens_the_recording_sends_the_layout(tmp_path):
    path = tmp_path / "twin.rrd"
    with Telemetry(TelemetryConfig(mode="file", save_path=str(path), run_id="r"), "twin") as tele:
        tele.scalar("planner/R", 1.0, t=0.0)
    reader = rerun.chunk.RrdReader(path)
    (store,) = reader.blueprints()
    assert store.application_id == sink.APP_ID
    names = set()
    for c in reader.stream(store=store):
        batch = c.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            names.update(n for row in batch.column("ViewBlueprint:display_name").to_pylist() for n in row or ())
    assert {"robot and workspace", "protocol", "planner", "tracking", "R(t)", "decisions"} <= names


def test_the_urdf_root_is_placed_in_the_world_frame_the_3d_view_targets(scene):
    placed = [(column(c, "Transform3D:parent_frame"), column(c, "Transform3D:child_frame")) for c in chunks(scene)
              if c.entity_path == "/world/robot/base"]
    assert placed == [([[recording.WORLD_FRAME]], [["base_link"]])]  # one row of one instance each
    assert recording._urdf_tree().root_link().name == "base_link"


def test_high_rate_series_arrive_in_few_chunks_with_every_row(scene):
    n_chunks, rows = Counter(), Counter()
    for c in chunks(scene):
        n_chunks[c.entity_path] += 1
        rows[c.entity_path] += c.num_rows
    joints = [p for p in rows if p.startswith("/world/robot/joints/")]
    assert len(joints) == 6 + 16  # the arm's and the hand's revolute joints
    for path in joints + ["/world/object", "/world/vision/hand", "/cognition/peak/PFC", "/tracking/confidence/grip",
                          "/cognition/fields/PF", "/camera/left/image"]:
        assert rows[path] == scene_recording.STATES, path
        assert n_chunks[path] == 1, (path, n_chunks[path])  # one per flush, not one per row


def test_a_batched_joint_row_holds_the_transform_one_row_would(scene):
    joint = recording._urdf_joints()["A3"]
    (c,) = [c for c in chunks(scene) if c.entity_path == "/world/robot/joints/A3"]
    q = 0.5 * np.linspace(0.0, 1.0, scene_recording.STATES)  # scene_recording's ramp for A3
    one = joint.compute_transform(float(q[-1]), clamp=False)
    got = c.to_record_batch()
    assert np.allclose(got.column("Transform3D:translation").to_pylist()[-1][0], one.translation.as_arrow_array().to_pylist()[0])
    assert np.allclose(got.column("Transform3D:quaternion").to_pylist()[-1][0], one.quaternion.as_arrow_array().to_pylist()[0])
    assert column(c, "Transform3D:child_frame")[0] == [joint.child_link]


def test_a_series_is_cut_every_span_of_sim_time_whatever_the_wall_time(tmp_path, monkeypatch):
    for name in ("IDLE", "MAX_WAIT"):
        monkeypatch.setattr(sink, name, 3600.0)
    path = tmp_path / "span.rrd"
    with Telemetry(TelemetryConfig(mode="file", save_path=str(path), run_id="r"), "svc") as tele:
        for i in range(40):
            tele.scalar("svc/x", float(i), t=0.1 * i)  # 3.9 s of sim time: 0.0-2.0 s, then the rest
    got = [c.num_rows for c in chunks(path) if c.entity_path == "/svc/x"]
    assert got == [21, 19]


def test_an_idle_series_is_sent_within_idle(tmp_path, monkeypatch):
    monkeypatch.setattr(sink, "IDLE", 0.05)
    with Telemetry(TelemetryConfig(mode="file", save_path=str(tmp_path / "x.rrd"), run_id="r"), "svc") as tele:
        tele.scalar("svc/x", 1.0, t=0.0)
        deadline = time.monotonic() + 10.0
        while tele._series["svc/x"].values and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not tele._series["svc/x"].values, "the flusher thread did not send the waiting row"


def test_a_series_that_cannot_be_sent_turns_telemetry_off_and_the_service_goes_on(tmp_path):
    tele = Telemetry(TelemetryConfig(mode="file", save_path=str(tmp_path / "x.rrd"), run_id="r"), "svc")

    def broken(values):
        raise ValueError("no columns today")

    tele.series("svc/bad", 1.0, broken, t=0.0)
    tele.flush_series()
    assert not tele.enabled
    tele.scalar("svc/x", 1.0, t=0.0)  # a no-op now, never an exception
    tele.close()


def test_vision_overlay_rows_keep_their_boxes_and_tracks_empty_rows_included(tmp_path):
    from types import SimpleNamespace as NS

    def obs(n):
        blobs = {"palm": [NS(bbox=(10.0 * i, 20.0, 8.0, 6.0)) for i in range(n)]}
        tracks = {"palm": [NS(position=(5.0, 6.0) if n else None), NS(position=None)]}
        return NS(blobs_left=blobs, blobs_right={}, tracks=tracks)

    path = tmp_path / "overlay.rrd"
    rgb = np.zeros((48, 64, 3), np.uint8)
    with Telemetry(TelemetryConfig(mode="file", save_path=str(path), run_id="r"), "tracking") as tele:
        for i, n in enumerate((2, 0, 1)):
            recording.log_camera_image(tele, "left", 0.1 * i, rgb, obs(n), side=0, scale=0.5)
    by_path = {c.entity_path: c for c in chunks(path)}
    boxes = by_path["/camera/left/image/blobs"].to_record_batch()
    assert [len(r) for r in boxes.column("Boxes2D:half_sizes").to_pylist()] == [2, 0, 1]
    assert boxes.column("Boxes2D:centers").to_pylist()[0][1] == pytest.approx([(10 + 4) * 0.5, (20 + 3) * 0.5])
    assert boxes.column("Boxes2D:labels").to_pylist()[2] == ["palm"]
    tracks = by_path["/camera/left/image/tracks"].to_record_batch()
    assert [len(r) for r in tracks.column("Points2D:positions").to_pylist()] == [1, 0, 1]
    assert by_path["/camera/left/image"].num_rows == 3
