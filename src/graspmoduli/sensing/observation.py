"""The :class:`Observation` value type and :func:`observe`, which senses an object by sight and touch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import trimesh

from graspmoduli._validation import as_points
from graspmoduli.errors import DegenerateInputError, InvalidArgumentError, InvalidPointsError
from graspmoduli.sensing.camera import DepthCamera
from graspmoduli.sensing.touch import ProbeTouch, TouchSensor, random_approach_rays

__all__ = ["Observation", "observe"]


@dataclass(frozen=True, eq=False)
class Observation:
    """Surface points of one object, from the camera (visual) and from touches (haptic), kept apart.

    All coordinates are world-frame metres, float64.

    Attributes:
        visual: ``(N, 3)`` depth-camera points (N may be 0 for a touch-only observation).
        haptic: ``(K, 3)`` contact points from touches.
        haptic_normals: ``(K, 3)`` outward unit normals at the contacts.
        T_world_camera: ``(4, 4)`` pose of the camera that produced ``visual``, or None.
    """

    visual: torch.Tensor
    haptic: torch.Tensor
    haptic_normals: torch.Tensor
    T_world_camera: np.ndarray | None = None

    def __post_init__(self) -> None:
        vis = _points_or_empty(self.visual, "visual")
        hap = _points_or_empty(self.haptic, "haptic")
        nrm = _points_or_empty(self.haptic_normals, "haptic_normals")
        if nrm.shape != hap.shape:
            raise InvalidPointsError(
                f"haptic_normals must have the shape of haptic {tuple(hap.shape)}; received {tuple(nrm.shape)}"
            )
        if nrm.shape[0]:
            n = torch.linalg.norm(nrm, dim=1)
            if bool(((n - 1).abs() > 1e-6).any()):
                raise InvalidPointsError(
                    f"haptic_normals must be unit vectors; norms range {float(n.min()):.6f}..{float(n.max()):.6f}"
                )
        object.__setattr__(self, "visual", vis)
        object.__setattr__(self, "haptic", hap)
        object.__setattr__(self, "haptic_normals", nrm)

    @classmethod
    def from_arrays(cls, visual, haptic=None, haptic_normals=None, T_world_camera=None) -> "Observation":
        """Build from array-likes; missing haptic data means no touches."""
        hap = np.zeros((0, 3)) if haptic is None else haptic
        if haptic_normals is None:
            if len(hap):
                raise InvalidPointsError("haptic points need haptic_normals of the same shape")
            haptic_normals = np.zeros((0, 3))
        return cls(torch.as_tensor(np.asarray(visual, dtype=float)), torch.as_tensor(np.asarray(hap, dtype=float)),
                   torch.as_tensor(np.asarray(haptic_normals, dtype=float)), T_world_camera)

    @property
    def points(self) -> torch.Tensor:
        """``(N + K, 3)`` visual then haptic points."""
        return torch.cat([self.visual, self.haptic], dim=0)

    @property
    def n_visual(self) -> int:
        return int(self.visual.shape[0])

    @property
    def n_haptic(self) -> int:
        return int(self.haptic.shape[0])

    def with_touches(self, points, normals) -> "Observation":
        """A new observation with ``(k, 3)`` more haptic points and their normals appended."""
        p = as_points(points, "points", min_count=0) if len(points) else torch.zeros(0, 3, dtype=torch.float64)
        n = as_points(normals, "normals", min_count=0) if len(normals) else torch.zeros(0, 3, dtype=torch.float64)
        return Observation(self.visual, torch.cat([self.haptic, p]), torch.cat([self.haptic_normals, n]),
                           self.T_world_camera)


def _points_or_empty(x, name: str) -> torch.Tensor:
    t = torch.as_tensor(np.asarray(x, dtype=float)) if not isinstance(x, torch.Tensor) else x
    if t.ndim == 2 and t.shape == (0, 3):
        return t.to(torch.float64)
    return as_points(t, name)


def observe(
    mesh: trimesh.Trimesh,
    *,
    camera: DepthCamera | None = None,
    n_visual: int = 200,
    touches: int = 0,
    sensor: TouchSensor | None = None,
    seed: int = 0,
    max_attempts_per_touch: int = 8,
) -> Observation:
    """Look at an object once and touch it ``touches`` times at random.

    A touch is one approach; with the probe it gives one contact, with a hand touch
    (:class:`~graspmoduli.hands.SDHTouch`) up to one per closing finger, all kept as haptic points.

    The camera defaults to a Kinect-like view from the front-right, above, aimed at the mesh's
    bounding-box centre from 0.6 m. Touches are aimed at the centre of the *visual* cloud's bounding box
    (what the robot knows), from random directions above the table, starting 3 visual radii away;
    approaches that miss are redrawn (at most ``max_attempts_per_touch`` draws per touch).

    Args:
        mesh: the object, world frame.
        camera: the depth camera (default: :meth:`DepthCamera.orbit` around the object).
        n_visual: subsample the depth cloud to this many points.
        touches: number of haptic contacts wanted.
        sensor: the touch sensor (default :class:`ProbeTouch`).
        seed: seeds the noise, subsampling and touch directions.

    Raises:
        DegenerateInputError: the camera sees nothing, or no touch could reach the object.
    """
    if touches < 0:
        raise InvalidArgumentError(f"touches must be >= 0; received {touches}")
    rng = np.random.default_rng(seed)
    cam = camera or DepthCamera.orbit(mesh.bounds.mean(axis=0))
    scan = cam.capture(mesh, n_points=n_visual, seed=rng)
    obs = Observation.from_arrays(scan.points, T_world_camera=scan.T_world_camera)
    if touches == 0:
        return obs
    sensor = sensor or ProbeTouch()
    lo, hi = scan.points.min(axis=0), scan.points.max(axis=0)
    center = (lo + hi) / 2
    radius = max(float(np.linalg.norm(scan.points - center, axis=1).max()), 1e-3)
    got_p, got_n = [], []
    done = attempts = 0
    while done < touches and attempts < max_attempts_per_touch * touches:
        o, d = random_approach_rays(center, 3 * radius, 1, seed=rng)
        res = sensor.touch(mesh, o, d)
        attempts += 1
        p, n = res.contacts  # a hand touch may give one contact per finger
        if len(p):
            done += 1
            got_p.extend(p)
            got_n.extend(n)
    if done < touches:
        raise DegenerateInputError(f"only {done} of {touches} touches reached the object in {attempts} attempts")
    return obs.with_touches(np.array(got_p), np.array(got_n))
