"""The lift-and-disturb validation protocol (BODex / DexGraspBench's MuJoCo protocol, made explicit).

One grasp = a palm pose ``T_world_palm`` and the 7 SDH joint angles ``q`` (a ``grasp.json``), checked on
the object's **true mesh** in the pose the grasp was planned for. Gravity is off; forces stand in for it.

1. **Initial penetration.** The hand is put at the grasp; if MuJoCo's deepest hand–object penetration
   exceeds ``max_penetration`` (1 cm), the grasp is rejected without simulating.
2. **Approach.** The hand starts at the pre-grasp: palm backed off ``pregrasp_retreat`` (2 cm) along
   its approach axis (palm −z) and the six flexion joints opened by ``pregrasp_open`` (0.3 rad). Palm
   pose and joint targets are interpolated linearly to the grasp over ``approach_steps`` steps.
3. **Squeeze.** The targets of the six flexion joints (knuckle unchanged) move ``squeeze`` rad (0.2) past
   the grasp angles in the closing direction over ``squeeze_steps`` steps and stay there: once a finger is
   stopped by the object its joint pushes with about ``kp × squeeze`` = 5 × 0.2 = 1 N·m. This is the
   only squeeze there is.
4. **Disturb.** From the state after the squeeze, for each of ±x, ±y, ±z (world) in turn — each from the
   same post-squeeze state — a force ``mass × g`` (the object's weight, g = 9.81 m/s²) acts on the
   object's centre of mass for ``disturb_time`` (2 s); a direction passes if at its end (and at every
   sampled instant before) the object has moved less than ``max_displacement`` (5 cm) and turned less
   than ``max_rotation_deg`` (15°) **from where it was placed** (so slipping during the squeeze counts).
5. **Shake (harder tier).** From the post-squeeze state, the palm follows ±``shake_amplitude`` (5 cm)
   along world x, y and z in turn (a smooth cosine profile, ``shake_period`` per half stroke, peak
   acceleration ≈ π²/2 · A / T² ≈ 11 m/s² at the defaults); passes if the object's pose **relative to
   the palm** changed by less than the same 5 cm / 15°.

Success (``success``) = not rejected and all six directions pass. Reported apart: ``hold_success`` (the same
test measured from the post-squeeze pose: the grasp holds once closed, even if closing moved the object)
and ``shake_success``.
Deterministic: MuJoCo is deterministic for a fixed model and initial state, and nothing here is random.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np
import trimesh

from graspmoduli.errors import InvalidArgumentError
from graspmoduli.sim.scene import HAND_ACTUATED, SimScene, build_scene

__all__ = ["DIRECTIONS", "Protocol", "ValidationResult", "validate_grasp"]

G = 9.81
#: the six disturbance directions, in order
DIRECTIONS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1),
              "-z": (0, 0, -1)}
_FLEXION = np.array([0, 1, 1, 1, 1, 1, 1], dtype=float)  # q indices 1..6 close with positive angles


@dataclass(frozen=True)
class Protocol:
    """Every number of the protocol (module docstring); all lengths in m, angles in rad unless *_deg."""

    mass: float = 0.1
    friction: tuple[float, float, float] = (0.6, 0.02, 1e-4)
    kp: float = 5.0
    timestep: float = 0.004
    decomposition: str = "auto"
    max_penetration: float = 0.01
    pregrasp_retreat: float = 0.02
    pregrasp_open: float = 0.3
    approach_steps: int = 100
    squeeze: float = 0.2
    squeeze_steps: int = 100
    disturb_time: float = 2.0
    max_displacement: float = 0.05
    max_rotation_deg: float = 15.0
    shake: bool = True
    shake_amplitude: float = 0.05
    shake_period: float = 0.15
    record_every: int = 5

    def __post_init__(self) -> None:
        positive = ("mass", "kp", "timestep", "max_penetration", "disturb_time", "max_displacement",
                    "max_rotation_deg", "shake_amplitude", "shake_period")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidArgumentError(f"protocol {name} must be positive; received {v!r}")
        for name in ("pregrasp_retreat", "pregrasp_open", "squeeze"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidArgumentError(f"protocol {name} must be >= 0; received {v!r}")
        for name in ("approach_steps", "squeeze_steps", "record_every"):
            if int(getattr(self, name)) < 1:
                raise InvalidArgumentError(f"protocol {name} must be >= 1; received {getattr(self, name)!r}")

    @property
    def force(self) -> float:
        """Disturbing force, N (the object's weight)."""
        return self.mass * G

    def describe(self) -> dict:
        """The protocol as a JSON-ready dict (written into every ``metrics.json``)."""
        d = asdict(self)
        d.update(force_N=self.force, squeeze_torque_Nm=self.kp * self.squeeze, gravity="off",
                 directions=list(DIRECTIONS), success_rule=(
                     f"initial penetration <= {self.max_penetration * 100:g} cm, then for each of +-x, +-y, +-z a "
                     f"{self.force:.3g} N force for {self.disturb_time:g} s: displacement < "
                     f"{self.max_displacement * 100:g} cm and rotation < {self.max_rotation_deg:g} deg"))
        return d


@dataclass
class ValidationResult:
    """What one validation found (all lengths m, angles degrees, times s).

    Attributes:
        success: not rejected and every direction passed.
        rejected: the reason the grasp was not simulated (``None`` if it was).
        initial_penetration_m: deepest hand–object penetration at the grasp pose.
        contacts_after_squeeze: hand–object contacts after the squeeze.
        squeeze_displacement_m / squeeze_rotation_deg: how far the approach and squeeze moved the object.
        directions: per direction ``{"direction", "displacement_m", "rotation_deg", "passed"}`` (from the
            placed pose) and ``"hold_displacement_m", "hold_rotation_deg", "held"`` (from the squeezed pose).
        shake: ``{"displacement_m", "rotation_deg", "passed"}`` relative to the palm, or ``None``.
        hold_success: every direction passes when measured from the post-squeeze pose instead ("holds once
            closed": slipping or turning during the squeeze is forgiven). Reported beside ``success``.
        traces: ``{phase: (times, displacements, rotations)}`` the object's displacement (m) and rotation
            (deg) from its placed pose over time (the shake: relative to the palm).
        keyframes: ``{moment: state}`` MuJoCo integration states (``keyframes=True``): pre-grasp, grasp,
            squeezed, the end of each direction, the end of the shake — for rendering.
        time_s: wall time of this validation.
    """

    success: bool
    rejected: str | None
    initial_penetration_m: float
    contacts_after_squeeze: int = 0
    squeeze_displacement_m: float = float("nan")
    squeeze_rotation_deg: float = float("nan")
    directions: list[dict] = field(default_factory=list)
    shake: dict | None = None
    shake_success: bool = False
    hold_success: bool = False
    traces: dict[str, tuple[list[float], list[float]]] = field(default_factory=dict)
    keyframes: dict[str, np.ndarray] = field(default_factory=dict)
    time_s: float = 0.0
    protocol: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """JSON-ready dict (the ``metrics.json`` record, without traces and keyframes)."""
        d = asdict(self)
        d.pop("traces")
        d.pop("keyframes")
        return d


def _angle_deg(R0: np.ndarray, R1: np.ndarray) -> float:
    c = (np.trace(R0.T @ R1) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def check_state(T_world_palm: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T = np.asarray(T_world_palm, dtype=float)
    q = np.asarray(q, dtype=float)
    if T.shape != (4, 4):
        raise InvalidArgumentError(f"T_world_palm must have shape (4, 4); received {T.shape}")
    if q.shape != (len(HAND_ACTUATED),):
        raise InvalidArgumentError(f"q must have shape ({len(HAND_ACTUATED)},); received {q.shape}")
    if not (np.isfinite(T).all() and np.isfinite(q).all()):
        raise InvalidArgumentError("the grasp's palm pose or joint angles contain NaN or inf")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise InvalidArgumentError("T_world_palm's rotation block is not a rotation matrix")
    return T, q


def _interp_pose(Ta: np.ndarray, Tb: np.ndarray, s: float) -> np.ndarray:
    """Linear in translation, slerp in rotation."""
    from scipy.spatial.transform import Rotation, Slerp

    T = np.eye(4)
    T[:3, 3] = (1 - s) * Ta[:3, 3] + s * Tb[:3, 3]
    T[:3, :3] = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([Ta[:3, :3], Tb[:3, :3]])))([s]).as_matrix()[0]
    return T


class _Runner:
    def __init__(self, scene: SimScene, protocol: Protocol, p0: np.ndarray, R0: np.ndarray) -> None:
        self.s, self.p, self.p0, self.R0 = scene, protocol, p0, R0
        self.t = 0.0

    def deviation(self, ref: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[float, float]:
        """(displacement m, rotation deg) of the object from ``ref`` (default: its placed pose)."""
        p0, R0 = ref if ref is not None else (self.p0, self.R0)
        p, R = self.s.object_pose()
        return float(np.linalg.norm(p - p0)), _angle_deg(R0, R)

    def steps(self, n: int, trace: tuple[list[float], list[float]] | None) -> None:
        m, d = self.s.model, self.s.data
        for i in range(n):
            mujoco.mj_step(m, d)
            if trace is not None and i % self.p.record_every == 0:
                dd, rr = self.deviation()
                trace[0].append(float(d.time))
                trace[1].append(dd)
                trace[2].append(rr)


def validate_grasp(mesh: trimesh.Trimesh, T_world_palm: np.ndarray, q: np.ndarray, *,
                   protocol: Protocol | None = None, scene: SimScene | None = None,
                   parts: list[trimesh.Trimesh] | None = None, keyframes: bool = False) -> ValidationResult:
    """Run the protocol (module docstring) for one grasp on one object mesh.

    Args:
        mesh: true object mesh, world frame, metres (where the grasp was planned).
        T_world_palm: ``(4, 4)`` palm pose.
        q: ``(7,)`` SDH joint angles, q order (:data:`~graspmoduli.sim.scene.HAND_ACTUATED`).
        protocol: the numbers (default :class:`Protocol`).
        scene: a scene already built for this mesh and protocol (reused across grasps; it is reset).
        parts: the mesh's convex parts (skips the decomposition).
        keyframes: keep the simulator state at the protocol's key moments (:attr:`ValidationResult.keyframes`).

    Raises:
        InvalidArgumentError: wrong shapes, NaN, a non-rotation palm pose.
    """
    P = protocol or Protocol()
    T, q = check_state(T_world_palm, q)
    t0 = time.perf_counter()
    s = scene or build_scene(mesh, mass=P.mass, friction=P.friction, kp=P.kp, timestep=P.timestep, parts=parts,
                             decomposition=P.decomposition)
    m, d = s.model, s.data
    mujoco.mj_resetData(m, d)
    s.set_hand(T, q)
    mujoco.mj_forward(m, d)
    pen = s.hand_object_penetration()
    p0, R0 = s.object_pose()
    res = ValidationResult(success=False, rejected=None, initial_penetration_m=pen, protocol=P.describe())
    if pen > P.max_penetration:
        res.rejected = f"initial penetration {pen * 1000:.1f} mm > {P.max_penetration * 1000:.1f} mm"
        res.time_s = time.perf_counter() - t0
        return res

    run = _Runner(s, P, p0, R0)
    T_pre = T.copy()
    T_pre[:3, 3] -= P.pregrasp_retreat * T[:3, 2]
    q_pre = q - P.pregrasp_open * _FLEXION
    q_sq = q + P.squeeze * _FLEXION
    mujoco.mj_resetData(m, d)
    s.set_hand(T_pre, q_pre)
    mujoco.mj_forward(m, d)
    approach: tuple[list[float], list[float], list[float]] = ([], [], [])
    n_sub = 10
    size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION)

    def keep(name: str) -> None:
        if keyframes:
            st = np.empty(size)
            mujoco.mj_getState(m, d, st, mujoco.mjtState.mjSTATE_INTEGRATION)
            res.keyframes[name] = st

    keep("pre-grasp")
    for k in range(1, P.approach_steps // n_sub + 1):
        a = k / (P.approach_steps // n_sub)
        s.move_hand(_interp_pose(T_pre, T, a), (1 - a) * q_pre + a * q)
        run.steps(n_sub, approach)
    keep("grasp")
    for k in range(1, P.squeeze_steps // n_sub + 1):
        a = k / (P.squeeze_steps // n_sub)
        s.move_hand(T, (1 - a) * q + a * q_sq)
        run.steps(n_sub, approach)
    res.traces["approach+squeeze"] = approach
    res.contacts_after_squeeze = s.hand_object_contacts()
    res.squeeze_displacement_m, res.squeeze_rotation_deg = run.deviation()
    keep("squeezed")
    saved = np.empty(size)
    mujoco.mj_getState(m, d, saved, mujoco.mjtState.mjSTATE_INTEGRATION)
    n_dist = round(P.disturb_time / P.timestep)
    squeezed = s.object_pose()

    def within_limits(dr: np.ndarray) -> bool:
        return bool(dr[0] < P.max_displacement and dr[1] < P.max_rotation_deg)

    ok_all = held_all = True
    for name, u in DIRECTIONS.items():
        mujoco.mj_setState(m, d, saved, mujoco.mjtState.mjSTATE_INTEGRATION)
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[s.object_body, :3] = P.force * np.asarray(u, dtype=float)
        trace: tuple[list[float], list[float], list[float]] = ([], [], [])
        worst = np.zeros(4)  # displacement, rotation from the placed pose; the same from the squeezed pose
        chunk = 25
        for _ in range(0, n_dist, chunk):
            run.steps(chunk, trace)
            worst = np.maximum(worst, [*run.deviation(), *run.deviation(squeezed)])
            passed, held = within_limits(worst[:2]), within_limits(worst[2:])
            if not passed and not held:
                break  # early stop: both verdicts are final
        passed, held = within_limits(worst[:2]), within_limits(worst[2:])
        ok_all &= passed
        held_all &= held
        res.directions.append({"direction": name, "displacement_m": float(worst[0]), "rotation_deg": float(worst[1]),
                               "passed": bool(passed), "hold_displacement_m": float(worst[2]),
                               "hold_rotation_deg": float(worst[3]), "held": bool(held)})
        res.traces[name] = trace
        keep(f"force {name}")
    d.xfrc_applied[:] = 0.0
    res.success = bool(ok_all)
    res.hold_success = bool(held_all)

    if P.shake:
        res.shake = _shake(s, run, saved, T, q_sq, P, res.traces)
        res.shake_success = bool(res.shake["passed"])
        keep("shake")
    res.time_s = time.perf_counter() - t0
    return res


def _shake(s: SimScene, run: _Runner, saved: np.ndarray, T: np.ndarray, ctrl: np.ndarray, P: Protocol,
           traces: dict) -> dict:
    m, d = s.model, s.data
    mujoco.mj_setState(m, d, saved, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(m, d)
    T_palm0 = s.palm_pose()
    p, R = s.object_pose()
    rel_p0 = T_palm0[:3, :3].T @ (p - T_palm0[:3, 3])
    rel_R0 = T_palm0[:3, :3].T @ R
    A = P.shake_amplitude
    waypoints = [np.zeros(3)]
    for axis in range(3):
        e = np.eye(3)[axis] * A
        waypoints += [e, -e, e, -e, np.zeros(3)]
    n_seg = max(1, round(P.shake_period / P.timestep))
    worst_d, worst_r = 0.0, 0.0
    trace: tuple[list[float], list[float], list[float]] = ([], [], [])
    for a, b in itertools.pairwise(waypoints):
        for i in range(1, n_seg + 1):
            w = 0.5 - 0.5 * math.cos(math.pi * i / n_seg)
            Tc = T.copy()
            Tc[:3, 3] = T[:3, 3] + (1 - w) * a + w * b
            s.move_hand(Tc, ctrl)
            mujoco.mj_step(m, d)
            if i % P.record_every == 0:
                Tp = s.palm_pose()
                p, R = s.object_pose()
                rel = Tp[:3, :3].T @ (p - Tp[:3, 3])
                dd, rr = float(np.linalg.norm(rel - rel_p0)), _angle_deg(rel_R0, Tp[:3, :3].T @ R)
                worst_d, worst_r = max(worst_d, dd), max(worst_r, rr)
                trace[0].append(float(d.time))
                trace[1].append(dd)
                trace[2].append(rr)
    traces["shake (relative to palm)"] = trace
    return {"displacement_m": worst_d, "rotation_deg": worst_r,
            "passed": bool(worst_d < P.max_displacement and worst_r < P.max_rotation_deg)}
