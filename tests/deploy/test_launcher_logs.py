"""Service logs rotate at a size, keep a bounded number of older files, and lose no line in between."""

import pytest

from deploy.launcher.errors import LaunchError
from deploy.launcher.logs import LogSink, Rotation, parse_line


def test_a_log_rotates_at_its_size_and_keeps_only_the_backups(tmp_path):
    sink = LogSink(tmp_path, ["twin"], console=None, rotation=Rotation(max_bytes=1000, backups=2))
    lines = [f"line {i:04d} ".encode() + b"x" * 80 for i in range(100)]  # ~11 kB stamped: several rotations
    for line in lines:
        sink._emit("twin", [line])
    sink.close()
    names = sorted(p.name for p in tmp_path.glob("twin.log*"))
    assert names == ["twin.log", "twin.log.1", "twin.log.2"] and sink.rotations >= 8
    assert all(p.stat().st_size <= 1000 + 150 for p in tmp_path.glob("twin.log*"))  # bounded: (backups + 1) files
    kept = [parse_line(line)[1] for n in ("twin.log.2", "twin.log.1", "twin.log")
            for line in (tmp_path / n).read_bytes().splitlines()]
    assert kept == lines[-len(kept):] and len(kept) >= 15  # the newest lines, in order, none lost between files


def test_rotation_off_keeps_one_growing_file(tmp_path):
    sink = LogSink(tmp_path, ["twin"], console=None, rotation=Rotation(max_bytes=0))
    for _ in range(50):
        sink._emit("twin", [b"y" * 100])
    sink.close()
    assert [p.name for p in tmp_path.glob("*.log*")] == ["twin.log"]


@pytest.mark.parametrize("env", [{"MF_LOG_MAX_BYTES": "big"}, {"MF_LOG_BACKUPS": "0"}], ids=["not-int", "no-backup"])
def test_bad_rotation_settings_are_named(env):
    with pytest.raises(LaunchError, match="MF_LOG_"):
        Rotation.from_env(env)
    assert Rotation.from_env({"MF_LOG_MAX_BYTES": "4096"}) == Rotation(4096, 3)


def test_the_sink_counts_the_lines_it_wrote_and_rotation_keeps_every_one(tmp_path):
    """logs/lines.json (what services/bench/soak.py checks): with enough backups, the files hold every line."""
    import json

    sink = LogSink(tmp_path, ["twin", "camera"], console=None, rotation=Rotation(max_bytes=700, backups=100))
    for i in range(120):
        sink._emit("twin" if i % 3 else "camera", [f"line {i}".encode(), b"second " * 3])
    sink.close()
    written = json.loads((tmp_path / "lines.json").read_text())
    in_files = {n: sum(len(p.read_bytes().splitlines()) for p in tmp_path.glob(f"{n}.log*")) for n in ("twin", "camera")}
    assert written["lines"] == {"twin": 160, "camera": 80} == in_files and written["rotations"] == sink.rotations >= 5
