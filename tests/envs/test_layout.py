"""Layout sampling and cell geometry (pure NumPy; the MJCF side is in test_simulation.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cfrs.envs import kinematics as kin
from cfrs.envs import layout as L
from cfrs.envs.layout import CELL, MAX_OBSTACLES, TOOL_DOWN, rectangles_overlap, sample_layout

HALF = np.asarray(CELL.obstacle_size[:2]) / 2


# ---------------------------------------------------------------------------------------------
# Independent geometry: rectangles as point sets (no separating-axis test)
# ---------------------------------------------------------------------------------------------


def rect_frame(pose):
    x, y, yaw = pose
    return np.array([x, y]), np.array(
        [[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]]
    )


def boundary_points(pose, half, step=0.002):
    """Points along the rectangle's outline, at most ``step`` apart."""
    c, ax = rect_frame(pose)
    pts = []
    for sx, sy, n in (
        (1, None, half[1]),
        (-1, None, half[1]),
        (None, 1, half[0]),
        (None, -1, half[0]),
    ):
        t = np.linspace(-n, n, int(2 * n / step) + 2)
        if sx is not None:
            local = np.column_stack([np.full_like(t, sx * half[0]), t])
        else:
            local = np.column_stack([t, np.full_like(t, sy * half[1])])
        pts.append(c + local @ ax)
    return np.vstack(pts)


def interior_points(pose, half, n=25):
    c, ax = rect_frame(pose)
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    local = np.column_stack([u.ravel() * half[0], v.ravel() * half[1]])
    return c + local @ ax


def inside(points, pose, half):
    c, ax = rect_frame(pose)
    local = (points - c) @ ax.T
    return np.all(np.abs(local) < half, axis=1)


def polygon_distance(a, b, half):
    """Distance between two disjoint rectangles from densely sampled outlines (error <= 1 mm)."""
    pa, pb = boundary_points(a, half), boundary_points(b, half)
    return float(np.min(np.linalg.norm(pa[:, None] - pb[None], axis=-1)))


def segment_hits_box(p0, p1, lo, hi):
    """Slab test: does the segment p0 -> p1 meet the closed box [lo, hi]?"""
    t0, t1 = 0.0, 1.0
    d = p1 - p0
    for k in range(3):
        if abs(d[k]) < 1e-15:
            if not lo[k] <= p0[k] <= hi[k]:
                return False
            continue
        a, b = (lo[k] - p0[k]) / d[k], (hi[k] - p0[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return False
    return True


# ---------------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------------


def test_rectangles_overlap_hand_cases():
    a = np.array([0.0, 0.0, 0.0])
    # Side by side along x: edges 0.32 apart at centre distance 0.64; gap = 0.64 - 0.32.
    assert not rectangles_overlap(a, np.array([0.64, 0.0, 0.0]), HALF, gap=0.3199)
    assert rectangles_overlap(a, np.array([0.64, 0.0, 0.0]), HALF, gap=0.3201)
    # Touching ends: overlapping for any positive gap, apart for gap 0.
    assert rectangles_overlap(a, np.array([0.32, 0.0, 0.0]), HALF, gap=1e-9)
    # The second turned by 90 deg: its half-extent along x is 0.11, so the gap is d - 0.27.
    b = np.array([0.30, 0.0, math.pi / 2])
    assert not rectangles_overlap(a, b, HALF, gap=0.0299)
    assert rectangles_overlap(a, b, HALF, gap=0.0301)
    # Crossed at 45 deg on the same centre.
    assert rectangles_overlap(a, np.array([0.0, 0.0, math.pi / 4]), HALF)
    # Broadcasting: (3, 1) against (1, 2).
    many = rectangles_overlap(
        np.array([[0, 0, 0], [5, 5, 0], [0.1, 0, 1]])[:, None], np.array([a, a])[None], HALF
    )
    assert many.shape == (3, 2)
    np.testing.assert_array_equal(many, [[True, True], [False, False], [True, True]])


def test_rectangles_overlap_agrees_with_point_sampling():
    rng = np.random.default_rng(5)
    for _ in range(300):
        a = np.array([*rng.uniform(-0.2, 0.2, 2), rng.uniform(0, np.pi)])
        b = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(0, np.pi)])
        sampled = (
            inside(interior_points(a, HALF), b, HALF).any()
            or inside(interior_points(b, HALF), a, HALF).any()
        )
        if sampled:  # a sampled interior point of one lies inside the other
            assert rectangles_overlap(a, b, HALF)
        if not rectangles_overlap(a, b, HALF, gap=0.01):
            assert polygon_distance(a, b, HALF) >= 0.01 - 1e-3


