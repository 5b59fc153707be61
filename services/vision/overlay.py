"""The tracking overlay: blobs, tracks, markers and verdicts drawn over a camera image (for people).

`python -m services.vision.overlay OUT.png` renders the twin's default scene, calibrates, plays the
FG + BT demonstration and writes the left view at the grasp with the overlay (docs/tracking_overlay.png).
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from services.vision.classify import Classification
from services.vision.observe import StereoObservation

DRAW = {"palm": (255, 0, 255), "back": (0, 255, 255), "marker": (255, 255, 0), "red": (255, 60, 60),
        "green": (60, 255, 60), "blue": (80, 120, 255)}


def draw(image: np.ndarray, obs: StereoObservation, verdicts: Classification | None = None,
         side: int = 0) -> np.ndarray:
    """A copy of uint8 RGB `image` (camera `side` 0 = left) with the observation drawn on it."""
    out = image.copy()
    blobs = obs.blobs_left if side == 0 else obs.blobs_right
    for name, found in blobs.items():
        for b in found:
            x, y, w, h = b.bbox
            cv2.rectangle(out, (x, y), (x + w, y + h), DRAW.get(name, (255, 255, 255)), 1)
    for name, states in obs.tracks.items():
        s = states[side]
        if s.position is not None:
            p = tuple(int(round(v)) for v in s.position)
            cv2.drawMarker(out, p, (255, 255, 255), cv2.MARKER_CROSS, 12, 1)
            seen = obs.seen[name]
            label = name if seen.position is None else f"{name} " + " ".join(f"{v:.2f}" for v in seen.position)
            cv2.putText(out, label, (p[0] + 6, p[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1)
    if verdicts is not None:
        lines = [f"{k}: {v.label or ('not visible' if not v.visible else '?')} ({v.confidence:.2f})"
                 for k, v in (("grip", verdicts.grip), ("transport", verdicts.transport),
                              ("goal", verdicts.goal), ("colour", verdicts.color))]
        for i, line in enumerate(lines):
            cv2.putText(out, line, (8, 18 + 16 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
    return out


def main(path: str) -> int:
    from twin.cameras import StereoCameras, StereoRig
    from twin.demonstrator import Demonstrator
    from twin.scenario import default
    from twin.world import World

    from services.vision.pipeline import DemonstrationTracker, palette_segmenter, scene_from_frame
    from services.vision.scene import Apparatus
    from services.vision.twin_calibration import calibrate_in

    scenario = default().with_demonstration(grip="FG", transport="BT", goal="low")
    world = World(scenario)
    rig = StereoRig(width=640, height=480)
    cams = StereoCameras(world.scene, rig)
    stereo = calibrate_in(world.scene, cams, rig).rig
    seg, ap = palette_segmenter(), Apparatus.of(scenario)
    im = cams.capture()
    tracker = DemonstrationTracker(stereo, seg, scene_from_frame(stereo, seg, im["left"], im["right"], ap), ap)
    demo = Demonstrator(world)
    plan = demo.start()
    steps = round(0.125 / world.dt)
    for t in np.arange(0.0, plan.grasp_time + 0.01, 0.125):
        demo.update(float(t))
        world.step(steps)
        im = cams.capture()
        obs = tracker.add(float(t), im["left"], im["right"])
    picture = draw(im["left"], obs, tracker.classify())
    cv2.imwrite(path, cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "docs/tracking_overlay.png"))
