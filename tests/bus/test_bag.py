"""bus.bag: MCAP files of bus messages (key, type, JSON Schema, sim time), read back in sim-time order."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from bus.bag import BagError, BagWriter, read, sim_time_of
from bus.messages import Clock, Decision, Frame, encode


def _decision(t: float) -> Decision:
    return Decision(t=t, goal=None, grip=None, transport=None, chain=None, t_goal=None, t_grip=None,
                    t_transport=None, t_chain=None, complete=False)


def test_records_come_back_in_sim_time_order_ties_in_arrival_order(tmp_path):
    path = tmp_path / "a.mcap"
    with BagWriter(path, {"cell": "c"}) as bag:
        bag.write("mf/c/cognition/decision", encode(_decision(0.2)), log_time_ns=3)
        bag.write("mf/c/twin/clock", encode(Clock(t=0.1, step=50, dt=0.002)), log_time_ns=4)
        bag.write("mf/c/twin/clock", encode(Clock(t=0.2, step=100, dt=0.002)), log_time_ns=5)
        bag.write("mf/c/nobody/knows", b"\xc1", log_time_ns=1)  # not a bus message: no type, sim time 0
    meta, records = read(path)
    assert meta["cell"] == "c" and meta["format"] == "mirrorfield-bag 1"
    assert [(r.key.split("/", 2)[2], r.sim_time) for r in records] == [
        ("nobody/knows", 0.0), ("twin/clock", 0.1), ("cognition/decision", 0.2), ("twin/clock", 0.2)]
    assert [r.type for r in records] == ["", "Clock", "Decision", "Clock"]


def test_the_file_carries_a_json_schema_per_type_for_any_mcap_reader(tmp_path):
    path = tmp_path / "b.mcap"
    frame = Frame(t=1.5, camera="left", index=0, encoding="png", data=b"x", width=1, height=1)
    with BagWriter(path) as bag:
        bag.write("mf/c/camera/frame/left", encode(frame))
        bag.write("mf/c/camera/frame/right", encode(frame))
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        (schema,) = summary.schemas.values()
        assert schema.name == "Frame" and schema.encoding == "jsonschema"
        assert json.loads(schema.data)["properties"]["width"]["description"] == "unit: px"
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {"mf/c/camera/frame/left", "mf/c/camera/frame/right"}
        assert all(c.message_encoding == "msgpack" and c.metadata == {"type": "Frame", "version": "1"}
                   for c in channels.values())
        messages = [m for _, _, m in reader.iter_messages()]
    assert [m.publish_time for m in messages] == [1_500_000_000] * 2
    assert [m.data for m in messages] == [encode(frame)] * 2


def test_keys_filter_what_is_read(tmp_path):
    path = tmp_path / "c.mcap"
    with BagWriter(path) as bag:
        for t in (0.0, 0.1):
            bag.write("mf/c/twin/clock", encode(Clock(t=t, step=0, dt=0.002)))
            bag.write("mf/c/cognition/decision", encode(_decision(t)))
    _, records = read(path, keys=lambda key: key.endswith("decision"))
    assert [r.type for r in records] == ["Decision", "Decision"]


def test_sim_time_of_payloads_with_and_without_t():
    assert sim_time_of(encode(Clock(t=2.5, step=0, dt=0.002))) == 2.5
    assert sim_time_of(b"\xc1") is None
    from bus.codec import pack
    assert sim_time_of(pack({"t": True})) is None and sim_time_of(pack([1])) is None
    assert sim_time_of(pack({"t": np.float64(1.0).item()})) == 1.0


def test_a_missing_or_truncated_file_is_a_bag_error(tmp_path):
    with pytest.raises(BagError, match="no such file"):
        read(tmp_path / "none.mcap")
    path = tmp_path / "cut.mcap"
    with BagWriter(path) as bag:
        for i in range(50):
            bag.write("mf/c/twin/clock", encode(Clock(t=i * 0.1, step=i, dt=0.002)))
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(BagError, match="not a readable MCAP recording"):
        read(path)
    (tmp_path / "text.mcap").write_text("hello")
    with pytest.raises(BagError, match="text.mcap"):
        read(tmp_path / "text.mcap")


def test_write_after_close_is_refused(tmp_path):
    bag = BagWriter(tmp_path / "d.mcap")
    bag.close()
    bag.close()  # idempotent
    with pytest.raises(BagError, match="after close"):
        bag.write("mf/c/twin/clock", encode(Clock(t=0.0, step=0, dt=0.002)))