def test_obstacle_corners():
    c = L.obstacle_corners(np.array([1.0, 2.0, math.pi / 2]), (0.16, 0.11))
    expected = np.array([[1 - 0.11, 2 + 0.16], [1 - 0.11, 2 - 0.16], [1.11, 1.84], [1.11, 2.16]])
    np.testing.assert_allclose(np.sort(c, axis=0), np.sort(expected, axis=0), atol=1e-12)


@pytest.mark.parametrize("n", [0, 1, 3, 5, 7, 10])
def test_sampled_layouts_obey_every_rule(n):
    s = CELL
    for seed in range(4 if n < 10 else 2):
        lay = sample_layout(np.random.default_rng(seed), n)
        assert lay.n_obstacles == n and lay.obstacles.shape == (n, 3)
        assert s.region_1.contains(lay.spool_xy) and s.region_2.contains(lay.place_xy)
        assert np.all(np.abs(lay.start_tcp - s.start_tcp) <= np.asarray(s.start_jitter))
        lo = np.asarray(s.table_top.lo[:2]) + s.table_margin - 1e-9
        hi = np.asarray(s.table_top.hi[:2]) - s.table_margin + 1e-9
        for i, a in enumerate(lay.obstacles):
            pts = interior_points(a, HALF, 15)
            assert np.all((pts >= lo) & (pts <= hi)), "obstacle off the table"
            # Point sets: nothing of the footprint within the keep-out discs.
            edge = boundary_points(a, HALF)
            spool_gap = np.min(np.linalg.norm(edge - lay.spool_xy, axis=1))
            assert spool_gap >= s.spool_keepout - 1e-3
            assert not inside(lay.spool_xy[None], a, HALF).any()
            pedestal_gap = np.min(np.linalg.norm(edge - np.asarray(s.arm_base[:2]), axis=1))
            assert pedestal_gap >= s.pedestal_keepout - 1e-3
            for b in lay.obstacles[i + 1 :]:
                assert not inside(interior_points(a, HALF), b, HALF).any()
                assert not inside(interior_points(b, HALF), a, HALF).any()
                assert polygon_distance(a, b, HALF) >= s.obstacle_clearance - 1e-3


