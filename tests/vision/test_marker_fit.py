"""Marker centres from a fit of the known patch to its silhouettes (services.vision.scene.fit_marker),
on point-sampled markers rendered here (as the twin renders them: no MSAA) and on two campaign worlds."""

import cv2
import numpy as np
import pytest

from services.vision.pipeline import palette_segmenter, refine_markers, silhouette_outline
from services.vision.scene import Apparatus, _inside_distance, fit_marker, marker_half_extents
from services.vision.stereo import PinholeCamera, StereoRig

MARKER_YELLOW = (0.9, 0.8, 0.1)
SIGNS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)


def srgb(rgb, scale=1.0):
    return np.round(np.clip(np.asarray(rgb) * scale, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)


@pytest.fixture(scope="module")
def pinhole_rig():
    """The twin's 640 x 480 pair (its mounting and lens), pixel centres at integer coordinates."""
    cameras = pytest.importorskip("twin.cameras")
    r = cameras.StereoRig(width=640, height=480)
    K = cameras.intrinsics(r)
    poses = cameras.camera_poses(r)
    return StereoRig(*[PinholeCamera(n, K, np.zeros(5), poses[n], 640, 480) for n in r.names])


def render(cam, boxes, face_axis):
    """Point-sampled picture of marker boxes (centre, half extents) on a grey table: a pixel is the
    marker's when its centre falls inside the box's projection; the face normal to `face_axis` lit, the
    sides (the patch's thickness) darker, as the twin's shading makes them."""
    from twin.scenario import MARKER

    img = np.full((cam.height, cam.width, 3), srgb((0.42, 0.42, 0.40)), np.uint8)
    for centre, half in boxes:
        corners = centre + SIGNS * half
        uv = cam.project(corners)
        (x0, y0), (x1, y1) = np.floor(uv.min(axis=0)).astype(int) - 1, np.ceil(uv.max(axis=0)).astype(int) + 2
        yy, xx = np.mgrid[y0:y1, x0:x1]
        pix = np.c_[xx.ravel(), yy.ravel()].astype(float)
        hull = cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2).astype(float)
        face = corners[corners[:, 2] == corners[:, 2].max()] if face_axis == 2 else \
            corners[corners[:, 0] == corners[:, 0].min()]
        fh = cv2.convexHull(cam.project(face).astype(np.float32)).reshape(-1, 2).astype(float)
        inside, lit = _inside_distance(pix, hull) > 0, _inside_distance(pix, fh) > 0
        window = img[y0:y1, x0:x1].reshape(-1, 3)
        window[inside] = srgb(MARKER, 0.6)
        window[inside & lit] = srgb(MARKER)
        img[y0:y1, x0:x1] = window.reshape(y1 - y0, x1 - x0, 3)
    return img


def cases():
    """Low-target markers (on the table, seen 1.2 m away) and pillar markers at sub-pixel steps."""
    rng = np.random.default_rng(7)
    out = []
    for k in range(10):
        x, y = 0.50 + 0.012 * k, rng.uniform(-0.25, 0.25)
        out.append(("low", np.array([x, y, 0.0045 + 0.001 * rng.uniform()])))
        out.append(("pillar_left", np.array([x - 0.05, y, 0.13 + 0.003 * k])))
    return out


