"""The vision package's exception tree; every error services.vision raises is one of these.

    VisionError              base of everything below
    ├── BadImage             an image of the wrong shape, dtype or size (names what was wrong); also a ValueError
    ├── BadModel             a colour model or parameter set that cannot work (names the field); also a ValueError
    ├── CalibrationError     too few checkerboard views, or a calibration file that cannot be read
    └── NotVisible           a quantity asked for that the cameras did not see (e.g. triangulating a lost blob)
"""

from __future__ import annotations


class VisionError(Exception):
    """Base class of every vision error."""


class BadImage(VisionError, ValueError):
    """An input image is not what the function needs; the text says what was wrong."""


class BadModel(VisionError, ValueError):
    """A colour model, tracker or classifier parameter is invalid; the text names it."""


class CalibrationError(VisionError):
    """Calibration failed (too few views with a detected board) or a stored calibration is unreadable."""


class NotVisible(VisionError):
    """The quantity asked for was not observed (occluded, out of view or lost)."""
