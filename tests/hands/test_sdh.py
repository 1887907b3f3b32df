import math

import mujoco
import numpy as np
import pytest
import torch

from graspmoduli._resources import data_path
from graspmoduli.errors import HandModelError, InvalidPointsError, JointLimitError, JointLimitWarning, UnknownLinkError
from graspmoduli.hands import Hand, load_sdh, matrix_to_palm_pose, palm_pose_to_matrix
from graspmoduli.hands.sdh import FINGERS, TIP
from graspmoduli.hands.sdh_model import ACTUATED_JOINTS, mjcf_text, urdf_text


@pytest.fixture(scope="module")
def sdh():
    return load_sdh()


def lib_fingertip(a0, a1, a2, finger):
    """SDHLibrary's _GetFingerXYZ (mm, library frame) mapped to the URDF palm frame (m), reference §3.2."""
    l1, l2, h = 86.5, 68.5, 17.0
    r = l1 * math.sin(a1) + l2 * math.sin(a1 + a2)
    fx, fy = {0: (-1, -1), 1: (1, 1), 2: (1, -1)}[finger]
    ox, oy = {0: (33.0, 19.053), 1: (0.0, -38.105), 2: (-33.0, 19.053)}[finger]
    x = fx * r * math.sin(a0) + ox
    y = fy * r * math.cos(a0) + oy
    z = l1 * math.cos(a1) + l2 * math.cos(a1 + a2) + h
    return np.array([y, -x, z + 74.0]) / 1000.0


