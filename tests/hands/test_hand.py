"""The Hand is generic: a toy parallel gripper (one actuated joint, one mimic with multiplier -1)."""

import pytest
import torch

from graspmoduli.hands import Hand

from ..conftest import AnalyticSphere

GRIPPER = """<robot name="toy">
  <link name="base"><collision><origin xyz="0 0 0.01"/><geometry><box size="0.1 0.04 0.02"/></geometry></collision></link>
  <link name="left"><collision><origin xyz="0 0 0.03"/><geometry><box size="0.01 0.02 0.06"/></geometry></collision></link>
  <link name="right"><collision><origin xyz="0 0 0.03"/><geometry><cylinder radius="0.005" length="0.06"/></geometry></collision></link>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="left"/><origin xyz="-0.02 0 0.02"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.02" effort="1" velocity="1"/></joint>
  <joint name="slide_mirror" type="prismatic"><parent link="base"/><child link="right"/><origin xyz="0.02 0 0.02"/>
    <axis xyz="1 0 0"/><limit lower="-0.02" upper="0" effort="1" velocity="1"/><mimic joint="slide" multiplier="-1" offset="0"/></joint>
</robot>"""


def test_a_gripper_with_a_mimic_joint():
    h = Hand(GRIPPER, ["slide"], name="toy")
    q = torch.tensor([[0.0], [0.015]], dtype=torch.float64)
    T = h.forward_kinematics(q)
    assert torch.allclose(T["left"][:, 0, 3], torch.tensor([-0.02, -0.005], dtype=torch.float64))
    assert torch.allclose(T["right"][:, 0, 3], torch.tensor([0.02, 0.005], dtype=torch.float64))
    J = h.point_jacobian(q, "right", torch.zeros(1, 3, dtype=torch.float64))
    assert torch.allclose(J[:, 0, :, 0], torch.tensor([[-1.0, 0, 0]] * 2, dtype=torch.float64))  # mimic x -1
    assert set(h.collision_points) == {"base", "left", "right"}
    assert h.collision_samples(q).shape[:2] == (2, sum(p.shape[0] for p in h.collision_points.values()))
    assert len(h.meshes(q)) == 3


def test_penetration_into_an_implicit_surface():
    h = Hand(GRIPPER, ["slide"], name="toy")
    q = torch.zeros(1, 1, dtype=torch.float64)
    far = AnalyticSphere(center=(0.0, 0.0, 1.0), radius=0.05)
    near = AnalyticSphere(center=(0.0, 0.0, 0.0), radius=0.03)
    assert float(h.penetration(far, q)) == 0.0
    deepest = float(torch.linalg.norm(h.collision_samples(q)[0], dim=-1).min())
    assert float(h.penetration(near, q)) == pytest.approx(0.03 - deepest, abs=1e-12)
