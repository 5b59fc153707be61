"""The vision pipeline end to end: palette models, the scene from a first frame, a demonstration's verdicts.

What the tracking service runs, as plain functions over images so tests and benchmarks share it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.vision.classify import Classification, ClassifierParams, StreamClassifier
from services.vision.observe import StereoObservation, StereoObserver
from services.vision.scene import Apparatus, SceneEstimate, estimate_scene, object_color, object_height
from services.vision.segmentation import Segmenter, model_from_rgb
from services.vision.stereo import StereoRig
from twin.scenario import COLORS as _OBJECT_PALETTE

OBJECT_COLORS = tuple(_OBJECT_PALETTE)
"""The object colours vision reports: the twin's object palette, the one list cognition's CUE field uses too."""


def palette_segmenter(min_area: int = 4) -> Segmenter:
    """Models set per colour from the twin's palette (object colours, both glove sides, the markers).

    min_area 4 px: a 2 cm marker at 1.2 m is about 6 x 6 px at 640 x 480 and 3 x 3 px at 320 x 240.
    """
    from twin.scenario import COLORS, GLOVE_BACK, GLOVE_PALM, MARKER

    palette = dict(COLORS, palm=GLOVE_PALM, back=GLOVE_BACK, marker=MARKER)
    return Segmenter([model_from_rgb(n, c) for n, c in palette.items()], min_area=min_area)


def scene_from_frame(rig: StereoRig, segmenter: Segmenter, left: np.ndarray, right: np.ndarray,
                     apparatus: Apparatus, t: float = 0.0) -> SceneEstimate:
    """The scene from one stereo pair with the object at rest (NotVisible without the pillar markers).

    The object: its centre (x, y) from the triangulated blob, its height from its top edge
    (services.vision.scene.object_height), its footprint from the apparatus; its centre's z is then
    half its height (it stands on the table)."""
    bl, br = segmenter.blobs(left), segmenter.blobs(right)
    color, share = object_color([bl, br], OBJECT_COLORS)
    targets = {"object": color} if color else {}
    obs = StereoObserver(rig, segmenter, targets).observe(t, left, right)
    position, size = obs.position("object") if color else None, None
    if position is not None and bl.get(color) and br.get(color):
        height = object_height(rig, position[:2], apparatus.object_size[:2], _top_row(segmenter, left, color,
                               bl[color][0].bbox), _top_row(segmenter, right, color, br[color][0].bbox))
        if 0.011 < height < 0.299:  # else not the standing object (or cut off): keep the apparatus's
            size = (*apparatus.object_size[:2], height)
            position = np.array([position[0], position[1], height / 2])
    return estimate_scene(obs.markers, apparatus, position, color, share, size)


def _top_row(segmenter: Segmenter, image: np.ndarray, color: str, bbox) -> int:
    """The first image row of a blob's colour, from the raw labels: the cleaned blob's opening shaves
    the thin tip of the silhouette's top corner (about a pixel, which is 2-3 mm of height)."""
    x, y, w, h = bbox
    y0 = max(0, y - 3)
    labels, _ = segmenter.labels(image[y0:y + h, x:x + w])
    k = [m.name for m in segmenter.models].index(color) + 1
    rows = np.nonzero((labels == k).any(axis=1))[0]
    return int(y0 + rows[0]) if len(rows) else int(y)


@dataclass
class DemonstrationTracker:
    """Feeds stereo frames of one demonstration and classifies it on demand, at a constant cost per frame
    (services.vision.classify.StreamClassifier keeps the rules' state, not the frames)."""

    rig: StereoRig
    segmenter: Segmenter
    scene: SceneEstimate
    apparatus: Apparatus
    params: ClassifierParams = ClassifierParams()

    def __post_init__(self) -> None:
        targets = {"palm": "palm", "back": "back"}
        if self.scene.object_color:
            targets["object"] = self.scene.object_color
        self.observer = StereoObserver(self.rig, self.segmenter, targets)
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self.stream = StreamClassifier(self.scene, self.apparatus.object_size[2], self.params)

    def add(self, t: float, left: np.ndarray, right: np.ndarray) -> StereoObservation:
        obs = self.observer.observe(t, left, right)
        self.stream.add(obs)
        return obs

    def classify(self) -> Classification:
        return self.stream.result()
