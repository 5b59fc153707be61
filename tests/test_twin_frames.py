"""The twin's frame encoding: lossless PNG, no larger than zlib level 1's default strategy on noisy frames."""

import cv2
import numpy as np

from services.nodes.twin import encode_image
from twin.sim import add_noise


def _frame(sigma: float) -> np.ndarray:
    """A smooth synthetic scene (a grey ramp and a red box) with the campaign's Gaussian pixel noise."""
    img = np.zeros((240, 320, 3), np.uint8)
    img[:] = np.linspace(60, 200, 320, dtype=np.uint8)[None, :, None]
    img[80:160, 100:180] = (200, 30, 30)
    return add_noise({"left": img}, sigma, 3, 0)["left"]


def test_frames_are_lossless_and_the_rle_strategy_is_no_larger_on_noisy_images():
    for sigma in (0.0, 3.0, 6.0):
        rgb = _frame(sigma)
        f = encode_image("left", 0, 0.0, rgb)
        back = cv2.cvtColor(cv2.imdecode(np.frombuffer(f.data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        assert np.array_equal(back, rgb) and (f.width, f.height, f.encoding) == (320, 240, "png")
        _, default = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if sigma > 0:
            assert len(f.data) <= len(default), (sigma, len(f.data), len(default))