def test_same_seed_same_layout_and_read_only():
    a = sample_layout(np.random.default_rng(123), 6)
    b = sample_layout(np.random.default_rng(123), 6)
    c = sample_layout(np.random.default_rng(124), 6)
    for f in ("spool_xy", "place_xy", "start_tcp", "obstacles"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        with pytest.raises(ValueError):
            getattr(a, f)[0] = 0.0
    assert not np.array_equal(a.obstacles, c.obstacles)


@pytest.mark.parametrize("n", [-1, 11, 2.5, "3"])
def test_n_obstacles_out_of_range(n):
    with pytest.raises(ValueError, match="n_obstacles"):
        sample_layout(np.random.default_rng(0), n)


def test_impossible_layout_raises():
    crowded = dataclasses.replace(
        CELL, obstacle_clearance=0.6, scatter_attempts=2, packed_attempts=2
    )
    with pytest.raises(ValueError, match=r"impossible layout.*n_obstacles=4"):
        sample_layout(np.random.default_rng(0), 4, crowded)
    # One box always fits.
    assert sample_layout(np.random.default_rng(0), 1, crowded).n_obstacles == 1


def test_max_obstacles_matches_model_allocation():
    assert MAX_OBSTACLES == 10
    assert sample_layout(np.random.default_rng(7), MAX_OBSTACLES).n_obstacles == 10


def test_poses_a_b_grasp_c():
    lay = sample_layout(np.random.default_rng(1), 3)
    s = CELL
    b, g, c, a = lay.pregrasp_pose(), lay.grasp_pose(), lay.place_pose(), lay.start_pose()
    # The numbers of the layout docstring.
    assert b.pos[2] == pytest.approx(0.75 + 0.20 + 0.10)
    assert g.pos[2] == pytest.approx(0.85)
    np.testing.assert_allclose(g.pos, lay.spool_center)
    assert c.pos[2] == pytest.approx(0.60 + 0.03 + 0.10)
    np.testing.assert_allclose(b.pos[:2], lay.spool_xy)
    np.testing.assert_allclose(c.pos[:2], lay.place_xy)
    np.testing.assert_allclose(a.pos, lay.start_tcp)
    # A carried spool's bottom at C: TCP - (height - grasp depth) = platform + clearance.
    assert c.pos[2] - (s.spool_height - s.grasp_depth) == pytest.approx(
        s.platform_z + s.place_clearance
    )
    for p in (a, b, g, c):
        np.testing.assert_allclose(p.rot, TOOL_DOWN)
        T = p.matrix()
        np.testing.assert_allclose(T[:3, 3], p.pos)
        np.testing.assert_allclose(T[3], [0, 0, 0, 1])
    np.testing.assert_allclose(TOOL_DOWN[:, 2], [0, 0, -1])
    np.testing.assert_allclose(TOOL_DOWN[:, 0], [1, 0, 0])
    assert np.linalg.det(TOOL_DOWN) == pytest.approx(1.0)


def test_straight_line_a_to_b_crosses_the_beam():
    hits = 0
    for seed in range(200):
        lay = sample_layout(np.random.default_rng(seed), 0)
        a, b = lay.start_pose().pos, lay.pregrasp_pose().pos
        hits += segment_hits_box(a, b, np.asarray(CELL.beam.lo), np.asarray(CELL.beam.hi))
    assert hits >= 0.9 * 200, hits


def test_segment_box_helper():
    lo, hi = np.zeros(3), np.ones(3)
    assert segment_hits_box(np.array([-1, 0.5, 0.5]), np.array([2, 0.5, 0.5]), lo, hi)
    assert not segment_hits_box(np.array([-1, 1.5, 0.5]), np.array([2, 1.5, 0.5]), lo, hi)
    assert not segment_hits_box(np.array([-1, 0.5, 0.5]), np.array([-0.1, 0.5, 0.5]), lo, hi)


def test_cell_boxes_and_regions_are_consistent():
    s = CELL
    # Region 1 and a spool around any of its points lie on the table; Region 2 on the platform.
    for x in s.region_1.lo[0], s.region_1.hi[0]:
        for y in s.region_1.lo[1], s.region_1.hi[1]:
            assert (
                s.table_top.lo[0] <= x - s.spool_radius and x + s.spool_radius <= s.table_top.hi[0]
            )
            assert (
                s.table_top.lo[1] <= y - s.spool_radius and y + s.spool_radius <= s.table_top.hi[1]
            )
    for k in range(2):
        assert s.platform.lo[k] <= s.region_2.lo[k] - s.spool_radius
        assert s.region_2.hi[k] + s.spool_radius <= s.platform.hi[k]
    # The beam lies above the spool tops and outside the spool's reach in y.
    assert s.beam.lo[2] > s.table_z + s.spool_height
    assert s.beam.lo[1] > s.region_1.hi[1] + s.spool_radius
    # Posts outside the table's x range.
    for post in s.beam_posts:
        assert post.hi[0] < s.table_top.lo[0] or post.lo[0] > s.table_top.hi[0]
    np.testing.assert_allclose(s.table_top.center, [0.25, -0.725, 0.73])
    np.testing.assert_allclose(s.table_top.half_size, [0.75, 0.475, 0.02])


def test_constants_agree_with_kinematics_module():
    np.testing.assert_array_equal(kin.ARM_BASE, L.ARM_BASE)
    assert kin.TOOL_LENGTH == L.TOOL_LENGTH
