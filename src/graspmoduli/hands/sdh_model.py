"""The SDH-2 description as data, and the writers of its URDF and MJCF files (``models/sdh/``).

Every number comes from ``shared/reference/sdh-hand.md`` (sources: the ipa320 ``sdh.urdf.xacro`` for
joints and limits, SDHLibrary ``sdh.cpp`` for lengths, the ipa320 meshes for the primitive collision
shapes, Kiechle's ``forwardKinematics.cpp`` for the tactile texels). ``models/sdh/README.md`` records
which source won where they disagree. ``scripts/make_sdh_model.py`` regenerates the files; a test checks
that the committed files equal what this module writes.

Frames (the URDF's): the palm frame's origin is the mounting face, +z points from the palm toward the
fingers; in every finger link frame +x is the palmar (closing) side, +z runs along the phalanx.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["ACTUATED_JOINTS", "SDH_JOINTS", "SDH_LINKS", "JointSpec", "LinkSpec", "mjcf_text", "urdf_text"]

PI = math.pi
HALF_PI = math.pi / 2


@dataclass(frozen=True)
class JointSpec:
    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] | None = None  # None: fixed
    lower: float = 0.0
    upper: float = 0.0
    mimic: str | None = None  # actuated joint this one copies (multiplier 1, offset 0)


@dataclass(frozen=True)
class LinkSpec:
    name: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]  # ixx ixy ixz iyy iyz izz
    # primitive collision geometry: ("box", size xyz, pos) | ("cylinder", (radius, length), pos, rpy)
    geoms: tuple = field(default_factory=tuple)


KNUCKLE_INERTIA = (1.5889e-05, 0.0, 0.0, 6.9350e-06, -4.7500e-07, 1.4915e-05)
PROXIMAL_INERTIA = (1.5920e-04, 0.0, -2.3750e-08, 1.5903e-04, 9.3100e-06, 1.9142e-05)
DISTAL_INERTIA = (4.2323e-05, 1.9000e-07, -5.2250e-07, 3.9734e-05, 5.7950e-06, 1.1210e-05)

_KNUCKLE_GEOMS = (
    ("cylinder", (0.0224, 0.002), (0.0, 0.0, 0.001), (0.0, 0.0, 0.0)),
    ("cylinder", (0.014, 0.046), (0.0, 0.0034, 0.0165), (HALF_PI, 0.0, 0.0)),
)
_PROXIMAL_GEOMS = (
    ("box", (0.024, 0.0278, 0.0865), (0.0, 0.0, 0.04325)),
    ("box", (0.0033, 0.024, 0.0489), (0.01365, 0.0, 0.04325)),  # raised tactile pad block
)
_DISTAL_GEOMS = (("box", (0.024, 0.0278, 0.0685), (0.0, 0.0, 0.03425)),)

SDH_LINKS: tuple[LinkSpec, ...] = (
    LinkSpec("sdh_palm_link", 1.0288, (0.0, 0.0, 0.0386), (0.0011896, 0.0, 0.0, 0.0011889, 0.0, 0.0015636),
             (("cylinder", (0.060, 0.0743), (0.0, 0.0, 0.03715), (0.0, 0.0, 0.0)),)),
    *(LinkSpec(f"sdh_{n}_link", 0.047, (0.0, 2.2105e-03, 1.2155e-02), KNUCKLE_INERTIA, _KNUCKLE_GEOMS)
      for n in ("finger_11", "finger_21", "thumb_1")),
    *(LinkSpec(f"sdh_{n}_link", 0.167, (0.0007467, -0.0000378, 0.0430192), PROXIMAL_INERTIA, _PROXIMAL_GEOMS)
      for n in ("finger_12", "finger_22", "thumb_2")),
    # distal centre of mass from the mesh (the URDF's is a copy of the proximal one; reference §6)
    *(LinkSpec(f"sdh_{n}_link", 0.0929, (0.001, 0.002, 0.0316), DISTAL_INERTIA, _DISTAL_GEOMS)
      for n in ("finger_13", "finger_23", "thumb_3")),
)

SDH_JOINTS: tuple[JointSpec, ...] = (
    JointSpec("sdh_knuckle_joint", "sdh_palm_link", "sdh_finger_11_link", (0.01905, 0.033, 0.0745), (0, 0, PI),
              (0, 0, 1), 0.0, HALF_PI),
    JointSpec("sdh_finger_12_joint", "sdh_finger_11_link", "sdh_finger_12_link", (0, 0, 0.0165), axis=(0, 1, 0),
              lower=-HALF_PI, upper=HALF_PI),
    JointSpec("sdh_finger_13_joint", "sdh_finger_12_link", "sdh_finger_13_link", (0, 0, 0.0865), axis=(0, 1, 0),
              lower=-HALF_PI, upper=HALF_PI),
    JointSpec("sdh_finger_21_joint", "sdh_palm_link", "sdh_finger_21_link", (0.01905, -0.033, 0.0745), (0, 0, PI),
              (0, 0, -1), 0.0, HALF_PI, mimic="sdh_knuckle_joint"),
    JointSpec("sdh_finger_22_joint", "sdh_finger_21_link", "sdh_finger_22_link", (0, 0, 0.0165), axis=(0, 1, 0),
              lower=-HALF_PI, upper=HALF_PI),
    JointSpec("sdh_finger_23_joint", "sdh_finger_22_link", "sdh_finger_23_link", (0, 0, 0.0865), axis=(0, 1, 0),
              lower=-HALF_PI, upper=HALF_PI),
    JointSpec("sdh_thumb_1_joint", "sdh_palm_link", "sdh_thumb_1_link", (-0.03811, 0, 0.0745)),
    JointSpec("sdh_thumb_2_joint", "sdh_thumb_1_link", "sdh_thumb_2_link", (0, 0, 0.0165), axis=(0, 1, 0),
              lower=-HALF_PI, upper=HALF_PI),
    JointSpec("sdh_thumb_3_joint", "sdh_thumb_2_link", "sdh_thumb_3_link", (0, 0, 0.0865), axis=(0, 1, 0),
              lower=-HALF_PI, upper=HALF_PI),
)

#: the 7 actuated joints in SDHLibrary's axis order 0..6
ACTUATED_JOINTS: tuple[str, ...] = (
    "sdh_knuckle_joint",    # axis 0: shared rotation of F1 and F3
    "sdh_finger_22_joint",  # axis 1: F1 proximal
    "sdh_finger_23_joint",  # axis 2: F1 distal
    "sdh_thumb_2_joint",    # axis 3: F2 (thumb) proximal
    "sdh_thumb_3_joint",    # axis 4: F2 distal
    "sdh_finger_12_joint",  # axis 5: F3 proximal
    "sdh_finger_13_joint",  # axis 6: F3 distal
)


def _g(x: float) -> str:
    """Shortest text that reads back to the same float (so π survives the round trip)."""
    return repr(float(x))


def _f(v) -> str:
    return " ".join(_g(x) for x in v)


def urdf_text() -> str:
    """The SDH-2 URDF (primitive collision shapes, visual = collision)."""
    out = ['<?xml version="1.0"?>',
           "<!-- generated by graspmoduli.hands.sdh_model (scripts/make_sdh_model.py); see README.md -->",
           '<robot name="sdh2">']
    for link in SDH_LINKS:
        ixx, ixy, ixz, iyy, iyz, izz = link.inertia
        out.append(f'  <link name="{link.name}">')
        out.append(f'    <inertial><origin xyz="{_f(link.com)}" rpy="0 0 0"/><mass value="{_g(link.mass)}"/>'
                   f'<inertia ixx="{_g(ixx)}" ixy="{_g(ixy)}" ixz="{_g(ixz)}" iyy="{_g(iyy)}" iyz="{_g(iyz)}" '
                   f'izz="{_g(izz)}"/></inertial>')
        for g in link.geoms:
            if g[0] == "box":
                geo, xyz, rpy = f'<box size="{_f(g[1])}"/>', g[2], (0, 0, 0)
            else:
                geo, xyz, rpy = f'<cylinder radius="{_g(g[1][0])}" length="{_g(g[1][1])}"/>', g[2], g[3]
            for tag in ("visual", "collision"):
                out.append(f'    <{tag}><origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/><geometry>{geo}</geometry></{tag}>')
        out.append("  </link>")
    for j in SDH_JOINTS:
        kind = "fixed" if j.axis is None else "revolute"
        out.append(f'  <joint name="{j.name}" type="{kind}">')
        out.append(f'    <parent link="{j.parent}"/><child link="{j.child}"/>')
        out.append(f'    <origin xyz="{_f(j.xyz)}" rpy="{_f(j.rpy)}"/>')
        if j.axis is not None:
            out.append(f'    <axis xyz="{_f(j.axis)}"/>')
            out.append(f'    <limit lower="{_g(j.lower)}" upper="{_g(j.upper)}" effort="2.0" velocity="1.745"/>')
            out.append('    <dynamics damping="0.1"/>')
        if j.mimic:
            out.append(f'    <mimic joint="{j.mimic}" multiplier="1" offset="0"/>')
        out.append("  </joint>")
    out.append("</robot>")
    return "\n".join(out) + "\n"


def _quat_from_rpy(rpy) -> tuple[float, float, float, float]:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2),
                              math.cos(y / 2), math.sin(y / 2))
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def mjcf_text(kp: float = 5.0) -> str:
    """The SDH-2 MJCF: the same bodies and primitives, the coupling as a joint equality, position actuators.

    The palm is fixed to its parent (the world, or a mocap-driven body when included in a scene).
    """
    links = {link.name: link for link in SDH_LINKS}
    children: dict[str, list[JointSpec]] = {}
    for j in SDH_JOINTS:
        children.setdefault(j.parent, []).append(j)
    lines: list[str] = []

    def body(name: str, joint: JointSpec | None, depth: int) -> None:
        ind = "  " * depth
        link = links[name]
        pos = _f(joint.xyz) if joint else "0 0 0"
        quat = _f(_quat_from_rpy(joint.rpy)) if joint else "1 0 0 0"
        lines.append(f'{ind}<body name="{name}" pos="{pos}" quat="{quat}">')
        ixx, ixy, ixz, iyy, iyz, izz = link.inertia
        lines.append(f'{ind}  <inertial pos="{_f(link.com)}" mass="{_g(link.mass)}" '
                     f'fullinertia="{_g(ixx)} {_g(iyy)} {_g(izz)} {_g(ixy)} {_g(ixz)} {_g(iyz)}"/>')
        if joint is not None and joint.axis is not None:
            lines.append(f'{ind}  <joint name="{joint.name}" type="hinge" axis="{_f(joint.axis)}" '
                         f'range="{_g(joint.lower)} {_g(joint.upper)}" damping="0.1" armature="0.001"/>')
        for k, g in enumerate(link.geoms):
            gname = f"{name}_geom{k}"
            if g[0] == "box":
                half = tuple(s / 2 for s in g[1])
                lines.append(f'{ind}  <geom name="{gname}" class="sdh" type="box" size="{_f(half)}" pos="{_f(g[2])}"/>')
            else:
                lines.append(f'{ind}  <geom name="{gname}" class="sdh" type="cylinder" size="{_g(g[1][0])} '
                             f'{_g(g[1][1] / 2)}" pos="{_f(g[2])}" quat="{_f(_quat_from_rpy(g[3]))}"/>')
        for cj in children.get(name, []):
            body(cj.child, cj, depth + 1)
        lines.append(f"{ind}</body>")

    body("sdh_palm_link", None, 2)
    act = "\n".join(
        f'    <position name="{j.name.replace("_joint", "")}" joint="{j.name}" kp="{kp:g}" dampratio="1" '
        f'ctrlrange="{_g(j.lower)} {_g(j.upper)}"/>'
        for j in SDH_JOINTS if j.name in ACTUATED_JOINTS
    )
    return f"""<!-- generated by graspmoduli.hands.sdh_model (scripts/make_sdh_model.py); see README.md -->
<mujoco model="sdh2">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="sdh">
      <geom rgba="0.6 0.62 0.66 1" friction="0.6 0.02 0.0001" condim="4"/>
    </default>
  </default>
  <worldbody>
{chr(10).join(lines)}
  </worldbody>
  <contact>
    <exclude body1="sdh_palm_link" body2="sdh_finger_11_link"/>
    <exclude body1="sdh_palm_link" body2="sdh_finger_21_link"/>
    <exclude body1="sdh_palm_link" body2="sdh_thumb_1_link"/>
    <exclude body1="sdh_palm_link" body2="sdh_finger_12_link"/>
    <exclude body1="sdh_palm_link" body2="sdh_finger_22_link"/>
    <exclude body1="sdh_palm_link" body2="sdh_thumb_2_link"/>
  </contact>
  <equality>
    <!-- the shared rotation axis: finger_21 copies the knuckle (its axis is -z, so they turn opposite ways) -->
    <joint joint1="sdh_finger_21_joint" joint2="sdh_knuckle_joint" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
{act}
  </actuator>
</mujoco>
"""