def test_marker_centres_are_sub_pixel_where_blob_centroids_are_not(pinhole_rig):
    """The fitted centre reprojects within 0.35 px of the true centre in each view (0.15 px RMS over the
    cases), half the blob centroids' error on the same pictures (the centroid of a silhouette that
    includes the patch's side faces, which differ between the views). What the pixels allow: a marker
    6-14 px across with near-diagonal edges, point-sampled, pins its centre to about 0.1 px, which is
    still about 2.5 mm RMS of depth along the line of sight at 1.2 m (both methods: the fit's gain is in
    the worst cases and the bias, see docs/campaign/README.md)."""
    rig, seg, ap = pinhole_rig, palette_segmenter(), Apparatus()
    blob_px = []
    fit_px, fit_mm, blob_mm = [], [], []
    for name, centre in cases():
        half = np.array(marker_half_extents(name, ap))
        images = [render(cam, [(centre, half)], 2 if name == "low" else 0) for cam in (rig.left, rig.right)]
        blobs = [seg.blobs(im)["marker"][0] for im in images]
        X0 = rig.triangulate(np.array([blobs[0].centroid]), np.array([blobs[1].centroid]))[0]
        outlines = [silhouette_outline(seg, im, "marker", b.bbox) for im, b in zip(images, blobs)]
        X, rms = fit_marker((rig.left, rig.right), outlines, X0, half)
        assert rms < 0.5
        for cam, b in zip((rig.left, rig.right), blobs):
            blob_px.append(np.hypot(*(np.subtract(b.centroid, cam.project(centre[None])[0]))))
            fit_px.append(np.hypot(*(cam.project(X[None]) - cam.project(centre[None]))[0]))
        fit_mm.append(1e3 * np.linalg.norm(X - centre))
        blob_mm.append(1e3 * np.linalg.norm(X0 - centre))
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in
           dict(fit_px=fit_px, blob_px=blob_px, fit_mm=fit_mm, blob_mm=blob_mm).items()}
    assert max(fit_px) < 0.35 and rms["fit_px"] < 0.15, rms
    assert rms["blob_px"] > 1.5 * rms["fit_px"], rms
    assert rms["fit_mm"] < rms["blob_mm"], rms


@pytest.fixture(scope="module")
def campaign_worlds():
    """Campaign seed 1's worlds 1 and 6 as the stack's twin renders them at 640 x 480 (their brightness
    and image noise): the two worlds whose FG + BT place on the low target failed on perception, drawn
    with that campaign's bar range (U(15, 18) cm; the distribution now draws U(16, 18))."""
    pytest.importorskip("sapien")
    from services.protocol.campaign import WorldDistribution, draw_world
    from twin.cameras import StereoCameras
    from twin.cameras import StereoRig as TwinRig
    from twin.sim import add_noise
    from twin.world import World

    out = {}
    for index in (1, 6):
        s = draw_world(1, index, WorldDistribution(bar_height=(0.15, 0.18)))
        im = add_noise(StereoCameras(World(s).scene, TwinRig(width=640, height=480)).capture(),
                       s.render.noise, s.seed, 0)
        out[index] = (s, im["left"], im["right"])
    return out


@pytest.mark.parametrize("index", [1, 6])
def test_the_low_surface_and_the_bar_are_seen_within_millimetres(rig, segmenter, campaign_worlds, index):
    """The regression on the bias: with the blob centroids world 1's low surface was seen 4.9 mm too high
    and its bar 2.1 mm too low, world 6's bar 1.3 mm low (no FG + BT place posture on either). Now the
    low surface within 3.5 mm and the bar's underside within 1.5 mm in both (the fit's worst bar error
    over 30 campaign worlds was 1.4 mm; the pixels' image noise moves it by tenths of a millimetre:
    world 6's is 0.3 mm with the noise drawn in float64, 1.0 mm with float32)."""
    from services.bench.scene_error import errors
    from services.nodes.tracking import scene_message
    from services.vision.pipeline import scene_from_frame

    s, left, right = campaign_worlds[index]
    e = errors(scene_message(scene_from_frame(rig, segmenter, left, right, Apparatus()), 0.0), s)
    assert abs(e["low_z"]) < 0.0035, e
    assert abs(e["bar_height"]) < 0.0015, e


def test_markers_not_found_again_keep_their_triangulated_point(pinhole_rig):
    """refine_markers without blobs (or without the pillar pair) returns the points as they were."""
    seg = palette_segmenter()
    pts = np.array([[0.5, 0.2, 0.15], [0.5, -0.2, 0.15], [0.55, 0.1, 0.004]])
    blank = np.full((480, 640, 3), 100, np.uint8)
    same = refine_markers(pinhole_rig, seg, (blank, blank), ({}, {}), pts, Apparatus())
    assert np.array_equal(same, pts)
    one = refine_markers(pinhole_rig, seg, (blank, blank), ({}, {}), pts[:1], Apparatus())
    assert np.array_equal(one, pts[:1])
