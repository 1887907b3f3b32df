"""A single-view depth camera (pinhole, Kinect-like) that ray casts against a mesh.

Camera frame convention (OpenCV): +z looks forward along the optical axis, +x to the right in the
image, +y down. ``T_world_camera`` maps camera to world: ``p_world = T_world_camera @ p_camera``.

Depth noise follows the axial model measured for the Kinect by Nguyen, Izadi & Lovell (3DIMPVT 2012):
``sigma_z(z) = 0.0012 + 0.0019 * (z - 0.4)^2`` metres, applied along each pixel's ray.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import trimesh

from graspmoduli._validation import as_positive_float
from graspmoduli.errors import DegenerateInputError, InvalidArgumentError

__all__ = ["CameraIntrinsics", "DepthCamera", "DepthScan", "kinect_depth_sigma", "look_at"]


def kinect_depth_sigma(z: np.ndarray) -> np.ndarray:
    """Axial depth noise standard deviation (metres) at depth ``z`` (metres), Nguyen et al. 2012."""
    z = np.asarray(z, dtype=float)
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels. Defaults: Kinect v1 depth camera at 640 x 480.

    Attributes:
        width, height: image size in pixels.
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels.
    """

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5

    def __post_init__(self) -> None:
        for k in ("width", "height"):
            v = getattr(self, k)
            if int(v) != v or v < 2:
                raise InvalidArgumentError(f"{k} must be an integer >= 2; received {v!r}")
        for k in ("fx", "fy"):
            as_positive_float(getattr(self, k), k)

    def at_resolution(self, width: int, height: int) -> "CameraIntrinsics":
        """The same field of view at another resolution (focal lengths and centre scaled)."""
        sx, sy = width / self.width, height / self.height
        return CameraIntrinsics(width=int(width), height=int(height), fx=self.fx * sx, fy=self.fy * sy,
                                cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``(4, 4)`` ``T_world_camera`` of an OpenCV camera at ``eye`` looking at ``target``.

    Raises:
        DegenerateInputError: ``eye == target`` or the view direction is parallel to ``up``.
    """
    eye, target, up = (np.asarray(a, dtype=float) for a in (eye, target, up))
    z = target - eye
    n = np.linalg.norm(z)
    if n < 1e-12:
        raise DegenerateInputError(f"camera eye and target coincide at {eye.tolist()}")
    z /= n
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise DegenerateInputError(f"view direction {z.tolist()} is parallel to up {up.tolist()}; choose another up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


@dataclass(frozen=True, eq=False)
class DepthScan:
    """What one depth image gives.

    Attributes:
        points: ``(N, 3)`` world points (metres) after noise and subsampling.
        depth: ``(H, W)`` depth image in metres (noise included, before subsampling); 0 where no return.
        T_world_camera: ``(4, 4)`` camera pose.
        n_valid: pixels with a return before subsampling.
    """

    points: np.ndarray
    depth: np.ndarray
    T_world_camera: np.ndarray
    n_valid: int

    @property
    def camera_position(self) -> np.ndarray:
        """``(3,)`` optical centre in the world frame."""
        return self.T_world_camera[:3, 3].copy()


@dataclass(frozen=True)
class DepthCamera:
    """A depth camera with a fixed pose.

    Attributes:
        T_world_camera: ``(4, 4)`` camera-to-world pose (see :func:`look_at`).
        intrinsics: pinhole intrinsics; default Kinect v1 at 320 x 240 (the 640 x 480 field of view).
        noise: apply the Kinect axial depth noise.
        z_range: (near, far) valid depth in metres (Kinect: 0.4–4.0 m); returns outside are dropped.
    """

    T_world_camera: np.ndarray = field(default_factory=lambda: look_at((0.45, -0.3, 0.4), (0.0, 0.0, 0.08)))
    intrinsics: CameraIntrinsics = field(default_factory=lambda: CameraIntrinsics().at_resolution(320, 240))
    noise: bool = True
    z_range: tuple[float, float] = (0.4, 4.0)

    def __post_init__(self) -> None:
        T = np.asarray(self.T_world_camera, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidArgumentError(f"T_world_camera must be a finite (4, 4) matrix; received shape {T.shape}")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InvalidArgumentError("T_world_camera's rotation block is not a proper rotation")
        object.__setattr__(self, "T_world_camera", T)

    @classmethod
    def orbit(cls, target: np.ndarray, *, distance: float = 0.6, azimuth_deg: float = -35.0,
              elevation_deg: float = 35.0, **kwargs) -> "DepthCamera":
        """A camera at ``distance`` from ``target`` at the given azimuth (from +x, about z) and elevation."""
        target = np.asarray(target, dtype=float)
        az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
        eye = target + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        return cls(T_world_camera=look_at(eye, target), **kwargs)

    def with_resolution(self, width: int, height: int) -> "DepthCamera":
        """The same camera at another image resolution."""
        return replace(self, intrinsics=self.intrinsics.at_resolution(width, height))

    def capture(self, mesh: trimesh.Trimesh, *, n_points: int | None = 200,
                seed: int | np.random.Generator | None = 0) -> DepthScan:
        """Render a depth image of ``mesh`` and return its points in the world frame.

        Only the side of the mesh facing the camera is seen (first hit along each pixel ray).

        Args:
            mesh: the object, world frame.
            n_points: subsample the valid returns to this many points uniformly at random without
                replacement; ``None`` keeps all.
            seed: seed or generator for noise and subsampling.

        Raises:
            DegenerateInputError: the object is not in view (no pixel returns).
        """
        rng = np.random.default_rng(seed)
        K = self.intrinsics
        R, t = self.T_world_camera[:3, :3], self.T_world_camera[:3, 3]
        # only cast rays in the pixel rectangle the mesh's bounding box projects into
        corners = trimesh.bounds.corners(mesh.bounds)
        pc = (corners - t) @ R  # camera coordinates
        depth = np.zeros((K.height, K.width))
        if (pc[:, 2] <= 1e-6).all():
            raise DegenerateInputError("the object is behind the camera: no pixel can see it")
        pz = np.clip(pc[:, 2], 1e-6, None)
        u = K.fx * pc[:, 0] / pz + K.cx
        v = K.fy * pc[:, 1] / pz + K.cy
        u0, u1 = int(np.clip(np.floor(u.min()), 0, K.width - 1)), int(np.clip(np.ceil(u.max()), 0, K.width - 1))
        v0, v1 = int(np.clip(np.floor(v.min()), 0, K.height - 1)), int(np.clip(np.ceil(v.max()), 0, K.height - 1))
        uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
        uu, vv = uu.ravel(), vv.ravel()
        d_cam = np.column_stack([(uu - K.cx) / K.fx, (vv - K.cy) / K.fy, np.ones(uu.size)])  # z = 1 rays
        d_world = d_cam @ R.T
        d_unit = d_world / np.linalg.norm(d_world, axis=1, keepdims=True)
        origins = np.broadcast_to(t, d_unit.shape).copy()
        locs, ray_idx, _ = mesh.ray.intersects_location(origins, d_unit, multiple_hits=False)
        if len(ray_idx) == 0:
            raise DegenerateInputError("the object is not in the camera's view: no pixel returned a depth")
        z = (locs - t) @ R[:, 2]  # depth along the optical axis
        if self.noise:
            z = z + rng.normal(0.0, kinect_depth_sigma(z))
        ok = (z >= self.z_range[0]) & (z <= self.z_range[1])
        ray_idx, z = ray_idx[ok], z[ok]
        if ray_idx.size == 0:
            raise DegenerateInputError(
                f"every return lies outside the valid depth range {self.z_range} m; move the camera"
            )
        depth[vv[ray_idx], uu[ray_idx]] = z
        pts = t + d_world[ray_idx] * z[:, None]
        n_valid = pts.shape[0]
        if n_points is not None:
            if int(n_points) < 1:
                raise InvalidArgumentError(f"n_points must be >= 1 or None; received {n_points}")
            if n_valid > n_points:
                pts = pts[np.sort(rng.choice(n_valid, size=int(n_points), replace=False))]
        return DepthScan(points=pts, depth=depth, T_world_camera=self.T_world_camera.copy(), n_valid=n_valid)
