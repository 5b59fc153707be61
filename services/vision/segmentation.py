"""Chroma-space blob segmentation in YUV (the paper's vision module): colour models, a label LUT, blobs.

A colour is a sector of the (U, V) chroma plane: a hue angle around the grey point (128, 128), a
half-width, a minimum chroma radius (saturation) and a luminance floor on Y. Shading by a white light
scales a surface's (U - 128, V - 128) vector but keeps its angle, so a sector model survives shadows and a
darker exposure; the chroma and luminance floors reject the grey table, specular highlights and noise.

All models of a `Segmenter` are compiled once into a 256 x 256 lookup table over (U, V), so one frame
costs one colour conversion and table look-up on a coarse grid and, per colour region found there, the
same at full resolution inside its window, an opening and a contour trace with `cv2.moments`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from services.vision.errors import BadImage, BadModel

GREY = 128.0  # the chroma origin of 8-bit YUV
# Below this image width blobs are not opened: a 2 cm marker at 320 x 240 is 3 to 4 px across and a
# 3 x 3 opening would erase it or leave only its core (speckle is already averaged out on the coarse grid).
OPEN_MIN_WIDTH = 480


@dataclass(frozen=True)
class ChromaModel:
    """One colour: a sector of the (U, V) plane and a luminance floor (8-bit YUV units, degrees).

    hue_deg: angle of (U - 128, V - 128); half_width_deg: the sector's half opening; min_chroma: minimum
    radius |(U - 128, V - 128)|; min_luma: the Y floor (dark pixels carry too little chroma to trust).
    """

    name: str
    hue_deg: float
    half_width_deg: float = 18.0
    min_chroma: float = 22.0
    min_luma: float = 20.0

    def __post_init__(self) -> None:
        if not self.name:
            raise BadModel("ChromaModel.name: empty")
        if not 1.0 <= self.half_width_deg <= 90.0:
            raise BadModel(f"ChromaModel.half_width_deg: {self.half_width_deg} is outside [1, 90] degrees")
        if not 0.0 < self.min_chroma < 180.0:
            raise BadModel(f"ChromaModel.min_chroma: {self.min_chroma} is outside (0, 180)")
        if not 0.0 <= self.min_luma < 255.0:
            raise BadModel(f"ChromaModel.min_luma: {self.min_luma} is outside [0, 255)")


def yuv_of_rgb(rgb: tuple[float, float, float] | np.ndarray, gamma: float = 1 / 2.2) -> np.ndarray:
    """8-bit YUV of a linear RGB colour in [0, 1] after display gamma (how a renderer writes it)."""
    c = np.clip(np.asarray(rgb, float), 0.0, 1.0) ** gamma
    pixel = np.round(c * 255).astype(np.uint8).reshape(1, 1, 3)
    return cv2.cvtColor(pixel, cv2.COLOR_RGB2YUV)[0, 0].astype(float)


def model_from_rgb(name: str, rgb: tuple[float, float, float], **params: float) -> ChromaModel:
    """A model set per colour: the sector around the hue of a known surface colour."""
    _, u, v = yuv_of_rgb(rgb)
    if math.hypot(u - GREY, v - GREY) < 10.0:
        raise BadModel(f"model_from_rgb({name!r}): {tuple(rgb)} is too grey to segment by chroma")
    return ChromaModel(name, math.degrees(math.atan2(v - GREY, u - GREY)), **params)


def fit_model(name: str, yuv_pixels: np.ndarray, margin_deg: float = 6.0) -> ChromaModel:
    """Fit a model from labelled pixels (N x 3 YUV uint8): circular mean hue, a robust spread, floors.

    The half-width is the 98th percentile of the angular deviation plus `margin_deg`; the floors are
    half the 5th percentiles of chroma and luma, so the fitted sector keeps the labelled pixels with room
    for a darker exposure.
    """
    px = np.asarray(yuv_pixels, float).reshape(-1, 3)
    if len(px) < 20:
        raise BadModel(f"fit_model({name!r}): {len(px)} labelled pixels, need at least 20")
    du, dv = px[:, 1] - GREY, px[:, 2] - GREY
    chroma = np.hypot(du, dv)
    keep = chroma > 8.0
    if keep.sum() < 20:
        raise BadModel(f"fit_model({name!r}): the labelled pixels are grey (no chroma to model)")
    ang = np.arctan2(dv[keep], du[keep])
    mean = math.atan2(np.sin(ang).mean(), np.cos(ang).mean())
    dev = np.degrees(np.abs(np.angle(np.exp(1j * (ang - mean)))))
    half = float(np.clip(np.percentile(dev, 98) + margin_deg, 4.0, 45.0))
    return ChromaModel(name, math.degrees(mean), half_width_deg=half,
                       min_chroma=float(max(8.0, 0.5 * np.percentile(chroma[keep], 5))),
                       min_luma=float(max(5.0, 0.5 * np.percentile(px[keep, 0], 5))))


@dataclass(frozen=True)
class Blob:
    """A connected region of one colour: centroid (x, y) in pixels, area in pixels, bbox (x, y, w, h)."""

    name: str
    centroid: tuple[float, float]
    area: int
    bbox: tuple[int, int, int, int]


def _sector_lut(models: tuple[ChromaModel, ...]) -> np.ndarray:
    u, v = np.meshgrid(np.arange(256) - GREY, np.arange(256) - GREY, indexing="ij")
    angle, radius = np.degrees(np.arctan2(v, u)), np.hypot(u, v)
    lut = np.zeros((256, 256), np.uint8)
    best = np.full((256, 256), np.inf)
    for label, m in enumerate(models, start=1):
        dev = np.abs((angle - m.hue_deg + 180.0) % 360.0 - 180.0)
        inside = (dev <= m.half_width_deg) & (radius >= m.min_chroma) & (dev < best)
        lut[inside] = label  # overlapping sectors: the nearest hue wins
        best[inside] = dev[inside]
    return lut.reshape(-1)


def check_image(image: np.ndarray) -> None:
    if not isinstance(image, np.ndarray):
        raise BadImage(f"expected a numpy image, got {type(image).__name__}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise BadImage(f"expected an H x W x 3 uint8 RGB image, got {image.dtype} {image.shape}")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise BadImage(f"image of {image.shape[1]} x {image.shape[0]} pixels is too small")


class Segmenter:
    """Compiled colour models: `labels(image)` and `blobs(image)` for uint8 RGB images."""

    def __init__(self, models: tuple[ChromaModel, ...] | list[ChromaModel], min_area: int = 12,
                 open_px: int = 3) -> None:
        models = tuple(models)
        names = [m.name for m in models]
        if not models or len(set(names)) != len(names) or len(models) > 254:
            raise BadModel(f"Segmenter: need 1..254 models with distinct names, got {names}")
        if min_area < 1 or open_px < 1:
            raise BadModel(f"Segmenter: min_area ({min_area}) and open_px ({open_px}) must be >= 1")
        self.models = models
        self.names = tuple(names)
        self.min_area = min_area
        self._lut = _sector_lut(models)
        self._kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (open_px, open_px))
        self._dilate = np.ones((3, 3), np.uint8)

    def labels(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(label image, luma): label k >= 1 is models[k - 1]; 0 is background. Floors not applied yet."""
        check_image(image)
        yuv = cv2.cvtColor(image, cv2.COLOR_RGB2YUV)
        index = yuv[:, :, 1].astype(np.uint16) << 8
        index |= yuv[:, :, 2]
        return self._lut.take(index), yuv[:, :, 0]

    def masks(self, image: np.ndarray) -> dict[str, np.ndarray]:
        """One cleaned binary mask (uint8 0/255) per model name."""
        labels, luma = self.labels(image)
        out = {}
        for k, m in enumerate(self.models, start=1):
            mask = cv2.compare(labels, k, cv2.CMP_EQ)
            if m.min_luma > 0:
                mask &= cv2.compare(luma, m.min_luma, cv2.CMP_GE)
            out[m.name] = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel)
        return out

    def blobs(self, image: np.ndarray) -> dict[str, list[Blob]]:
        """Per model name, its blobs of at least `min_area` pixels, largest first.

        Coarse to fine, because a full-frame connected-components pass per colour costs more than the
        whole budget of a frame: the label table runs on `stride` x `stride` block means (stride = width // 160,
        so a region 4 px across at 640 x 480 fills at least part of a block), each coarse region (dilated by one
        sample, so fragments of one blob share a window) becomes a window, and the exact blob is
        segmented at full resolution inside that window only.
        """
        check_image(image)
        h, w = image.shape[:2]
        stride = max(1, w // 160)
        # block means, not samples: sensor noise averages out of the coarse grid (a noisy frame would
        # otherwise open a window at every speckle), while a region's hue survives the averaging
        coarse = cv2.resize(image, (w // stride, h // stride), interpolation=cv2.INTER_AREA) \
            if stride > 1 else image
        labels, luma = self.labels(coarse) if min(coarse.shape[:2]) >= 8 else self.labels(image)
        if labels.shape[:2] == image.shape[:2]:
            stride = 1
        out: dict[str, list[Blob]] = {}
        for k, m in enumerate(self.models, start=1):
            mask = cv2.compare(labels, k, cv2.CMP_EQ)
            if m.min_luma > 0:
                mask &= cv2.compare(luma, m.min_luma, cv2.CMP_GE)
            found: list[Blob] = []
            if mask.any():
                mask = cv2.dilate(mask, self._dilate)
                contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
                for contour in contours:
                    x, y, bw, bh = cv2.boundingRect(contour)
                    x0, y0 = max(0, (x - 1) * stride), max(0, (y - 1) * stride)
                    x1, y1 = min(w, (x + bw + 1) * stride), min(h, (y + bh + 1) * stride)
                    found += self._fine(image[y0:y1, x0:x1], k, m, x0, y0, opening=w >= OPEN_MIN_WIDTH)
            out[m.name] = _unique(found)
        return out

    def _fine(self, window: np.ndarray, k: int, m: ChromaModel, x0: int, y0: int,
              opening: bool = True) -> list[Blob]:
        if window.shape[0] < 2 or window.shape[1] < 2:
            return []
        yuv = cv2.cvtColor(np.ascontiguousarray(window), cv2.COLOR_RGB2YUV)
        index = yuv[:, :, 1].astype(np.uint16) << 8
        index |= yuv[:, :, 2]
        mask = cv2.compare(self._lut.take(index), k, cv2.CMP_EQ)
        if m.min_luma > 0:
            mask &= cv2.compare(yuv[:, :, 0], m.min_luma, cv2.CMP_GE)
        if opening:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel)
        return [Blob(b.name, (b.centroid[0] + x0, b.centroid[1] + y0), b.area,
                     (b.bbox[0] + x0, b.bbox[1] + y0, b.bbox[2], b.bbox[3]))
                for b in blobs_of_mask(mask, m.name, self.min_area)]


def _unique(blobs: list[Blob]) -> list[Blob]:
    """Largest first, dropping a blob found twice through overlapping windows."""
    out: list[Blob] = []
    for b in sorted(blobs, key=lambda b: -b.area):
        if all(abs(b.centroid[0] - o.centroid[0]) > 0.5 or abs(b.centroid[1] - o.centroid[1]) > 0.5
               for o in out):
            out.append(b)
    return out


def blobs_of_mask(mask: np.ndarray, name: str, min_area: int) -> list[Blob]:
    """Connected regions (8-connected outer contours) of a binary mask with `min_area` or more pixels,
    largest first; centroid and area are the pixel moments inside each region's bounding box.

    Contours rather than `cv2.connectedComponentsWithStats`: on the small windows this runs on, the
    latter's fixed cost (about 0.3 ms a call here) is several times the contour trace.
    """
    if not mask.any():
        return []
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = []
    for contour in contours:
        x, y, w, h = cv2.boundingRect(contour)
        if w * h < min_area:
            continue
        m = cv2.moments(mask[y:y + h, x:x + w], binaryImage=True)
        if m["m00"] >= min_area:
            out.append(Blob(name, (x + m["m10"] / m["m00"], y + m["m01"] / m["m00"]), int(m["m00"]),
                            (x, y, w, h)))
    return sorted(out, key=lambda b: -b.area)
