"""twin.sim.add_noise: the campaign's image noise (RenderSpec.noise), deterministic and of the asked law.

The law: out = clip(round(pixel + sigma z), 0, 255) with z standard normal, independently per pixel and
channel. For an integer pixel p away from the bounds, out - p is the rounded Gaussian: P(k) = Phi((k + 0.5)
/ sigma) - Phi((k - 0.5) / sigma); at the bounds the clipped mass piles on 0 or 255.
"""

from math import erf, sqrt

import numpy as np
import pytest

from twin.sim import add_noise

SHAPE = (480, 640, 3)  # the campaign's frame: 921,600 draws per image


def _phi(x: float) -> float:
    return 0.5 * (1.0 + erf(x / sqrt(2.0)))


def _pair(value: int = 128) -> dict[str, np.ndarray]:
    return {"left": np.full(SHAPE, value, np.uint8), "right": np.full(SHAPE, value, np.uint8)}


def test_the_draw_depends_only_on_seed_frame_and_camera_order():
    rng = np.random.default_rng(5)
    imgs = {n: rng.integers(0, 256, SHAPE, dtype=np.uint8) for n in ("left", "right")}
    before = {n: im.copy() for n, im in imgs.items()}
    a, b = add_noise(imgs, 3.0, 11, 7), add_noise(imgs, 3.0, 11, 7)
    assert all(np.array_equal(a[n], b[n]) and a[n].dtype == np.uint8 and a[n].shape == SHAPE for n in imgs)
    assert all(np.array_equal(imgs[n], before[n]) for n in imgs)  # the rendered images are untouched
    for other in (add_noise(imgs, 3.0, 11, 8), add_noise(imgs, 3.0, 12, 7)):  # another frame, another seed
        assert not np.array_equal(a["left"], other["left"])
    grey = _pair()  # mid-grey, nothing clipped: out - 128 is the draw itself
    g, swapped = add_noise(grey, 3.0, 11, 7), add_noise({"right": grey["right"], "left": grey["left"]}, 3.0, 11, 7)
    assert np.array_equal(swapped["right"], g["left"])  # the first camera takes the first draw
    assert not np.array_equal(g["left"], g["right"])  # and the second its own
    assert add_noise(imgs, 0.0, 11, 7) is imgs


@pytest.mark.parametrize("sigma", [0.7, 3.0, 6.0])
def test_the_noise_is_a_rounded_zero_mean_gaussian_of_sigma_levels(sigma):
    d = add_noise(_pair(), sigma, 3, 0)["left"].astype(np.float64) - 128.0
    assert np.all(d == np.rint(d))
    ks = np.arange(-60, 61)
    law = np.array([_phi((k + 0.5) / sigma) - _phi((k - 0.5) / sigma) for k in ks])
    std = np.sqrt(np.sum(law * ks**2))  # the rounded law's (about sqrt(sigma^2 + 1/12) for sigma >~ 1)
    assert abs(d.mean()) < 5 * std / np.sqrt(d.size)  # 921,600 draws: the mean's standard error is std / 960
    assert d.std() == pytest.approx(std, rel=0.01)
    for k in (0, 1, -1, 2, round(2 * sigma)):  # the rounded law bin by bin, to 5 standard errors
        p = _phi((k + 0.5) / sigma) - _phi((k - 0.5) / sigma)
        assert abs(np.mean(d == k) - p) < 5 * np.sqrt(p * (1 - p) / d.size) + 1e-6, (k, np.mean(d == k), p)
    tail = np.mean(np.abs(d) > 3 * sigma + 0.5)  # the tails are there (not truncated)
    assert tail == pytest.approx(law[np.abs(ks) > 3 * sigma + 0.5].sum(), rel=0.2)


def test_noise_at_the_bounds_is_clipped_into_uint8():
    sigma = 4.0
    lo, hi = add_noise(_pair(0), sigma, 9, 1)["left"], add_noise(_pair(255), sigma, 9, 1)["right"]
    assert lo.dtype == hi.dtype == np.uint8
    assert np.mean(lo == 0) == pytest.approx(_phi(0.5 / sigma), abs=0.003)  # all the mass below 0.5
    assert np.mean(hi == 255) == pytest.approx(_phi(0.5 / sigma), abs=0.003)
    assert lo.max() > 3 * sigma and hi.min() < 255 - 3 * sigma  # no wrap-around: the other side is Gaussian
    assert np.mean(lo == 1) == pytest.approx(_phi(1.5 / sigma) - _phi(0.5 / sigma), abs=0.003)
