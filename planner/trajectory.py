"""Smoothing and time parameterisation of joint paths.

- `shortcut`: a greedy pass from the start jumps to the farthest waypoint a straight joint segment
  reaches under the dense motion check of the phase's constraint (then optional seeded random tries).
- `time_parameterise`: every segment is a rest-to-rest minimum-jerk move (s = 10t^3 - 15t^4 + 6t^5,
  peak speed 1.875 x the mean), each lasting long enough that no joint exceeds SPEED_SHARE of its rated
  speed (PLATFORM.md). Why a share: the twin's PD drives track a slower reference within the 5 mm
  collision margin; 0.3 keeps the whole act within a few seconds.
"""

from __future__ import annotations

import numpy as np

from planner.constraint import Constraint, interpolate, motion_valid, owners_valid

SPEED_SHARE = 0.3
PEAK = 1.875  # peak / mean speed of the minimum-jerk profile
MIN_SEGMENT_S = 0.1


def path_length(path: np.ndarray) -> float:
    """Joint-space length (rad, Euclidean) of a polyline of postures."""
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0


def _segments_valid(c: Constraint, a: np.ndarray, ends: list[np.ndarray]) -> np.ndarray:
    """Dense validity of the straight segments from a to each of `ends`, in one vectorised call."""
    chunks = [interpolate(a, b) for b in ends]
    owner = np.repeat(np.arange(len(chunks)), [len(ch) for ch in chunks])
    return owners_valid(c, np.concatenate(chunks), owner, len(chunks))


def shortcut(path: np.ndarray, c: Constraint, tries: int = 0, seed: int = 0) -> np.ndarray:
    path = np.asarray(path, float)
    if len(path) < 3:
        return path
    rng = np.random.default_rng(seed)
    pts = list(path)
    # greedy from the start: jump to the farthest waypoint reachable in a straight line (all candidate
    # segments from one waypoint are tested in one batch; the next waypoint always is reachable)
    out, i = [pts[0]], 0
    while i < len(pts) - 1:
        later = list(range(i + 2, len(pts)))
        ok = _segments_valid(c, pts[i], [pts[j] for j in later]) if later else np.zeros(0, bool)
        j = later[int(np.nonzero(ok)[0].max())] if ok.any() else i + 1
        out.append(pts[j])
        i = j
    pts = out
    for _ in range(tries):  # then random shortcuts between points on the segments
        if len(pts) < 3:
            break
        i, j = sorted(rng.choice(len(pts), 2, replace=False))
        if j - i < 2:
            continue
        if motion_valid(c, pts[i], pts[j]):
            pts = pts[: i + 1] + pts[j:]
    return np.array(pts)


def segment_durations(path: np.ndarray, max_speed: np.ndarray, share: float = SPEED_SHARE) -> np.ndarray:
    d = np.abs(np.diff(path, axis=0))
    return np.maximum(PEAK * (d / (share * max_speed)).max(axis=1), MIN_SEGMENT_S)


def sample(times: np.ndarray, waypoints: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Postures and joint velocities at times t along rest-to-rest minimum-jerk segments."""
    t = np.clip(np.asarray(t, float), times[0], times[-1])
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    dur = times[k + 1] - times[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dur > 0, (t - times[k]) / dur, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    ds = np.where(dur > 0, 30 * u**2 * (1 - u) ** 2 / np.where(dur > 0, dur, 1.0), 0.0)
    delta = waypoints[k + 1] - waypoints[k]
    return waypoints[k] + s[:, None] * delta, ds[:, None] * delta
