"""One exploration episode: a depth view, a GP, D candidate touches, touches that update the GP.

**Candidates.** D fixed approach directions u_k (a golden-spiral cap of the unit sphere above
``min_elevation_deg`` = −10°, world frame) around c, the centre of the visual cloud's bounding box
(what the robot knows). For each k the candidate point p_k is where the ray from outside towards c,
``c + s·u_k`` with s decreasing from the model cube's edge, first crosses the GP mean's zero level
(linear interpolation between the 48 samples around the first sign change); n_k = ∇m/|∇m| there, the
outward GP normal; v_k the posterior variance of the latent f at p_k. If the mean never crosses zero
on the ray the candidate is a *miss*: p_k is the sample with the smallest |m|.

**A touch at candidate k** approaches p_k along −n_k from ``standoff`` (default 3 cloud radii) away:
the probe (:class:`~graspmoduli.sensing.ProbeTouch`) records the first contact with the true mesh; the
SDH (:class:`~graspmoduli.hands.SDHTouch`) closes its fingers there and records every pad contact.
Contacts enter the GP by a rank-k Cholesky update (no refit); a contact outside the model cube, or no
contact, leaves the GP as it was.

**Shape error.** :meth:`TouchExplorer.chamfer` is the evaluation metric (mean L2 Chamfer, both
directions, mm, of the 0-level set at ``chamfer_resolution`` against the true mesh). Training uses
:meth:`TouchExplorer.proxy_error` (cheap, privileged): with 400 points x_i sampled on the true surface
and 400 points y_j uniform in the true mesh's bounding box enlarged by 20 %,

    e = mean_i min(|m(x_i)| / |∇m(x_i)|, 30 mm)  +  20 mm · mean_j [sign m(y_j) ≠ sign sdf(y_j)],

the first term a first-order distance from the true surface to the GP's surface (the completeness half
of Chamfer), the second the fraction of space the GP puts on the wrong side (what catches surface
blobs away from the object). :meth:`TouchExplorer.variance_error` is the label-free alternative: the
mean posterior variance over the D candidate points.

**Observation.** :meth:`TouchExplorer.observation_vector` is the ``(4·D + 2,)`` float32 vector that the
environment (:mod:`graspmoduli.envs.haptic`) returns and a learned strategy reads: for each candidate k,
in direction order, ``[|p_k − c| / s_max, log10(v_k) / 2, n_k · u_k, exp(−d_k / 1 cm)]`` (d_k the
distance from p_k to the nearest contact so far; 0 before the first), then ``[touches left / touches,
misses / touches]`` for the episode's budget of ``touches``; clipped to [−5, 5]. For the grasp task
(``observation_vector("grasp")``, the explorer aimed at a grasp by :meth:`TouchExplorer.aim`) each candidate has
two more: ``[g_k / max_j g_j, exp(−d'_k / 2 cm)]``, g_k the posterior variance its touch removes at the grasp's
points (:meth:`TouchExplorer.grasp_gain`; −1 for a candidate touched already) and d'_k the distance from p_k to
the grasp's nearest contact.

**Episodes.** :func:`start_episode` draws an object and pose from an
:class:`~graspmoduli.exploration.ObjectSet` with a numpy Generator, then the episode seed, and builds the
explorer: the environment's ``reset`` and :func:`~graspmoduli.exploration.evaluate.evaluate_strategies`
both start their episodes with it.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
import trimesh

from graspmoduli.errors import EmptyLevelSetError, InvalidArgumentError
from graspmoduli.objects import ObjectModel
from graspmoduli.sensing import ProbeTouch, observe
from graspmoduli.surfaces.gp import GPImplicitSurface, fibonacci_sphere
from graspmoduli.surfaces.level_sets import extract_level_set
from graspmoduli.surfaces.metrics import shape_metrics

if TYPE_CHECKING:
    from graspmoduli.exploration.object_sets import ObjectSet

__all__ = [
    "OBSERVATION_CLIP",
    "PER_CANDIDATE",
    "TASKS",
    "Candidates",
    "TouchExplorer",
    "candidate_directions",
    "observation_size",
    "start_episode",
]

OBSERVATION_CLIP = 5.0
"""Bound of every entry of :meth:`TouchExplorer.observation_vector`: values lie in [−5, 5]."""

_RAY_SAMPLES = 48
_PROXY_CLIP = 0.03
_SIGN_WEIGHT = 0.02


def candidate_directions(n: int, min_elevation_deg: float = -10.0) -> np.ndarray:
    """``(n, 3)`` unit vectors, a golden spiral on the sphere cap above ``min_elevation_deg`` (equal area)."""
    if int(n) != n or n < 1:
        raise InvalidArgumentError(f"n_directions must be a positive integer; received {n!r}")
    return fibonacci_sphere(int(n), z_min=math.sin(math.radians(min_elevation_deg))).numpy()


TASKS = ("shape", "grasp")
"""What an episode's touches serve: the whole shape, or the grasp the explorer is aimed at (:meth:`TouchExplorer.aim`)."""

