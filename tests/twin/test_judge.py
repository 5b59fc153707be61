"""The after-the-fact judge (twin.execution.target_at): placed means resting on the target's surface,
standing, its centre over the footprint (issue 11: a tipped-over object on the target is not placed)."""

import numpy as np
import pytest
import sapien
from scipy.spatial.transform import Rotation

from twin import execution as ex
from twin import layout
from twin import scenario as scn

S = scn.default()


def resting(goal: str, tilt_deg: float = 0.0, shift=(0.0, 0.0), axis: str = "x") -> sapien.Pose:
    """The object's pose with its centre over `goal` (+ shift), tilted about `axis`, lowest corner on the surface."""
    half = np.asarray(S.object.size) / 2
    rot = Rotation.from_euler(axis, tilt_deg, degrees=True)
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * half
    low = rot.apply(corners)[:, 2].min()
    x, y = np.add(S.targets[goal].position, shift)
    q = rot.as_quat()  # x, y, z, w
    return sapien.Pose([x, y, layout.surface_height(S, goal) - low], [q[3], q[0], q[1], q[2]])


@pytest.mark.parametrize("goal", ["low", "high"])
def test_an_object_standing_on_the_target_is_placed(goal):
    assert ex.target_at(S, resting(goal), 0.01) == goal
    assert ex.target_at(S, resting(goal, 4.0), 0.01) == goal  # settled a little askew: still standing


@pytest.mark.parametrize("tilt, axis", [(12.0, "x"), (25.0, "y"), (90.0, "x"), (180.0, "y")])
def test_a_tipped_object_on_the_target_is_not_placed(tilt, axis):
    pose = resting("low", tilt, axis=axis)
    assert ex.tilt_deg(pose) == pytest.approx(tilt, abs=1e-3)  # sapien keeps float32
    assert ex.target_at(S, pose, 0.01) is None


def test_the_tilt_limit_is_the_stated_one():
    just_in, just_out = ex.TILT_MAX_DEG - 0.5, ex.TILT_MAX_DEG + 0.5
    assert ex.target_at(S, resting("low", just_in), 0.01) == "low"
    assert ex.target_at(S, resting("low", just_out), 0.01) is None
    assert np.degrees(np.arccos(ex.ExecutionConfig().upright_cos)) == pytest.approx(ex.TILT_MAX_DEG)


def test_off_the_footprint_or_above_the_surface_is_not_placed():
    sx = S.targets["low"].size[0]
    assert ex.target_at(S, resting("low", shift=(sx / 2 + 0.005, 0.0)), 0.01) is None
    lifted = resting("low")
    lifted.set_p(lifted.p + np.array([0.0, 0.0, 0.02]))  # held 2 cm above it
    assert ex.target_at(S, lifted, 0.01) is None
