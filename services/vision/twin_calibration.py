"""Calibrate the twin's stereo pair the semi-automatic way and store it: `python -m
services.vision.twin_calibration OUT.npz [WIDTH HEIGHT]`.

The twin stages its checkerboard in `views` poses (twin.cameras.calibration_poses); the first pose is the
reference whose corners the operator knows in the world (a fixture). Only the images and that one pose
are used; the twin's true camera parameters are printed beside the result for comparison.
"""

from __future__ import annotations

import sys

import numpy as np

from services.vision.calibration import Board, CalibrationReport, calibrate_stereo


def calibrate_in(world_scene, cams, rig, views: int = 12) -> CalibrationReport:
    """Stage the board in `views` poses in a scene with `cams` (twin.cameras.StereoCameras) and calibrate."""
    from twin.cameras import StagedCheckerboard, calibration_poses

    board = StagedCheckerboard(world_scene)
    pairs, corners = [], []
    for pose in calibration_poses(rig, views):
        corners.append(board.stage(pose))
        im = cams.capture()
        pairs.append((im[rig.names[0]], im[rig.names[1]]))
    board.park()
    b = board.board
    return calibrate_stereo(pairs, Board((b.cols, b.rows), b.square), 0, corners[0], np.asarray(rig.eye),
                            names=rig.names)


def twin_reference(rig, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """For a CalibrateStereo request to the twin: the first staged pose's inner corners in the world (m)
    and where the pair is mounted (the rig's eye), as the operator of the twin knows them.

    The corners follow twin.cameras.StagedCheckerboard.stage (the printed face 1 mm proud of the board).
    """
    from twin.cameras import Checkerboard, calibration_poses

    pose = calibration_poses(rig, 1, seed)[0]
    c = Checkerboard().corners() + [0.001, 0.0, 0.0]
    return (pose @ np.c_[c, np.ones(len(c))].T)[:3].T, np.asarray(rig.eye, float)


def main(argv: list[str]) -> int:
    from twin.cameras import StereoCameras, StereoRig
    from twin.scenario import default
    from twin.world import World

    if not argv:
        print("usage: python -m services.vision.twin_calibration OUT.npz [WIDTH HEIGHT]", file=sys.stderr)
        return 2
    size = (int(argv[1]), int(argv[2])) if len(argv) >= 3 else (640, 480)
    world = World(default())
    rig = StereoRig(width=size[0], height=size[1])
    cams = StereoCameras(world.scene, rig)
    report = calibrate_in(world.scene, cams, rig)
    report.rig.save(argv[0])
    truth = cams.parameters()
    print(f"stereo reprojection error {report.rms_px:.3f} px over {report.views_used} views "
          f"({report.views_rejected} rejected); saved {argv[0]}")
    for cam in (report.rig.left, report.rig.right):
        err = np.linalg.norm(cam.world_from_cam[:3, 3] - truth[cam.name].pose[:3, 3])
        print(f"{cam.name}: f {cam.K[0, 0]:.1f} px (true {truth[cam.name].K[0, 0]:.1f}), "
              f"position error {1000 * err:.1f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
