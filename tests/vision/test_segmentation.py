"""Chroma-sector segmentation: the palette separates, shading keeps the label, grey and dark do not."""

import cv2
import numpy as np
import pytest

from services.vision.errors import BadImage, BadModel
from services.vision.segmentation import (ChromaModel, Segmenter, blobs_of_mask, fit_model, model_from_rgb,
                                          yuv_of_rgb)
from twin.scenario import COLORS, GLOVE_BACK, GLOVE_PALM, MARKER

PALETTE = dict(COLORS, palm=GLOVE_PALM, back=GLOVE_BACK, marker=MARKER)


def srgb(rgb, scale=1.0):
    return np.round(np.clip(np.asarray(rgb) * scale, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)


@pytest.fixture(scope="module")
def seg():
    return Segmenter([model_from_rgb(n, c) for n, c in PALETTE.items()])


def scene_image(w=640, h=480, scale=1.0):
    img = np.full((h, w, 3), srgb((0.42, 0.42, 0.40), scale), np.uint8)
    boxes = {}
    for i, (name, rgb) in enumerate(PALETTE.items()):
        x, y = 30 + i * 95 * w // 640, 40 + i * 60 * h // 480
        img[y:y + 30, x:x + 40] = srgb(rgb, scale)
        boxes[name] = (x + 19.5, y + 14.5)
    return img, boxes


@pytest.mark.parametrize("size", [(640, 480), (320, 240)], ids=["640x480", "320x240"])
def test_each_palette_colour_is_one_blob_at_its_centre(seg, size):
    img, centres = scene_image(*size)
    blobs = seg.blobs(img)
    for name, (cx, cy) in centres.items():
        assert len(blobs[name]) == 1, name
        b = blobs[name][0]
        assert b.area == 1200
        assert b.centroid == pytest.approx((cx, cy), abs=1e-6)


def test_a_shaded_colour_keeps_its_label_and_grey_is_background(seg):
    img, _ = scene_image(scale=0.45)  # a darker exposure: chroma shrinks, the hue angle stays
    blobs = seg.blobs(img)
    assert all(len(blobs[n]) == 1 for n in PALETTE)
    grey = np.full((64, 64, 3), 128, np.uint8)
    assert all(v == [] for v in seg.blobs(grey).values())


def test_pixels_under_the_luma_floor_are_not_segmented():
    m = ChromaModel("red", hue_deg=model_from_rgb("r", COLORS["red"]).hue_deg, min_luma=60)
    seg = Segmenter([m], min_area=1)
    img = np.zeros((32, 32, 3), np.uint8)
    img[4:12, 4:12] = (200, 20, 20)   # bright red: kept
    img[20:28, 20:28] = (70, 0, 0)    # very dark red: Y about 21, under the floor
    (blob,) = seg.blobs(img)["red"]
    assert blob.bbox == (4, 4, 8, 8)


def test_speckles_smaller_than_the_opening_are_removed(seg):
    img, _ = scene_image()
    rng = np.random.default_rng(0)
    ys, xs = rng.integers(300, 470, 40), rng.integers(10, 630, 40)
    img[ys, xs] = srgb(COLORS["red"])
    assert len(seg.blobs(img)["red"]) == 1


def test_fit_model_recovers_a_labelled_colour():
    rng = np.random.default_rng(1)
    base = np.array([srgb(COLORS["green"], s) for s in rng.uniform(0.4, 1.0, 400)])
    noisy = np.clip(base + rng.normal(0, 3, base.shape), 0, 255).astype(np.uint8)
    yuv = cv2.cvtColor(noisy.reshape(-1, 1, 3), cv2.COLOR_RGB2YUV).reshape(-1, 3)
    m = fit_model("green", yuv)
    _, u, v = yuv_of_rgb(COLORS["green"])
    assert m.hue_deg == pytest.approx(np.degrees(np.arctan2(v - 128, u - 128)), abs=4)
    assert len(Segmenter([m]).blobs(np.tile(noisy[:64].reshape(8, 8, 3), (4, 4, 1)))["green"]) == 1


def test_bad_inputs_are_named():
    with pytest.raises(BadImage, match="uint8"):
        Segmenter([model_from_rgb("red", COLORS["red"])]).blobs(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(BadModel, match="half_width"):
        ChromaModel("x", 0.0, half_width_deg=200)
    with pytest.raises(BadModel, match="grey"):
        model_from_rgb("grey", (0.5, 0.5, 0.5))
    with pytest.raises(BadModel, match="distinct"):
        Segmenter([ChromaModel("a", 0.0), ChromaModel("a", 90.0)])


def test_blobs_of_an_empty_mask_is_empty():
    assert blobs_of_mask(np.zeros((8, 8), np.uint8), "x", 1) == []
