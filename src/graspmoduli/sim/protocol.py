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
4. **Held?** After the squeeze the hand–object contacts are grouped by hand part
   (:data:`~graspmoduli.sim.scene.CONTACT_GROUPS`: ``finger_1``, ``finger_2``, ``thumb``, ``palm``; the
   finger bases count as palm). The object is **held** if at least two groups touch it — two fingers, or
   a finger and the palm (the palm is one group, so a finger is always among them). A hand that touches
   the object with one finger, with the palm only, or not at all holds nothing, and **every tier fails**
   for it (``failure_reasons`` says so), whatever the object does afterwards: with gravity off an
   untouched object stays where it is, and only this check tells that from a held one.
5. **Disturb.** From the state after the squeeze, for each of ±x, ±y, ±z (world) in turn — each from the
   same post-squeeze state — a force ``mass × g`` (the object's weight, g = 9.81 m/s²) acts on the
   object's centre of mass for ``disturb_time`` (2 s); a direction passes if at its end (and at every
   sampled instant before) the object has moved less than ``max_displacement`` (5 cm) and turned less
   than ``max_rotation_deg`` (15°) **from where it was placed** (so slipping during the squeeze counts).
   The threshold is far below what the force does to a free object, g t² / 2 = 19.6 m in 2 s (reached
   5 cm after 0.10 s): an object nothing resists cannot pass (the protocol refuses a ``max_displacement``
   that is not below g t² / 2).
6. **Shake (harder tier).** From the post-squeeze state, the palm follows ±``shake_amplitude`` (5 cm)
   along world x, y and z in turn (a smooth cosine profile, ``shake_period`` per half stroke, peak
   acceleration ≈ π²/2 · A / T² ≈ 11 m/s² at the defaults); passes if the object's pose **relative to
   the palm** stays within ``shake_max_displacement`` (2 cm) and ``max_rotation_deg`` (15°) throughout.
   An object the hand does not carry stays put while the palm moves, so its pose relative to the palm
   changes by the full amplitude (5 cm) — or twice it, if the palm pushes it one way and leaves it on
   the way back. The threshold must be below the amplitude (the protocol refuses one that is not);
   2 cm = 0.4 A leaves a carried object room to shift in the fingers (a three-finger grasp on a box
   moves 2 mm against the palm, the benchmark's transferred grasps 7–14 mm) while an object left behind
   fails at the first stroke.

Tiers, each requiring the object held after the squeeze (step 4):

* ``success`` — not rejected, held, and all six directions pass from the placed pose;
* ``hold_success`` — held, and all six directions pass measured from the post-squeeze pose instead (the
  grasp holds once closed, even if closing moved the object);
* ``shake_success`` — held, and the shake passes.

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
from graspmoduli.sim.scene import CONTACT_GROUPS, HAND_ACTUATED, SimScene, build_scene

__all__ = ["DIRECTIONS", "Protocol", "ValidationResult", "validate_grasp"]

G = 9.81
#: the six disturbance directions, in order
DIRECTIONS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1),
              "-z": (0, 0, -1)}
_FLEXION = np.array([0, 1, 1, 1, 1, 1, 1], dtype=float)  # q indices 1..6 close with positive angles
_TIERS = ("success", "hold_success", "shake_success")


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
    shake_max_displacement: float = 0.02
    record_every: int = 5

    def __post_init__(self) -> None:
        positive = ("mass", "kp", "timestep", "max_penetration", "disturb_time", "max_displacement",
                    "max_rotation_deg", "shake_amplitude", "shake_period", "shake_max_displacement")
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
        free = 0.5 * G * self.disturb_time**2  # how far the force moves an object nothing resists
        if self.max_displacement >= free:
            raise InvalidArgumentError(
                f"protocol max_displacement ({self.max_displacement:g} m) must be below the distance the "
                f"disturbing force moves a free object in disturb_time, g t^2 / 2 = {free:.3g} m")
        if self.shake_max_displacement >= self.shake_amplitude:
            raise InvalidArgumentError(
                f"protocol shake_max_displacement ({self.shake_max_displacement:g} m) must be below "
                f"shake_amplitude ({self.shake_amplitude:g} m): an object left behind moves by the amplitude")

    @property
    def force(self) -> float:
        """Disturbing force, N (the object's weight)."""
        return self.mass * G

    def describe(self) -> dict:
        """The protocol as a JSON-ready dict (written into every ``metrics.json``)."""
        d = asdict(self)
        held = (f"held after the squeeze: hand-object contacts on at least two of {', '.join(CONTACT_GROUPS)} "
                "(the finger bases count as palm)")
        limits = f"displacement < {self.max_displacement * 100:g} cm and rotation < {self.max_rotation_deg:g} deg"
        d.update(force_N=self.force, squeeze_torque_Nm=self.kp * self.squeeze, gravity="off",
                 free_object_displacement_m=0.5 * G * self.disturb_time**2,
                 directions=list(DIRECTIONS), held_rule=held, success_rule=(
                     f"initial penetration <= {self.max_penetration * 100:g} cm; {held}; then for each of +-x, "
                     f"+-y, +-z a {self.force:.3g} N force for {self.disturb_time:g} s: {limits} from the placed "
                     "pose"),
                 hold_rule=f"{held}; the same six forces: {limits} from the post-squeeze pose",
                 shake_rule=(f"{held}; the palm shaken +-{self.shake_amplitude * 100:g} cm along x, y, z: the "
                             f"object's pose relative to the palm moves < {self.shake_max_displacement * 100:g} cm "
                             f"and turns < {self.max_rotation_deg:g} deg"))
        return d