PER_CANDIDATE = {"shape": 4, "grasp": 6}
"""Features per candidate in :meth:`TouchExplorer.observation_vector` for each task."""


def observation_size(n_directions: int, task: str = "shape") -> int:
    """Length F·D + 2 of :meth:`TouchExplorer.observation_vector` for D = ``n_directions`` candidates (F = 4 for
    the shape task, 6 for the grasp task)."""
    if task not in PER_CANDIDATE:
        raise InvalidArgumentError(f"task must be one of {', '.join(TASKS)}; received {task!r}")
    return PER_CANDIDATE[task] * int(n_directions) + 2


@dataclass(frozen=True)
class Candidates:
    """The D candidate touches for the current GP (world frame, metres)."""

    points: np.ndarray  # (D, 3) p_k
    normals: np.ndarray  # (D, 3) n_k
    variance: np.ndarray  # (D,) v_k
    radius: np.ndarray  # (D,) |p_k - c|
    hit: np.ndarray  # (D,) bool: the mean crosses zero on the ray


class TouchExplorer:
    """State of one exploration episode on one object (module docstring).

    Args:
        obj: the object (true mesh, world frame).
        n_directions: D, the number of candidate touches.
        sensor: ``"probe"`` or a hand name (``"sdh"``: that hand closes its fingers,
            :func:`graspmoduli.hands.load_touch_sensor`).
        n_visual: depth points after subsampling.
        kernel: GP kernel name.
        seed: seeds the depth noise and subsampling, and the proxy's samples.
        chamfer_resolution: marching-cubes grid for :meth:`chamfer`.
        touches: the episode's budget of touches, for the touches-left and misses features of
            :meth:`observation_vector` (:meth:`touch` itself does not stop at it).

    Raises:
        InvalidArgumentError: an unknown ``sensor``, or ``touches`` not a positive integer.
    """

    def __init__(self, obj: ObjectModel, *, n_directions: int = 48, sensor: str = "probe", n_visual: int = 200,
                 kernel: str = "thin_plate", seed: int = 0, chamfer_resolution: int = 40, touches: int = 10) -> None:
        from graspmoduli.hands.registry import HANDS

        if sensor != "probe" and sensor not in HANDS:
            raise InvalidArgumentError(f"sensor must be 'probe' or a hand ({', '.join(sorted(HANDS))}); "
                                       f"received {sensor!r}")
        if isinstance(touches, bool) or not isinstance(touches, (int, np.integer)) or touches < 1:
            raise InvalidArgumentError(f"touches must be a positive integer; received {touches!r}")
        self.obj = obj
        self.touches = int(touches)
        self.sensor = sensor
        self.chamfer_resolution = int(chamfer_resolution)
        self.observation = observe(obj.mesh, n_visual=n_visual, touches=0, seed=seed)
        self.gp = GPImplicitSurface(self.observation, kernel=kernel)
        vis = self.observation.visual.numpy()
        lo, hi = vis.min(axis=0), vis.max(axis=0)
        self.center = (lo + hi) / 2
        self.cloud_radius = max(float(np.linalg.norm(vis - self.center, axis=1).max()), 1e-3)
        self.standoff = 3.0 * self.cloud_radius
        self.directions = candidate_directions(n_directions)
        # rays stay inside the model cube: its inscribed radius is L/2 / scale
        s_max = 0.97 * (self.gp.frame.side / 2) / self.gp.frame.scale
        self._s = np.linspace(s_max, 0.0, _RAY_SAMPLES)
        rng = np.random.default_rng([seed, 7])
        self._surf = trimesh.sample.sample_surface(obj.mesh, 400, seed=int(rng.integers(2**31)))[0]
        b = obj.mesh.bounds
        mid, half = b.mean(axis=0), 0.6 * (b[1] - b[0])
        self._vol = rng.uniform(mid - half, mid + half, size=(400, 3))
        self._inside = obj.mesh.contains(self._vol)
        self.haptic: list[np.ndarray] = []
        self.haptic_normals: list[np.ndarray] = []
        self.touched: list[int] = []
        self.misses = 0
        self._cand: Candidates | None = None
        # the grasp the touches serve, set by aim(): its points, their weights, how many are contacts, the truth
        self.targets: np.ndarray | None = None
        self.target_weights: np.ndarray | None = None
        self.n_contacts = 0
        self.target_truth: np.ndarray | None = None

    @property
    def n_directions(self) -> int:
        """D, the number of candidate touches (the valid indices of :meth:`touch` are 0 … D − 1)."""
        return len(self.directions)

    @property
    def ray_length(self) -> float:
        """Length s_max of the candidate rays from the centre (metres; inside the model cube)."""
        return float(self._s[0])

    # ------------------------------------------------------------------ candidates
    def candidates(self) -> Candidates:
        """The D candidates for the current GP (cached until the next touch)."""
        if self._cand is None:
            self._cand = self._compute_candidates()
        return self._cand

    def _compute_candidates(self) -> Candidates:
        D, S = len(self.directions), len(self._s)
        pts = self.center[None, None, :] + self._s[None, :, None] * self.directions[:, None, :]  # (D, S, 3)
        m = self.gp.mean(torch.from_numpy(pts.reshape(-1, 3))).numpy().reshape(D, S)
        neg = m < 0
        hit = neg.any(axis=1)
        j = np.argmax(neg, axis=1)  # first sample inside, coming from outside
        rows = np.arange(D)
        jp = np.maximum(j - 1, 0)
        a, b = m[rows, jp], m[rows, j]
        with np.errstate(divide="ignore", invalid="ignore"):
            w = a / (a - b)  # linear interpolation between the last outside and the first inside sample
        s = np.where(j == 0, self._s[0], self._s[jp] + w * (self._s[j] - self._s[jp]))
        s = np.where(hit, s, self._s[np.argmin(np.abs(m), axis=1)])  # a miss: the sample nearest zero
        p = self.center + s[:, None] * self.directions
        r = self.gp.predict(torch.from_numpy(p), mean=False, variance=True, gradient=True)
        g = r["gradient"].numpy()
        norm = np.linalg.norm(g, axis=1, keepdims=True)
        n = np.where(norm > 1e-12, g / np.maximum(norm, 1e-12), self.directions)
        return Candidates(points=p, normals=n, variance=r["variance"].numpy(), radius=s, hit=hit)

    def observation_vector(self, task: str = "shape") -> np.ndarray:
        """``(F·D + 2,)`` float32: the per-candidate features and the two budget features (module
        docstring), clipped to ±:data:`OBSERVATION_CLIP`; what the environment returns as its observation.

        ``task="grasp"`` (the explorer aimed at a grasp, :meth:`aim`) adds two features per candidate after the
        four: its touch's variance reduction at the grasp's points over the largest one (:meth:`grasp_gain`),
        and ``exp(−d / 2 cm)`` for the distance d from p_k to the grasp's nearest contact."""
        if task not in PER_CANDIDATE:
            raise InvalidArgumentError(f"task must be one of {', '.join(TASKS)}; received {task!r}")
        c = self.candidates()
        if self.haptic:
            h = np.asarray(self.haptic)  # (H, 3)
            d = np.linalg.norm(c.points[:, None, :] - h[None], axis=-1).min(axis=1)  # (D,)
            near = np.exp(-d / 0.01)
        else:
            near = np.zeros(len(c.points))
        cols = [c.radius / self.ray_length, np.log10(np.maximum(c.variance, 1e-12)) / 2,
                np.einsum("ij,ij->i", c.normals, self.directions), near]
        if task == "grasp":
            gain = self.grasp_gain()
            fresh = np.isfinite(gain)
            top = gain[fresh].max() if fresh.any() else 0.0
            contacts = self._aim_points()[: self.n_contacts]
            dc = np.linalg.norm(c.points[:, None, :] - contacts[None], axis=-1).min(axis=1)
            cols += [np.where(fresh, gain / top if top > 0 else 0.0, -1.0), np.exp(-dc / 0.02)]
        feats = np.stack(cols, axis=1).ravel()  # (F·D,)
        extra = [(self.touches - len(self.touched)) / self.touches, self.misses / self.touches]
        return np.clip(np.concatenate([feats, extra]), -OBSERVATION_CLIP, OBSERVATION_CLIP).astype(np.float32)

    # ------------------------------------------------------------------ aimed at a grasp
    def aim(self, contacts: np.ndarray, near: np.ndarray | None = None, truth: np.ndarray | None = None) -> None:
        """Aim the touches at a grasp: its ``contacts`` ``(K, 3)`` (weight 1) and the hand's collision samples
        ``near`` the surface ``(M, 3)`` (weight 0.1), world frame; ``truth`` ``(K, 3)``, the real surface points
        nearest the contacts, is privileged (the grasp oracle's and the grasp task's reward only)."""
        contacts = np.asarray(contacts, dtype=float).reshape(-1, 3)
        near = np.zeros((0, 3)) if near is None else np.asarray(near, dtype=float).reshape(-1, 3)
        if not len(contacts):
            raise InvalidArgumentError("aim needs at least one contact of the grasp")
        if truth is not None and np.shape(truth) != contacts.shape:
            raise InvalidArgumentError(f"truth must be one real surface point per contact, {contacts.shape}; received "
                                       f"{np.shape(truth)}")
        self.targets = np.concatenate([contacts, near])
        self.target_weights = np.concatenate([np.ones(len(contacts)), np.full(len(near), 0.1)])
        self.n_contacts = len(contacts)
        self.target_truth = None if truth is None else np.asarray(truth, dtype=float).reshape(-1, 3)

    def _aim_points(self) -> np.ndarray:
        x = self.targets
        if x is None or not len(x):
            raise InvalidArgumentError("a grasp-targeted touch rule needs the explorer's targets: aim it at a grasp "
                                       "first (TouchExplorer.aim)")
        return x

    def grasp_gain(self) -> np.ndarray:
        """``(D,)`` the posterior variance each candidate's touch removes at the grasp's points (weighted sum over
        :meth:`aim`'s targets): ``cov(x, p_k)² / (v(p_k) + σ²)``, the rank-1 update of the GP, exact for one noisy
        point; no ground truth. Candidates already touched score −inf."""
        x = self._aim_points()
        c = self.candidates()
        _, cov = self.gp.posterior_covariance(torch.from_numpy(np.concatenate([x, c.points])))
        M = x.shape[0]
        cross, vp = cov[:M, M:].numpy(), np.diagonal(cov.numpy())[M:]
        w = np.asarray(self.target_weights, dtype=float)
        gain = (w[:, None] * cross**2).sum(0) / (vp + self.gp.noise)
        gain[np.asarray(self.touched, dtype=int)] = -np.inf  # a touch already made teaches little more
        return gain

    def grasp_error(self, gp: GPImplicitSurface | None = None) -> float:
        """Privileged: the mean first-order distance ``|m(y)| / |∇m(y)|`` (metres) of the current GP's (or ``gp``'s)
        surface at the real surface points ``y`` nearest the grasp's contacts (:meth:`aim`'s ``truth``), each at most
        30 mm as in :meth:`proxy_error` — how far the estimate is from the real object where the grasp will touch
        it."""
        truth = self.target_truth
        if truth is None:
            raise InvalidArgumentError("the grasp error needs the explorer's target_truth (the real surface points "
                                       "nearest the grasp's contacts; aim(..., truth=...))")
        f, g = (gp or self.gp).value_and_gradient(torch.from_numpy(truth))
        return float((f.abs() / g.norm(dim=-1).clamp_min(1e-12)).clamp_max(_PROXY_CLIP).mean())

    # ------------------------------------------------------------------ touching
    def touch(self, k: int) -> dict:
        """Execute candidate k; returns ``{"hit", "contacts" (C, 3), "added"}`` and updates the GP."""
        D = len(self.directions)
        if not (isinstance(k, (int, np.integer)) and 0 <= int(k) < D):
            raise InvalidArgumentError(f"candidate index must be an integer in [0, {D}); received {k!r}")
        c = self.candidates()
        pts, nrm = self._sense(c.points[int(k)], c.normals[int(k)])
        added = 0
        if len(pts):
            ok = self._in_cube(pts)
            if ok.any():
                self.gp.add_observations(torch.from_numpy(pts[ok]))
                added = int(ok.sum())
                self.haptic.extend(pts[ok])
                self.haptic_normals.extend(nrm[ok])
        if not len(pts):
            self.misses += 1
        self.touched.append(int(k))
        self._cand = None
        return {"hit": bool(len(pts)), "contacts": pts, "added": added}

    def _sense(self, p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The contacts ``(C, 3)`` and normals of one touch of the true mesh at candidate point p, approached
        along −n by the configured sensor (C = 0 for a miss)."""
        if self.sensor == "probe":
            res = ProbeTouch().reach(self.obj.mesh, p[None], -n[None], standoff=self.standoff)
        else:
            if getattr(self, "_hand_sensor", None) is None:
                from graspmoduli.hands.registry import load_touch_sensor

                self._hand_sensor = load_touch_sensor(self.sensor)
            res = self._hand_sensor.touch(self.obj.mesh, (p + self.standoff * n)[None], -n[None])
        pts, nrm = res.contacts
        if not len(pts):
            return np.zeros((0, 3)), np.zeros((0, 3))
        keep = np.isfinite(pts).all(axis=1)
        return pts[keep], nrm[keep]

    def observation_with_touches(self):
        """The depth view plus every contact made so far, as an :class:`~graspmoduli.sensing.Observation`."""
        if not self.haptic:
            return self.observation
        return self.observation.with_touches(np.asarray(self.haptic), np.asarray(self.haptic_normals))

    def _in_cube(self, pts: np.ndarray) -> np.ndarray:
        xm = self.gp.frame.to_model(torch.from_numpy(pts)).numpy()
        return (np.abs(xm) <= self.gp.frame.side / 2).all(axis=1)

    # ------------------------------------------------------------------ errors
    def proxy_error(self, gp: GPImplicitSurface | None = None) -> float:
        """The proxy shape error (metres; module docstring) of the current GP (or of ``gp``)."""
        gp = gp or self.gp
        r = gp.predict(torch.from_numpy(self._surf), mean=True, gradient=True)
        m, g = r["mean"].numpy(), np.linalg.norm(r["gradient"].numpy(), axis=1)
        d = np.minimum(np.abs(m) / np.maximum(g, 1e-9), _PROXY_CLIP)
        wrong = (gp.mean(torch.from_numpy(self._vol)).numpy() < 0) != self._inside
        return float(d.mean() + _SIGN_WEIGHT * wrong.mean())

    def lookahead_errors(self, error=None) -> np.ndarray:
        """``(D,)`` the proxy error (or ``error(gp)``, e.g. :meth:`grasp_error`) after touching each candidate,
        without touching (privileged: it uses the true mesh; the greedy oracles' one-step look-ahead), with the
        explorer's sensor: probe touches in one batched ray cast, SDH touches one simulated finger closing per
        candidate (slow: D closings per step)."""
        error = error or self.proxy_error
        c = self.candidates()
        out = np.full(len(c.points), error(self.gp))
        if self.sensor == "probe":
            res = ProbeTouch().reach(self.obj.mesh, c.points, -c.normals, standoff=self.standoff)
            ok = res.hit.copy()
            ok[ok] = self._in_cube(res.points[ok])
            touches = {int(k): res.points[k : k + 1] for k in np.flatnonzero(ok)}
        else:
            touches = {}
            for k in range(len(c.points)):
                pts, _ = self._sense(c.points[k], c.normals[k])
                pts = pts[self._in_cube(pts)] if len(pts) else pts
                if len(pts):
                    touches[k] = pts
        for k, pts in touches.items():
            gp = copy.deepcopy(self.gp)
            gp.add_observations(torch.from_numpy(pts))
            out[k] = error(gp)
        return out

    def variance_error(self) -> float:
        """Mean posterior variance over the D candidate points (no ground truth needed)."""
        return float(self.candidates().variance.mean())

    def chamfer(self, n_samples: int = 5000) -> float:
        """Chamfer distance (metres) of the GP's 0-level set against the true mesh (inf if it is empty)."""
        try:
            mesh = extract_level_set(self.gp, resolution=self.chamfer_resolution).mesh
        except EmptyLevelSetError:
            return math.inf
        return shape_metrics(mesh, self.obj.mesh, n_samples=n_samples).chamfer


def start_episode(objects: ObjectSet, rng: np.random.Generator, *, obj: ObjectModel | None = None,
                  touches: int = 10, n_directions: int = 48, sensor: str = "probe", n_visual: int = 200,
                  kernel: str = "thin_plate") -> TouchExplorer:
    """Start one episode: draw an object and its pose (:meth:`ObjectSet.sample`) with ``rng``, then the
    episode seed ``rng.integers(2**31 - 1)`` (depth noise, subsampling, the proxy's samples), and build
    the :class:`TouchExplorer` on that object.

    With ``obj`` given the episode is on ``obj`` as it is (its own pose); the draw from ``objects`` is
    still made and discarded, so ``rng`` advances the same way and the episode seed does not depend on
    whether an object was given. ``HapticExplorationEnv.reset(seed=s)`` is
    ``start_episode(objects, np.random.default_rng(s), ...)`` (Gymnasium seeds ``np_random`` the same way).
    """
    drawn = objects.sample(rng)
    ep_seed = int(rng.integers(2**31 - 1))
    return TouchExplorer(drawn if obj is None else obj, n_directions=n_directions, sensor=sensor, n_visual=n_visual,
                         kernel=kernel, seed=ep_seed, touches=touches)
