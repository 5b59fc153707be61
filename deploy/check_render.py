"""Prove the renderer works: a SAPIEN scene with one camera renders one picture (used by deploy/setup.sh)."""

from __future__ import annotations

import sys


def main() -> int:
    try:
        import numpy as np
        import sapien
    except Exception as exc:  # noqa: BLE001 - report any import failure plainly
        print(f"check_render: cannot import sapien: {exc}", file=sys.stderr)
        return 1
    try:
        scene = sapien.Scene()
        scene.add_ground(0)
        scene.set_ambient_light([0.5, 0.5, 0.5])
        builder = scene.create_actor_builder()
        builder.add_box_visual(half_size=[0.05, 0.05, 0.05], material=[1, 0, 0])
        box = builder.build_kinematic(name="box")
        box.set_pose(sapien.Pose([0.5, 0, 0.05]))
        cam = scene.add_camera("check", 64, 48, 1.0, 0.01, 10.0)
        cam.set_entity_pose(sapien.Pose([0, 0, 0.3]))
        scene.update_render()
        cam.take_picture()
        rgba = cam.get_picture("Color")
    except RuntimeError as exc:
        print(
            f"check_render: SAPIEN could not render ({exc}). It needs a Vulkan device: on a CPU-only "
            "machine, Mesa's lavapipe >= 24.3 (package mesa-vulkan-drivers) and libvulkan1.",
            file=sys.stderr,
        )
        return 1
    if rgba.shape != (48, 64, 4) or not np.isfinite(rgba).all():
        print(f"check_render: unexpected picture {rgba.shape}", file=sys.stderr)
        return 1
    import cv2

    print(f"check_render: ok, rendered {rgba.shape[1]}x{rgba.shape[0]}, opencv {cv2.__version__}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
