"""Overlap tests of capsules and oriented boxes against axis-aligned boxes, against independent oracles."""

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from planner.geometry import capsules_hit_boxes, obbs_hit_boxes


def lp_overlap(c, rot, half, lo, hi) -> bool:
    """Oracle: is there a point in both boxes? (a linear feasibility problem)"""
    a = np.concatenate([rot.T, -rot.T])
    b = np.concatenate([half + rot.T @ c, half - rot.T @ c])
    res = linprog(np.zeros(3), A_ub=a, b_ub=b, bounds=list(zip(lo, hi)), method="highs")
    return res.status == 0


@pytest.mark.parametrize("seed", range(4))
def test_oriented_boxes_agree_with_the_lp_oracle(seed):
    rng = np.random.default_rng(seed)
    m = 60
    c = rng.uniform(-0.6, 0.6, (m, 3))
    rot = Rotation.random(m, random_state=seed).as_matrix()
    half = rng.uniform(0.05, 0.3, (m, 3))
    lo = np.array([[-0.2, -0.3, -0.1], [0.3, 0.3, 0.3]])
    hi = np.array([[0.2, 0.1, 0.1], [0.5, 0.9, 0.4]])
    got = np.concatenate([obbs_hit_boxes(c[i:i + 1], rot[i:i + 1], half[i], lo, hi) for i in range(m)])
    want = np.array([[lp_overlap(c[i], rot[i], half[i], lo[k], hi[k]) for k in range(2)] for i in range(m)])
    assert got.any() and not got.all()
    assert np.array_equal(got, want)


def test_margin_inflates_the_scene_box():
    lo, hi = np.zeros((1, 3)), np.ones((1, 3))
    c = np.array([[1.5, 0.5, 0.5]])
    rot = np.eye(3)[None]
    assert not obbs_hit_boxes(c, rot, np.full(3, 0.49), lo, hi)[0, 0]
    assert obbs_hit_boxes(c, rot, np.full(3, 0.49), lo, hi, margin=0.02)[0, 0]


def point_box_distance(p, lo, hi):
    return np.linalg.norm(np.maximum(lo - p, 0) + np.maximum(p - hi, 0), axis=-1)


@pytest.mark.parametrize("seed", range(4))
def test_capsules_agree_with_a_densely_sampled_segment(seed):
    rng = np.random.default_rng(seed)
    m = 200
    p0 = rng.uniform(-1, 2, (m, 3))
    p1 = rng.uniform(-1, 2, (m, 3))
    r = rng.uniform(0.02, 0.3, m)
    lo, hi = np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.8]])
    got = capsules_hit_boxes(p0, p1, r, lo, hi)[:, 0]
    t = np.linspace(0, 1, 4001)[:, None, None]
    dmin = point_box_distance(p0 + t * (p1 - p0), lo[0], hi[0]).min(axis=0)
    clear = np.abs(dmin - r) > 1e-3  # away from tangency the sampled answer is exact
    assert got.any() and not got.all()
    assert np.array_equal(got[clear], (dmin <= r)[clear])


def test_capsule_touching_a_box_edge():
    lo, hi = np.zeros((1, 3)), np.ones((1, 3))
    p0, p1 = np.array([[1.05, 1.05, -1.0]]), np.array([[1.05, 1.05, 2.0]])
    assert capsules_hit_boxes(p0, p1, 0.08, lo, hi)[0, 0]  # edge distance 0.0707
    assert not capsules_hit_boxes(p0, p1, 0.06, lo, hi)[0, 0]
