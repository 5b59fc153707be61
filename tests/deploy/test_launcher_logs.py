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
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["twin.log", "twin.log.1", "twin.log.2"] and sink.rotations >= 8
    assert all(p.stat().st_size <= 1000 + 150 for p in tmp_path.iterdir())  # bounded: (backups + 1) files
    kept = [parse_line(line)[1] for n in ("twin.log.2", "twin.log.1", "twin.log")
            for line in (tmp_path / n).read_bytes().splitlines()]
    assert kept == lines[-len(kept):] and len(kept) >= 15  # the newest lines, in order, none lost between files


def test_rotation_off_keeps_one_growing_file(tmp_path):
    sink = LogSink(tmp_path, ["twin"], console=None, rotation=Rotation(max_bytes=0))
    for _ in range(50):
        sink._emit("twin", [b"y" * 100])
    sink.close()
    assert [p.name for p in tmp_path.iterdir()] == ["twin.log"]


@pytest.mark.parametrize("env", [{"MF_LOG_MAX_BYTES": "big"}, {"MF_LOG_BACKUPS": "0"}], ids=["not-int", "no-backup"])
def test_bad_rotation_settings_are_named(env):
    with pytest.raises(LaunchError, match="MF_LOG_"):
        Rotation.from_env(env)
    assert Rotation.from_env({"MF_LOG_MAX_BYTES": "4096"}) == Rotation(4096, 3)