@dataclass
class ValidationResult:
    """What one validation found (all lengths m, angles degrees, times s).

    Attributes:
        success: not rejected, held after the squeeze, and every direction passed.
        rejected: the reason the grasp was not simulated (``None`` if it was).
        initial_penetration_m: deepest hand–object penetration at the grasp pose.
        contacts_after_squeeze: hand–object contacts after the squeeze.
        contact_groups_after_squeeze: the hand parts touching the object after the squeeze
            (:data:`~graspmoduli.sim.scene.CONTACT_GROUPS` order, e.g. ``["finger_1", "thumb"]``).
        held_after_squeeze: at least two groups touch it (module docstring, step 4); every tier needs it.
        squeeze_displacement_m / squeeze_rotation_deg: how far the approach and squeeze moved the object.
        directions: per direction ``{"direction", "displacement_m", "rotation_deg", "passed"}`` (from the
            placed pose) and ``"hold_displacement_m", "hold_rotation_deg", "held"`` (from the squeezed pose).
        shake: ``{"displacement_m", "rotation_deg", "passed"}`` relative to the palm, or ``None``
            (``passed``: within the shake's limits, before the holding check).
        shake_success: held and the shake passed.
        hold_success: held and every direction passes when measured from the post-squeeze pose instead
            ("holds once closed": slipping or turning during the squeeze is forgiven). Reported beside
            ``success``.
        failure_reasons: ``{tier: reason}`` for each of ``"success"``, ``"hold_success"``, ``"shake_success"``
            that failed (absent when it passed; the shake's when it was not run).
            The per-direction ``passed`` / ``held`` and the shake's ``passed`` are the measurements alone.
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
    contact_groups_after_squeeze: list[str] = field(default_factory=list)
    held_after_squeeze: bool = False
    squeeze_displacement_m: float = float("nan")
    squeeze_rotation_deg: float = float("nan")
    directions: list[dict] = field(default_factory=list)
    shake: dict | None = None
    shake_success: bool = False
    hold_success: bool = False
    failure_reasons: dict[str, str] = field(default_factory=dict)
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
        res.failure_reasons = {tier: f"rejected: {res.rejected}" for tier in _TIERS}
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
    res.contact_groups_after_squeeze = s.hand_object_contact_groups()
    res.held_after_squeeze = len(res.contact_groups_after_squeeze) >= 2
    not_held = None if res.held_after_squeeze else (
        "not held after the squeeze: hand-object contacts on "
        f"{', '.join(res.contact_groups_after_squeeze) or 'no part of the hand'} (needs two of "
        f"{', '.join(CONTACT_GROUPS)})")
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
    res.success = bool(ok_all) and not_held is None
    res.hold_success = bool(held_all) and not_held is None
    for tier, key, disp, rot, frm in (("success", "passed", "displacement_m", "rotation_deg", "placed"),
                                      ("hold_success", "held", "hold_displacement_m", "hold_rotation_deg",
                                       "post-squeeze")):
        failed = [r for r in res.directions if not r[key]]
        if not_held is not None:
            res.failure_reasons[tier] = not_held
        elif failed:
            res.failure_reasons[tier] = (
                f"{', '.join(r['direction'] for r in failed)}: up to {max(r[disp] for r in failed) * 1000:.1f} mm "
                f"and {max(r[rot] for r in failed):.1f} deg from the {frm} pose (limits "
                f"{P.max_displacement * 1000:g} mm, {P.max_rotation_deg:g} deg)")

    if P.shake:
        res.shake = _shake(s, run, saved, T, q_sq, P, res.traces)
        res.shake_success = bool(res.shake["passed"]) and not_held is None
        if not_held is not None:
            res.failure_reasons["shake_success"] = not_held
        elif not res.shake["passed"]:
            res.failure_reasons["shake_success"] = (
                f"relative to the palm up to {res.shake['displacement_m'] * 1000:.1f} mm and "
                f"{res.shake['rotation_deg']:.1f} deg (limits {P.shake_max_displacement * 1000:g} mm, "
                f"{P.max_rotation_deg:g} deg)")
        keep("shake")
    else:
        res.failure_reasons["shake_success"] = "the shake was not run (shake=False)"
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
            "passed": bool(worst_d < P.shake_max_displacement and worst_r < P.max_rotation_deg)}
