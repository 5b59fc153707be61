"""bus.files: a file is replaced all or nothing, synced, and a failed write leaves the old one and no debris."""

import errno
import os

import numpy as np
import pytest

from bus import files


def debris(directory) -> list[str]:
    return [p.name for p in directory.iterdir() if p.name.endswith(".tmp")]


def test_write_atomic_replaces_bytes_and_text_and_creates_the_directory(tmp_path):
    path = tmp_path / "a" / "b" / "state.json"
    files.write_atomic(path, "first")
    files.write_atomic(path, b"second")
    assert path.read_bytes() == b"second" and debris(path.parent) == []


def test_save_npz_round_trips_and_keeps_the_name_as_given(tmp_path):
    path = files.save_npz(tmp_path / "rig.calib", x=np.arange(3))
    assert path.name == "rig.calib"
    with np.load(path) as z:
        assert z["x"].tolist() == [0, 1, 2]


def test_an_error_inside_the_block_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "links.npz"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="writer failed"):
        with files.atomic_open(path) as fh:
            fh.write(b"half of the new")
            raise RuntimeError("writer failed")
    assert path.read_bytes() == b"old" and debris(tmp_path) == []


@pytest.mark.parametrize("step", ["fsync", "replace"])
def test_a_disk_that_refuses_leaves_the_old_file_and_raises_oserror(tmp_path, monkeypatch, step):
    path = tmp_path / "links.npz"
    path.write_bytes(b"old")

    def refuse(*_):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files.os, step, refuse)
    with pytest.raises(OSError, match="No space left"):
        files.write_atomic(path, b"new")
    monkeypatch.undo()
    assert path.read_bytes() == b"old" and debris(tmp_path) == []


def test_the_data_is_synced_before_the_rename(tmp_path, monkeypatch):
    order = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(files.os, "fsync", lambda fd: (order.append("fsync"), real_fsync(fd)))
    monkeypatch.setattr(files.os, "replace", lambda a, b: (order.append("replace"), real_replace(a, b)))
    files.write_atomic(tmp_path / "x", b"data")
    assert order == ["fsync", "replace", "fsync"]  # file, rename, directory


def test_a_bad_mode_is_refused():
    with pytest.raises(ValueError, match="mode"):
        with files.atomic_open("x", "a"):
            pass
