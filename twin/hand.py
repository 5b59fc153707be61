"""Hand synergies: the open posture and the PG / FG closing postures of the 16-DoF hand, as drive targets.

Postures are 16-vectors in twin.robot.HAND_JOINTS order (index, middle, ring, thumb; j0 abduction, j1..j3
flexion). A grip closes along one synergy, `posture(grip, s)` for a closure s in [0, 1]: the fingers
move over the first `FINGER_SHARE` of the closure, the thumb over the last part, so the curled fingers
are a backstop before the thumb presses the object against them (a thumb first would push the object out
of the hand). The closed postures lie *beyond* contact with the default object: the PD drives then press
with their force limit instead of reaching the target, so the grip squeezes whatever the object's size.

PG (top pinch, palm down above the object): the fingers curl down in front of the far face, the thumb
swings forward from the wrist side onto the near face, both on the object's upper half.
FG (side wrap, palm against the object): the fingers wrap around the far face and the thumb presses the
near face low, the object pressed into the palm.

Errors: `HandError` (a ValueError) for an unknown grip or a closure outside [0, 1].
"""

from __future__ import annotations

import numpy as np

GRIPS = ("PG", "FG")
FINGER_SHARE = 0.6  # fingers close during s in [0, 0.6], the thumb during [0.4, 1]
THUMB_START = 0.4


class HandError(ValueError):
    """An unknown grip or a closure outside [0, 1]."""


def _posture(finger, thumb, spread: float = 0.0) -> np.ndarray:
    f = np.asarray(finger, float)
    return np.concatenate([[spread, *f], [0.0, *f], [-spread, *f], np.asarray(thumb, float)])


OPEN = _posture((-0.1, 0.0, 0.0), (0.0, -0.15, 0.0, 0.0))
CLOSED = {
    "PG": _posture((1.5, 0.7, 0.5), (0.0, 0.6, 0.1, 0.1), spread=-0.2),
    "FG": _posture((1.6, 1.2, 0.9), (0.0, 0.8, 0.8, 0.4), spread=-0.1),
}


def smoothstep(s: float) -> float:
    """Minimum-jerk ramp 0 -> 1 on s in [0, 1] (zero velocity and acceleration at both ends)."""
    s = min(max(s, 0.0), 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def posture(grip: str, closure: float) -> np.ndarray:
    """Drive targets (rad) at `closure` of the way from OPEN to the grip's closed posture."""
    if grip not in CLOSED:
        raise HandError(f"grip: expected one of {', '.join(GRIPS)}, got {grip!r}")
    if not 0.0 <= closure <= 1.0:
        raise HandError(f"closure: expected a value in [0, 1], got {closure!r}")
    fingers = smoothstep(closure / FINGER_SHARE)
    thumb = smoothstep((closure - THUMB_START) / (1.0 - THUMB_START))
    w = np.full(16, fingers)
    w[12:] = thumb
    return OPEN + w * (CLOSED[grip] - OPEN)


def opening(start, progress: float) -> np.ndarray:
    """Release: from `start` (the hand's posture when it lets go, 16 rad) back to OPEN.

    Starting from the actual posture (not the closed targets, which lie inside the object) means no
    joint keeps pressing while the others let go; the thumb leaves first, mirroring the closing order,
    so the fingers do not pull the object off the target as they uncurl.
    """
    start = np.asarray(start, float)
    if start.shape != (16,):
        raise HandError(f"start: expected 16 joint values, got shape {start.shape}")
    if not 0.0 <= progress <= 1.0:
        raise HandError(f"progress: expected a value in [0, 1], got {progress!r}")
    thumb = smoothstep(progress / FINGER_SHARE)
    fingers = smoothstep((progress - THUMB_START) / (1.0 - THUMB_START))
    w = np.full(16, fingers)
    w[12:] = thumb
    return start + w * (OPEN - start)
