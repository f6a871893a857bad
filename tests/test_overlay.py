"""The viewer overlay's polylines: simplified before they become geoms (each segment is one geom
that the page draws every frame; under software WebGL each costs milliseconds of the frame)."""
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from liveteach.sim.viewer import (MAX_OVERLAY_GEOMS, ViewerOptionError, _overlay_geoms,
                                  simplify_polyline)


def _distance_to_polyline(p, line):
    """Brute force: the distance of point p to the nearest segment of ``line`` (m, 3)."""
    best = math.inf
    for a, b in zip(line[:-1], line[1:]):
        seg = b - a
        L = float(seg @ seg)
        u = 0.0 if L == 0 else min(max(float((p - a) @ seg) / L, 0.0), 1.0)
        best = min(best, float(np.linalg.norm(p - (a + u * seg))))
    return best


@settings(max_examples=60, deadline=None)
@given(pts=st.lists(st.tuples(*[st.floats(-0.1, 0.1)] * 3), min_size=2, max_size=40),
       tol=st.floats(0.0, 0.02))
def test_every_dropped_point_stays_within_the_tolerance(pts, tol):
    P = np.array(pts)
    S = simplify_polyline(P, tol)
    # a subsequence of the points, first and last kept
    assert np.array_equal(S[0], P[0]) and np.array_equal(S[-1], P[-1])
    idx, j = [], 0
    for s in S:
        while not np.array_equal(P[j], s):
            j += 1
        idx.append(j)
        j += 1
    assert idx == sorted(idx) and len(idx) == len(S)
    for p in P:
        assert _distance_to_polyline(p, S) <= tol + 1e-12


def test_a_densely_sampled_circle_becomes_its_chords():
    """2,048 points on a circle of 5 cm at 0.2 mm: chords whose sagitta r (1 - cos(h/2)) is at
    most the tolerance, so at least 2 pi / h of them (h the widest such chord's angle), and
    RDP's halving makes at most about twice as many."""
    r, tol = 0.05, 2e-4
    th = np.linspace(0.0, 2 * np.pi, 2048)
    circle = np.column_stack([r * np.cos(th), r * np.sin(th), np.full_like(th, 0.1)])
    S = simplify_polyline(circle, tol)
    fewest = math.ceil(2 * np.pi / (2 * math.acos(1 - tol / r)))
    assert fewest == 36
    assert fewest <= len(S) - 1 <= 2 * fewest
    assert max(_distance_to_polyline(p, S) for p in circle[::7]) <= tol
    # collinear points: the two ends; a square's corners stay at tolerance 0
    line = np.linspace([0, 0, 0], [1, 2, 3], 100)
    assert len(simplify_polyline(line, 1e-12)) == 2  # (0 would keep rounding errors)
    square = np.array([[0, 0, 0], [0.5, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0.0]])
    assert np.array_equal(simplify_polyline(square, 0.0), square[[0, 2, 3, 4, 5]])


def test_the_overlay_draws_the_simplified_line():
    r = 0.05
    th = np.linspace(0.0, 2 * np.pi, 2048)
    circle = np.column_stack([r * np.cos(th), r * np.sin(th), np.full_like(th, 0.1)])
    # default tolerance: half the width
    geoms = _overlay_geoms([{"points": circle, "width": 0.001}])
    assert len(geoms) == len(simplify_polyline(circle, 0.0005)) - 1 < 40
    assert geoms[0].type == mujoco.mjtGeom.mjGEOM_LINE  # the default style
    tubes = _overlay_geoms([{"points": circle, "width": 0.001, "style": "tube"}])
    assert len(tubes) == len(geoms) and tubes[0].type == mujoco.mjtGeom.mjGEOM_CAPSULE
    assert tubes[0].size[0] == pytest.approx(0.001)  # the capsule's radius: the width
    # tolerance 0 keeps the points off the segments: capped at MAX_OVERLAY_GEOMS
    assert len(_overlay_geoms([{"points": circle, "width": 0.001, "tolerance": 0}])) == \
        MAX_OVERLAY_GEOMS
    with pytest.raises(ViewerOptionError, match="tolerance >= 0"):
        _overlay_geoms([{"points": circle, "tolerance": -1}])
    with pytest.raises(ViewerOptionError, match="style 'dots': give one of line, tube"):
        _overlay_geoms([{"points": circle, "style": "dots"}])
    with pytest.raises(ViewerOptionError, match="'tolerance'"):
        _overlay_geoms([{"points": circle, "tolerance": "wide"}])
