import mujoco
import numpy as np
import pytest
import torch
import trimesh

from graspmoduli.errors import InvalidArgumentError, MeshError
from graspmoduli.hands.sdh import load_sdh
from graspmoduli.sim import HAND_ACTUATED, build_scene, convex_parts
from graspmoduli.sim.scene import CONTACT_GROUPS, _coacd_cached


def test_actuated_order_is_the_hands():
    assert HAND_ACTUATED == tuple(load_sdh().actuated)


def test_scene_compiles_and_steps_without_warnings_weld_holds_the_palm(small_box):
    s = build_scene(small_box.mesh)
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.5]  # far above the box: no contact
    q = np.array([0.5, -0.3, 0.2, -0.3, 0.2, -0.3, 0.2])  # open: no finger touches another
    s.set_hand(T, q)
    for _ in range(250):
        mujoco.mj_step(s.model, s.data)
    assert all(int(w.number) == 0 for w in s.data.warning), [int(w.number) for w in s.data.warning]
    assert np.allclose(s.palm_pose(), T, atol=1e-4)  # the weld is a (stiff) soft constraint
    assert np.allclose(s.data.qpos[s.joint_qpos], q, atol=2e-3)  # actuators hold the targets
    assert s.hand_object_contacts() == 0 and s.hand_object_penetration() == 0.0
    p, R = s.object_pose()
    assert np.allclose(p, small_box.centroid, atol=1e-9) and np.allclose(R, np.eye(3))
    assert abs(s.model.body_mass[s.object_body] - 0.1) < 1e-12


def test_hand_link_poses_equal_the_kinematic_chain(small_box):
    s = build_scene(small_box.mesh)
    rng = np.random.default_rng(3)
    hand = load_sdh()
    lo, hi = hand.lower.numpy(), hand.upper.numpy()
    q = lo + (hi - lo) * rng.uniform(0.2, 0.8, 7)
    a = rng.normal(size=3)
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.rotation_matrix(np.linalg.norm(a), a)[:3, :3]
    T[:3, 3] = [0.1, -0.2, 0.4]
    s.set_hand(T, q)
    mujoco.mj_kinematics(s.model, s.data)
    frames = hand.forward_kinematics(torch.from_numpy(q))
    for link, Tl in frames.items():
        Tw = T @ Tl[0].numpy()
        b = s.model.body(link).id
        assert np.allclose(s.data.xpos[b], Tw[:3, 3], atol=1e-9), link
        assert np.allclose(s.data.xmat[b].reshape(3, 3), Tw[:3, :3], atol=1e-9), link


def test_contact_groups_name_the_hand_parts_touching(small_box, three_finger_grasp, one_side_grasp):
    s = build_scene(small_box.mesh)
    assert set(s.hand_geom_group) == set(s.hand_geoms) and set(s.hand_geom_group.values()) == set(CONTACT_GROUPS)
    by_name = {s.model.geom(g).name: grp for g, grp in s.hand_geom_group.items()}
    assert by_name["sdh_finger_13_link_geom0"] == "finger_1" and by_name["sdh_finger_22_link_geom1"] == "finger_2"
    assert by_name["sdh_thumb_3_link_geom0"] == "thumb"
    # the palm and the knuckle housings on its face (they cannot press on an object) are one group
    assert {by_name[n] for n in ("sdh_palm_link_geom0", "sdh_finger_11_link_geom1", "sdh_finger_21_link_geom0",
                                  "sdh_thumb_1_link_geom1")} == {"palm"}
    for (T, q, _, _), expected in ((three_finger_grasp, ["finger_1", "finger_2", "thumb"]),
                                   (one_side_grasp, ["finger_1", "finger_2"])):
        mujoco.mj_resetData(s.model, s.data)
        s.set_hand(T, q)
        mujoco.mj_forward(s.model, s.data)
        assert s.hand_object_contact_groups() == expected
    far = np.eye(4)
    far[:3, 3] = [0.0, 0.0, 0.6]
    s.set_hand(far, np.zeros(7))
    mujoco.mj_forward(s.model, s.data)
    assert s.hand_object_contact_groups() == []


def _l_shape():
    a = trimesh.creation.box(extents=[0.08, 0.03, 0.03])
    b = trimesh.creation.box(extents=[0.03, 0.03, 0.08])
    b.apply_translation([0.025, 0.0, 0.025])
    return trimesh.boolean.union([a, b], engine="manifold")


def test_convex_parts_of_convex_and_nonconvex_meshes(small_box, tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPMODULI_CACHE", str(tmp_path))
    _coacd_cached.cache_clear()
    box_parts = convex_parts(small_box.mesh)
    assert len(box_parts) == 1 and np.isclose(box_parts[0].volume, small_box.mesh.volume)
    L = _l_shape()
    assert not L.is_convex
    parts = convex_parts(L)
    assert len(parts) >= 2
    assert all(p.is_convex for p in parts)
    vol = sum(p.volume for p in parts)
    assert abs(vol - L.volume) / L.volume < 0.15
    assert L.convex_hull.volume > 1.3 * L.volume  # one hull would fill the corner
    hull = convex_parts(L, method="hull")
    assert len(hull) == 1 and np.isclose(hull[0].volume, L.convex_hull.volume)
    # deterministic, and the disk cache returns the same parts
    _coacd_cached.cache_clear()
    again = convex_parts(L)
    assert list((tmp_path / "coacd").glob("*.npz"))
    assert len(again) == len(parts)
    for p, r in zip(parts, again):
        assert np.allclose(np.sort(p.vertices, axis=0), np.sort(r.vertices, axis=0))


def test_bad_scene_input(small_box):
    with pytest.raises(InvalidArgumentError, match="mass"):
        build_scene(small_box.mesh, mass=0.0)
    with pytest.raises(InvalidArgumentError, match="friction"):
        build_scene(small_box.mesh, friction=(-0.1, 0.0, 0.0))
    with pytest.raises(InvalidArgumentError, match="method"):
        convex_parts(small_box.mesh, method="vhacd")
    with pytest.raises(MeshError, match="empty"):
        convex_parts(trimesh.Trimesh())
    bad = small_box.mesh.copy()
    bad.vertices[0] = np.nan
    with pytest.raises(MeshError, match="NaN"):
        build_scene(bad)
