"""The cell's three Kinect-like RGB-D cameras: placement, pinhole model, depth-sensor model.

Pure NumPy; ``simulation.py`` renders with these numbers and ``assets/cameras.xml`` repeats
the placements (the tests check that the compiled model matches ``CAMERAS``).

Pinhole convention
    Square pixels; ``fovy`` is the vertical field of view, as in MuJoCo. Pixel (row v,
    column u), counted from the top-left, has its centre at image coordinates (u, v) with
    ``cx = (W - 1) / 2`` and ``cy = (H - 1) / 2``; a point (X, Y, Z) in the optical frame
    (x right, y down, z forward) projects to ``u = fx X / Z + cx``, ``v = fy Y / Z + cy``.
    MuJoCo's camera frame is x right, y up, looking along -z, so optical = (x, -y, -z).
Depth
    Depth is metric z-depth (distance along the optical axis), what a Kinect reports. Pixels
    outside the Kinect's range [0.5, 4.5] m read 0, like a Kinect's invalid pixels.
Kinect v1
    57 x 43 deg field of view at 640 x 480. With square pixels and fovy = 43 deg the
    horizontal field at 4:3 is 55.4 deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cfrs.envs.kinematics import quat_from_matrix, rot_x, rot_y, rot_z

__all__ = [
    "CAMERAS",
    "KINECT_FOVY",
    "KINECT_RANGE",
    "CameraSpec",
    "Intrinsics",
    "intrinsics",
    "jittered_poses",
    "kinect_depth",
    "look_at_xyaxes",
    "pixel_rays",
]

#: Vertical field of view of the Kinect v1 depth and colour cameras (deg).
KINECT_FOVY = 43.0
#: Range of valid Kinect depth readings (m).
KINECT_RANGE = (0.5, 4.5)


@dataclass(frozen=True)
class CameraSpec:
    """A fixed camera looking from ``pos`` at ``target`` with the world's +z up in the image."""

    name: str
    """MJCF camera name."""
    pos: tuple[float, float, float]
    """Optical centre in the world (m)."""
    target: tuple[float, float, float]
    """Point on the optical axis (m)."""
    fovy: float = KINECT_FOVY
    """Vertical field of view (deg)."""


#: The three cameras: front-high, right (over the table), left (over the platform).
CAMERAS: tuple[CameraSpec, ...] = (
    CameraSpec("kinect_0", (2.65, -0.15, 2.15), (0.05, -0.15, 0.80)),
    CameraSpec("kinect_1", (0.45, -2.90, 2.20), (0.15, -0.45, 0.95)),
    CameraSpec("kinect_2", (0.40, 2.60, 2.05), (0.10, 0.25, 0.92)),
)


class Intrinsics(NamedTuple):
    """Pinhole intrinsics in pixels (see the module docstring for the convention)."""

    fx: float
    fy: float
    cx: float
    cy: float

    def matrix(self) -> np.ndarray:
        """The 3 x 3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def intrinsics(width: int, height: int, fovy: float = KINECT_FOVY) -> Intrinsics:
    """fx, fy, cx, cy of a ``width`` x ``height`` image with vertical field of view ``fovy``
    (deg) and square pixels."""
    f = 0.5 * height / math.tan(math.radians(fovy) / 2)
    return Intrinsics(f, f, (width - 1) / 2, (height - 1) / 2)


def look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MuJoCo ``xyaxes`` (camera x and y axes in the world, shape (6,)) of a camera at
    ``pos`` looking at ``target`` with the world's +z up in the image."""
    f = np.asarray(target, dtype=float) - np.asarray(pos, dtype=float)
    f /= np.linalg.norm(f)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    return np.concatenate([right, up])


def pixel_rays(width: int, height: int, fovy: float = KINECT_FOVY) -> np.ndarray:
    """Ray through every pixel centre in MuJoCo's camera frame, shape (H, W, 3), scaled so
    that the forward component is 1 (the ray parameter of a hit is its z-depth)."""
    k = intrinsics(width, height, fovy)
    u = (np.arange(width) - k.cx) / k.fx
    v = (np.arange(height) - k.cy) / k.fy
    rays = np.empty((height, width, 3))
    rays[..., 0] = u[None, :]
    rays[..., 1] = -v[:, None]
    rays[..., 2] = -1.0
    return rays


def kinect_depth(
    depth: np.ndarray,
    rng: np.random.Generator | None = None,
    *,
    sigma_coeff: float = 1.5e-3,
    missing: float = 0.02,
    depth_range: tuple[float, float] = KINECT_RANGE,
) -> np.ndarray:
    """A Kinect's reading of the true z-depth ``depth`` (m, any shape), as float32.

    Without ``rng``: the true depth with pixels outside ``depth_range`` set to 0. With
    ``rng``: Gaussian noise of standard deviation ``sigma_coeff * z**2`` (the Kinect v1's
    quadratic growth of depth error, about 6 mm at 2 m) is added first and a fraction
    ``missing`` of the pixels, chosen at random, read 0 (lost returns).
    """
    z = np.asarray(depth, dtype=np.float32)
    if rng is not None:
        z = z + (rng.standard_normal(z.shape) * (sigma_coeff * z * z)).astype(np.float32)
    lo, hi = depth_range
    invalid = (z < lo) | (z > hi)
    if rng is not None and missing > 0.0:
        invalid |= rng.random(z.shape) < missing
    out = np.array(z, dtype=np.float32, copy=True)
    out[invalid] = 0.0
    return out


def jittered_poses(
    rng: np.random.Generator,
    pos: np.ndarray,
    quat: np.ndarray,
    shift: float,
    angle_deg: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera poses as a mounted camera sits after a knock or a rough re-calibration.

    Each camera (rows of ``pos`` (n, 3) and MuJoCo ``quat`` (n, 4), w first) moves by a
    uniform offset in [-shift, shift] m along each world axis and turns by three uniform
    angles in [-angle_deg, angle_deg] about its own x, y and z axes (applied in that order),
    the "+-2 cm / +-2 deg" of a camera-pose robustness test. Returns new arrays.
    """
    pos = np.asarray(pos, dtype=float)
    quat = np.asarray(quat, dtype=float)
    n = len(pos)
    offsets = rng.uniform(-shift, shift, (n, 3))
    angles = np.radians(rng.uniform(-angle_deg, angle_deg, (n, 3)))
    turns = rot_x(angles[:, 0]) @ rot_y(angles[:, 1]) @ rot_z(angles[:, 2])
    new_quat = np.empty_like(quat)
    for k in range(n):
        q = _quat_mul(quat[k], quat_from_matrix(turns[k]))  # right: about the camera's axes
        new_quat[k] = q / np.linalg.norm(q)
    return pos + offsets, new_quat


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (w, x, y, z) quaternions (MuJoCo's convention)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )
