"""Tracking's stored calibration: written all or nothing, and a broken file never stops the service."""

import numpy as np
import pytest

from services.nodes.tracking import load_calibration
from services.vision.stereo import PinholeCamera, StereoRig


def rig() -> StereoRig:
    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    left = PinholeCamera("left", K, np.zeros(5), np.eye(4), 320, 240)
    pose = np.eye(4)
    pose[0, 3] = 0.1
    return StereoRig(left, PinholeCamera("right", K, np.zeros(5), pose, 320, 240), 0.2)


def test_a_saved_calibration_loads_back(tmp_path):
    path = tmp_path / "stereo.npz"
    rig().save(path)
    loaded = load_calibration(str(path))
    assert loaded is not None and loaded.right.world_from_cam[0, 3] == pytest.approx(0.1)
    assert [p.name for p in tmp_path.iterdir()] == ["stereo.npz"]  # no temporary left behind


@pytest.mark.parametrize("how", ["empty", "truncated", "garbage"])
def test_a_broken_calibration_is_reported_with_its_path_and_the_cameras_infos_serve(tmp_path, how, caplog):
    path = tmp_path / "stereo.npz"
    rig().save(path)
    data = path.read_bytes()
    path.write_bytes({"empty": b"", "truncated": data[: len(data) // 2], "garbage": b"PK nonsense"}[how])
    assert load_calibration(str(path)) is None  # no exception: tracking starts and recalibrates on request
    assert [r for r in caplog.records if str(path) in r.getMessage()]


def test_no_calibration_configured_or_none_yet_is_not_an_error(tmp_path):
    assert load_calibration(None) is None
    assert load_calibration(str(tmp_path / "missing.npz")) is None
