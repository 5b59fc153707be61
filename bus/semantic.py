"""Checks of what a message's fields mean, run at the message boundary (bus.messages `Message.validate`).

Field types alone let through values that break a receiver further in: a CameraInfo OpenCV cannot use,
a rotation that is not one, a frame of more pixels than any camera has, raw pixels of the wrong length. Each function here raises
BadMessage naming the field and what was wrong; each is pure and cheap next to what the receiver does
with the message. `image_size` reads an image's size from its header without decoding it, so a decoder
can refuse an image whose header disagrees with its Frame (a decompression bomb) before decoding it.
"""

from __future__ import annotations

import struct

import numpy as np

from bus.errors import BadMessage

# OpenCV's distortion models: (k1 k2 p1 p2), + k3, + k4 k5 k6, + s1..s4, + tau_x tau_y
DISTORTION_SIZES = (4, 5, 8, 12, 14)
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers that carry the image size (baseline, extended, progressive, lossless, ...)
_JPEG_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})


def image_size(encoding: str, data: bytes) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR or a JPEG's start-of-frame segment, without decoding the image;
    BadMessage if the header is not one of that encoding."""
    if encoding == "png":
        if len(data) < 24 or not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
            raise BadMessage("Frame.data: not a PNG image (no PNG signature and IHDR chunk)")
        width, height = struct.unpack_from(">II", data, 16)
        return width, height
    if encoding == "jpeg":
        if not data.startswith(b"\xff\xd8"):
            raise BadMessage("Frame.data: not a JPEG image (no start-of-image marker)")
        i = 2
        while i + 4 <= len(data):  # walk the segments up to the first start-of-frame
            if data[i] != 0xFF:
                raise BadMessage(f"Frame.data: malformed JPEG segment at byte {i}")
            marker = data[i + 1]
            if marker == 0xFF:  # fill byte
                i += 1
                continue
            (length,) = struct.unpack_from(">H", data, i + 2)
            if marker in _JPEG_SOF:
                if i + 9 > len(data):
                    break
                height, width = struct.unpack_from(">HH", data, i + 5)
                return width, height
            if length < 2:
                raise BadMessage(f"Frame.data: malformed JPEG segment length at byte {i}")
            i += 2 + length
        raise BadMessage("Frame.data: JPEG without a start-of-frame segment")
    raise BadMessage(f"Frame.encoding: {encoding!r} is not png or jpeg (an image file with a header)")


def check_frame(width: int, height: int, max_pixels: int, encoding: str = "png", data: bytes = b"") -> None:
    """A Frame's declared size is at most `max_pixels`, and a raw frame ("rgb8") has exactly width *
    height * 3 bytes: raw pixels carry no header to disagree with, so their length is the whole check and
    it is made here, at the boundary. (Whether a PNG or JPEG is an image of that size is the decoder's to
    check, with `image_size` before it decodes: an undecodable frame is still a message, which tracking
    counts as corrupt or wrong_size.)"""
    if width * height > max_pixels:
        raise BadMessage(f"Frame: {width} x {height} pixels exceed the cap of {max_pixels}")
    if encoding == "rgb8" and len(data) != width * height * 3:
        raise BadMessage(f"Frame.data: an rgb8 frame of {width} x {height} pixels has {width * height * 3} bytes "
                         f"(width * height * 3), got {len(data)}")


def check_intrinsics(K: np.ndarray, distortion: np.ndarray, path: str = "CameraInfo") -> None:
    """K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0; distortion of one of OpenCV's sizes."""
    if distortion.shape[0] not in DISTORTION_SIZES:
        raise BadMessage(f"{path}.distortion: expected {', '.join(map(str, DISTORTION_SIZES))} coefficients "
                         f"(OpenCV's models), got {distortion.shape[0]}")
    if not (K[0, 0] > 0 and K[1, 1] > 0) or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise BadMessage(f"{path}.K: not a camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")


def check_rigid(pose: np.ndarray, path: str, tol: float = 1e-6) -> None:
    """A 4 x 4 rigid transform: bottom row [0, 0, 0, 1], a rotation block with R R^T = I and det R = 1."""
    R = pose[:3, :3]
    if not np.array_equal(pose[3], [0.0, 0.0, 0.0, 1.0]):
        raise BadMessage(f"{path}: the bottom row of a rigid transform must be [0, 0, 0, 1]")
    if not np.allclose(R @ R.T, np.eye(3), atol=tol) or not np.linalg.det(R) > 0:
        raise BadMessage(f"{path}: the rotation block is not a rotation (R R^T != I or det R < 0)")
