"""Pixel -> table projection: hand-computed golden values and invariances."""

import math

import numpy as np
import pytest

from daemon.node.geometry import TableProjector, rotation_from_rpy

K = np.array([[1000.0, 0.0, 320.0], [0.0, 1000.0, 240.0], [0.0, 0.0, 1.0]])


def down(height_m=1.0, **kw):
    return TableProjector.from_pose(K, xyz_m=(0.0, 0.0, height_m), rpy_rad=(math.pi, 0.0, 0.0), **kw)


def test_principal_point_lands_below_the_camera():
    p = down().pixel_to_table(np.array([[320.0, 240.0]]))
    np.testing.assert_allclose(p, [[0.0, 0.0, 0.0]], atol=1e-12)


def test_straight_down_axes_follow_the_convention():
    # 100 px right at f = 1000 px from 1 m: 0.1 m along table +x; 100 px down: table -y
    p = down().pixel_to_table(np.array([[420.0, 240.0], [320.0, 340.0]]))
    np.testing.assert_allclose(p, [[0.1, 0.0, 0.0], [0.0, -0.1, 0.0]], atol=1e-12)


def test_px_per_mm_is_focal_over_height():
    assert down(1.0).px_per_mm() == pytest.approx(1.0)
    assert down(0.5).px_per_mm() == pytest.approx(2.0)


def test_height_scales_distances_linearly():
    pts = np.array([[100.0, 50.0], [600.0, 400.0]])
    np.testing.assert_allclose(down(2.0).pixel_to_table(pts), 2.0 * down(1.0).pixel_to_table(pts), atol=1e-12)


def test_camera_translation_shifts_points():
    moved = TableProjector.from_pose(K, xyz_m=(0.3, -0.2, 1.0), rpy_rad=(math.pi, 0.0, 0.0))
    pts = np.array([[100.0, 50.0], [600.0, 400.0]])
    np.testing.assert_allclose(moved.pixel_to_table(pts), down().pixel_to_table(pts) + [0.3, -0.2, 0.0], atol=1e-12)


def test_tilted_camera_golden_point():
    # roll 3pi/4 tilts the camera 45 deg from straight down: the optical axis in the table frame is
    # Rx(3pi/4) @ (0, 0, 1) = (0, -0.7071, -0.7071), which meets the table 1 m along -y
    proj = TableProjector.from_pose(K, xyz_m=(0.0, 0.0, 1.0), rpy_rad=(3 * math.pi / 4, 0.0, 0.0))
    p = proj.pixel_to_table(np.array([[320.0, 240.0]]))
    np.testing.assert_allclose(p, [[0.0, -1.0, 0.0]], atol=1e-12)


def test_rays_that_miss_the_table_are_nan():
    # roll pi/2: looks horizontally along table -y, image down is table up
    proj = TableProjector.from_pose(K, xyz_m=(0.0, 0.0, 1.0), rpy_rad=(math.pi / 2, 0.0, 0.0))
    p = proj.pixel_to_table(np.array([[320.0, 479.0], [320.0, 0.0]]))
    assert np.all(np.isnan(p[0]))  # below the image centre: the ray rises
    assert np.all(np.isfinite(p[1]))  # above it: the ray falls to the table, in front (y < 0)
    assert p[1, 1] < 0


def test_rotation_is_orthonormal_and_matches_ros_order():
    r = rotation_from_rpy((0.3, -0.4, 1.1))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    yaw_only = rotation_from_rpy((0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(yaw_only @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_distortion_is_removed():
    d = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
    import cv2

    # distort a known normalised point, then project it back: it must land where the ideal one does
    ideal = np.array([[[0.2, -0.1, 1.0]]])
    img, _ = cv2.projectPoints(ideal, np.zeros(3), np.zeros(3), K, d)
    p_dist = down(d=d).pixel_to_table(img.reshape(1, 2))
    p_ideal = down().pixel_to_table(np.array([[320.0 + 200.0, 240.0 - 100.0]]))
    np.testing.assert_allclose(p_dist, p_ideal, atol=1e-6)


@pytest.mark.parametrize("bad", [np.eye(2), np.array([[0.0, 0, 1], [0, 1, 1], [0, 0, 1]])])
def test_bad_intrinsics_are_refused(bad):
    with pytest.raises(ValueError, match="k must be"):
        TableProjector.from_pose(bad, xyz_m=(0, 0, 1), rpy_rad=(math.pi, 0, 0))


def test_bad_points_shape_is_refused():
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        down().pixel_to_table(np.zeros((3, 3)))
