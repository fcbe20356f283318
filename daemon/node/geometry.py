"""Pixels to the table plane: pinhole intrinsics (CameraInfo K, D) plus the camera pose.

The table is the plane z = 0 of the table frame. A pixel's ray leaves the camera centre along
``R @ K^-1 [u, v, 1]`` (R: camera optical frame -> table frame) and meets the plane where its z
reaches 0. Lens distortion (plumb_bob / rational_polynomial D) is removed first with OpenCV.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def rotation_from_rpy(rpy_rad) -> np.ndarray:
    """Rotation matrix ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (ROS fixed-axis roll, pitch, yaw).

    Parameters
    ----------
    rpy_rad : 3 floats, radians

    Returns
    -------
    (3, 3) float64
    """
    rpy = np.asarray(rpy_rad, dtype=np.float64).reshape(-1)
    if rpy.shape != (3,) or not np.all(np.isfinite(rpy)):
        raise ValueError(f"rpy_rad needs 3 finite angles, got {rpy_rad!r}")
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class TableProjector:
    """Projects image pixels of one camera onto the table plane.

    Attributes
    ----------
    k : (3, 3) float64 intrinsics (pixels)
    d : (n,) float64 distortion coefficients (may be empty or all zero)
    camera_in_table_m : (3,) float64 camera centre in the table frame
    rotation_table_from_camera : (3, 3) float64
    """

    k: np.ndarray
    d: np.ndarray
    camera_in_table_m: np.ndarray
    rotation_table_from_camera: np.ndarray

    @classmethod
    def from_pose(cls, k, *, xyz_m, rpy_rad, d=None) -> "TableProjector":
        k = np.asarray(k, dtype=np.float64)
        if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise ValueError(f"k must be a finite 3x3 matrix with positive focal lengths, got {k!r}")
        xyz = np.asarray(xyz_m, dtype=np.float64).reshape(-1)
        if xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
            raise ValueError(f"xyz_m needs 3 finite numbers, got {xyz_m!r}")
        d = np.zeros(0) if d is None else np.asarray(d, dtype=np.float64).reshape(-1)
        return cls(k=k, d=d, camera_in_table_m=xyz, rotation_table_from_camera=rotation_from_rpy(rpy_rad))

    def rays_in_table(self, points_px) -> np.ndarray:
        """Unit-free ray directions in the table frame, shape (N, 3), for pixels (N, 2) (x, y)."""
        pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        if self.d.size and np.any(self.d != 0):
            import cv2

            normalised = cv2.undistortPoints(pts.reshape(-1, 1, 2), self.k, self.d).reshape(-1, 2)
        else:
            normalised = (pts - self.k[:2, 2]) @ np.diag(1.0 / np.diag(self.k)[:2])
            # skew (k[0, 1]) is almost always 0, but honour it
            normalised[:, 0] -= self.k[0, 1] / self.k[0, 0] * normalised[:, 1]
        rays_cam = np.column_stack([normalised, np.ones(len(pts))])
        return rays_cam @ self.rotation_table_from_camera.T

    def pixel_to_table(self, points_px) -> np.ndarray:
        """Table-plane points (metres) for pixels.

        Parameters
        ----------
        points_px : (N, 2) float, pixel (x, y)

        Returns
        -------
        (N, 3) float64, points in the table frame with z = 0; NaN rows for pixels whose ray does
        not reach the table in front of the camera.
        """
        pts = np.asarray(points_px, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points_px must have shape (N, 2), got {pts.shape}")
        rays = self.rays_in_table(pts)
        c = self.camera_in_table_m
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -c[2] / rays[:, 2]
        out = c + t[:, None] * rays
        out[:, 2] = 0.0
        out[~(np.isfinite(t) & (t > 0))] = np.nan
        return out

    def px_per_mm_at(self, point_px) -> float:
        """Image scale on the table around one pixel: pixels per millimetre (mean of x and y)."""
        x, y = (float(v) for v in np.asarray(point_px, dtype=np.float64).reshape(2))
        p = self.pixel_to_table(np.array([[x, y], [x + 1.0, y], [x, y + 1.0]]))
        if not np.all(np.isfinite(p)):
            raise ValueError(f"pixel ({x}, {y}) does not see the table")
        step_mm = 0.5 * (np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[0])) * 1000.0
        return float(1.0 / step_mm)

    def px_per_mm(self) -> float:
        """Image scale at the table at the principal point."""
        return self.px_per_mm_at(self.k[:2, 2])