def _random_q(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor([0.0] + [-math.pi / 2] * 6, dtype=torch.float64)
    hi = torch.tensor([math.pi / 2] * 7, dtype=torch.float64)
    return lo + (hi - lo) * torch.rand(n, 7, generator=g, dtype=torch.float64)


def test_fingertips_match_sdhlibrary_closed_form(sdh):
    q = _random_q(50)
    tips = sdh.fingertips(q).numpy()
    for b in range(50):
        a = q[b].numpy()
        ref = [lib_fingertip(a[0], a[1], a[2], 0), lib_fingertip(0.0, a[3], a[4], 1), lib_fingertip(a[0], a[5], a[6], 2)]
        assert np.abs(tips[b] - np.array(ref)).max() < 1e-4  # 0.1 mm (SDHLibrary rounds the base offsets)


def test_zero_pose_points_fingers_up(sdh):
    tips = sdh.fingertips(torch.zeros(7, dtype=torch.float64))[0]
    assert np.allclose(tips[:, 2].numpy(), 0.246, atol=1e-9)
    assert np.allclose(tips.numpy(), [[0.01905, -0.033, 0.246], [-0.03811, 0, 0.246], [0.01905, 0.033, 0.246]], atol=1e-9)


def test_coupled_fingers_rotate_opposite_ways(sdh):
    q = torch.zeros(2, 7, dtype=torch.float64)
    q[1, 0] = 0.5
    q[:, [1, 5]] = 0.8  # flex F1 and F3 so the rotation moves their tips
    T = sdh.forward_kinematics(q)
    yaw = lambda R: math.atan2(float(R[1, 0]), float(R[0, 0]))  # noqa: E731
    wrap = lambda a: (a + math.pi) % (2 * math.pi) - math.pi  # noqa: E731
    d11 = wrap(yaw(T["sdh_finger_11_link"][1]) - yaw(T["sdh_finger_11_link"][0]))
    d21 = wrap(yaw(T["sdh_finger_21_link"][1]) - yaw(T["sdh_finger_21_link"][0]))
    assert d11 == pytest.approx(0.5) and d21 == pytest.approx(-0.5)
    # at q0 = pi/2 the two coupled fingers face each other along palm y
    q = torch.zeros(7, dtype=torch.float64)
    q[0] = math.pi / 2
    T = sdh.forward_kinematics(q)
    x11 = T["sdh_finger_11_link"][0, :3, 0]
    x21 = T["sdh_finger_21_link"][0, :3, 0]
    assert torch.allclose(x11, torch.tensor([0.0, -1, 0], dtype=torch.float64), atol=1e-12)
    assert torch.allclose(x21, torch.tensor([0.0, 1, 0], dtype=torch.float64), atol=1e-12)


def test_jacobian_matches_finite_differences_and_autograd(sdh):
    q = _random_q(4, 1)
    p = torch.tensor([TIP, (0.01, 0.0, 0.03)], dtype=torch.float64)
    link = FINGERS["F3"][1]
    J = sdh.point_jacobian(q, link, p)
    assert J.shape == (4, 2, 3, 7)
    eps = 1e-6
    fd = torch.stack([(sdh.points(q + eps * e, link, p, limits="ignore") - sdh.points(q - eps * e, link, p, limits="ignore"))
                      / (2 * eps) for e in torch.eye(7, dtype=torch.float64)], dim=-1)
    assert torch.allclose(J, fd, atol=1e-8)
    qq = q.clone().requires_grad_(True)
    tip = sdh.points(qq, link, p[:1])[:, 0, 0].sum()
    (g,) = torch.autograd.grad(tip, qq)
    assert torch.allclose(g, J[:, 0, 0, :], atol=1e-10)


def test_palm_pose_moves_everything(sdh):
    pose = torch.tensor([[0.1, -0.2, 0.3, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0]], dtype=torch.float64)  # a rotation
    T = palm_pose_to_matrix(pose)
    assert torch.allclose(matrix_to_palm_pose(T), pose, atol=1e-12)
    q = _random_q(1, 2)
    tips0 = sdh.fingertips(q)
    tips = sdh.fingertips(q, T)
    ref = tips0 @ T[0, :3, :3].T + T[0, :3, 3]
    assert torch.allclose(tips, ref, atol=1e-12)


def test_pads_texels_and_collision_points(sdh):
    tex = sdh.texels(torch.zeros(7, dtype=torch.float64))
    assert sum(v[0].shape[1] for v in tex.values()) == 486  # 3 x (84 + 78)
    p, n = tex["F2_proximal"]
    assert p.shape == (1, 84, 3) and torch.allclose(n.norm(dim=-1), torch.ones(1, 84, dtype=torch.float64))
    # the thumb's pad faces palm +x (toward the other fingers) at the zero pose
    assert torch.allclose(n[0, 0], torch.tensor([1.0, 0, 0], dtype=torch.float64))
    d = tex["F1_distal"][1][0]
    assert float(d[:, 2].max()) > 0.4  # the curved rows tilt toward the tip (28.5 deg at row 0)
    cs = sdh.collision_samples(torch.zeros(7, dtype=torch.float64))
    assert cs.shape[0] == 1 and cs.shape[1] > 1000


def test_eigengrasps(sdh):
    E = sdh.eigengrasps
    assert torch.allclose(E @ E.T, torch.eye(3, dtype=torch.float64), atol=1e-12)
    q = sdh.from_eigengrasps(torch.tensor([[0.0, 1.0, 0.0]], dtype=torch.float64))
    assert q[0, 0] == pytest.approx(math.pi / 3) and q[0, 1] == pytest.approx(1 / math.sqrt(3))


def test_bad_input(sdh):
    with pytest.raises(InvalidPointsError, match=r"\(B, 7\)"):
        sdh.fingertips(torch.zeros(6, dtype=torch.float64))
    with pytest.raises(InvalidPointsError, match="finite"):
        sdh.fingertips(torch.full((7,), float("nan"), dtype=torch.float64))
    q = torch.zeros(7, dtype=torch.float64)
    q[1] = 3.0
    with pytest.warns(JointLimitWarning, match="clamped"):
        tips = sdh.fingertips(q)
    q2 = q.clone()
    q2[1] = math.pi / 2
    assert torch.allclose(tips, sdh.fingertips(q2))
    with pytest.raises(JointLimitError):
        sdh.fingertips(q, limits="raise")
    with pytest.raises(UnknownLinkError, match="sdh_palm_link"):
        sdh.link_index("sdh_finger_99_link")
    with pytest.raises(HandModelError):
        Hand(urdf_text(), ACTUATED_JOINTS[:6])  # the thumb distal joint is neither actuated nor coupled


def test_committed_model_files_are_generated():
    assert data_path("models/sdh/sdh.urdf").read_text() == urdf_text()
    assert data_path("models/sdh/sdh.xml").read_text() == mjcf_text()


def test_mjcf_compiles_steps_without_warnings_and_matches_the_urdf(sdh):
    m = mujoco.MjModel.from_xml_path(str(data_path("models/sdh/scene.xml")))
    d = mujoco.MjData(m)
    assert m.nu == 7 and m.neq == 1
    rng = np.random.default_rng(0)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    for k in range(int(1.0 / m.opt.timestep)):
        if k % 100 == 0:
            d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(m, d)
    assert np.isfinite(d.qpos).all()
    assert all(int(w.number) == 0 for w in d.warning), [int(w.number) for w in d.warning]
    # the coupling holds in simulation
    j = lambda name: m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]  # noqa: E731
    assert abs(d.qpos[j("sdh_finger_21_joint")] - d.qpos[j("sdh_knuckle_joint")]) < 2e-2
    # link poses: set the actuated joints, compare body frames with the URDF chain
    q = _random_q(1, 3)[0].numpy()
    d.qpos[:] = 0
    for name, val in zip(ACTUATED_JOINTS, q):
        d.qpos[j(name)] = val
    d.qpos[j("sdh_finger_21_joint")] = q[0]
    mujoco.mj_kinematics(m, d)
    T = sdh.forward_kinematics(torch.from_numpy(q))
    for link, Tl in T.items():
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
        assert np.allclose(d.xpos[b], Tl[0, :3, 3].numpy(), atol=1e-9)
        assert np.allclose(d.xmat[b].reshape(3, 3), Tl[0, :3, :3].numpy(), atol=1e-9)
