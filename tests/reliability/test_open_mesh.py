"""Penetration on open meshes is measured or marked, never a silent 0.

A can without its lid (a trimesh cylinder with the top faces removed) is not watertight, so
``mesh.contains`` cannot decide what is inside it. The SDH pushed 24 mm into it — through the missing lid,
and into its wall — must report ≈ 24 mm, as it does on the closed can.
"""

import numpy as np
import pytest
import torch
import trimesh

from graspmoduli.hands import load_sdh
from graspmoduli.planning import criteria
from graspmoduli.planning.criteria import true_mesh_score

DEPTH = 0.024


@pytest.fixture(scope="module")
def hand():
    return load_sdh()


def _can(radius, height, *, lid=True):
    """Standing on z = 0, axis z; without the faces of the top plane when ``lid`` is False."""
    m = trimesh.creation.cylinder(radius=radius, height=height, sections=128)
    m.apply_translation([0.0, 0.0, height / 2])
    if lid:
        return m
    top = np.isclose(m.triangles[:, :, 2], height).all(axis=1)
    out = trimesh.Trimesh(m.vertices, m.faces[~top], process=False)
    out.remove_unreferenced_vertices()
    assert not out.is_watertight
    return out


def _samples(hand, T, q):
    return hand.collision_samples(q, T, limits="ignore")[0].numpy()


def _pose(R, p):
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = torch.as_tensor(R, dtype=torch.float64)
    T[:3, 3] = torch.as_tensor(p, dtype=torch.float64)
    return T[None]


Q_STRAIGHT = torch.zeros(1, 7, dtype=torch.float64)  # fingers straight along palm +z


def test_fingers_pushed_24_mm_through_the_missing_lid(hand):
    """Fingers pointing down into a wide can, their tips 24 mm below the rim and > 24 mm from the wall: the
    nearest surface of the solid is the (missing) lid's plane, 24 mm above."""
    R, H = 0.09, 0.15
    flip = np.diag([1.0, -1.0, -1.0])  # palm z = world -z
    tip = _samples(hand, _pose(np.eye(3), [0, 0, 0]), Q_STRAIGHT)[:, 2].max()
    T = _pose(flip, [0.0, 0.0, H - DEPTH + tip])
    contacts = np.array([[R, 0.0, H / 2], [-R / 2, R * 0.866, H / 2], [-R / 2, -R * 0.866, H / 2]])
    closed = true_mesh_score(hand, _can(R, H), T, Q_STRAIGHT, contacts)
    open_ = true_mesh_score(hand, _can(R, H, lid=False), T, Q_STRAIGHT, contacts)
    assert closed.penetration_measured_on == "mesh"
    assert open_.penetration_measured_on == "repaired mesh" and not open_.watertight
    assert abs(closed.penetration_m - DEPTH) < 1e-6
    assert abs(open_.penetration_m - DEPTH) < 1e-6
    assert not open_.success  # 24 mm inside
    assert abs(open_.quality - closed.quality) < 1e-6  # the same solid: the same centre of mass


def _into_the_wall(hand, R, H):
    """The palm beside a standing can, fingers horizontal (palm z = world +x), the thumb's tip 24 mm into the
    wall at mid-height; returns the pose and the depth of every sample inside the infinite cylinder."""
    R_palm = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # palm x = world -z, z = world +x
    tip = _samples(hand, _pose(np.eye(3), [0, 0, 0]), Q_STRAIGHT)[:, 2].max()
    T = _pose(R_palm, [-R - tip + DEPTH, 0.0, H / 2])  # the thumb (palm x = -0.038) 38 mm above mid-height
    p = _samples(hand, T, Q_STRAIGHT)
    rho = np.hypot(p[:, 0], p[:, 1])
    depth = np.minimum(R - rho, np.minimum(p[:, 2], H - p[:, 2]))
    return T, depth


@pytest.mark.parametrize("fill", [True, False], ids=["repaired mesh", "winding number"])
def test_thumb_pushed_24_mm_into_the_wall_of_an_open_can(hand, fill, monkeypatch):
    R, H = 0.05, 0.2
    T, depth = _into_the_wall(hand, R, H)
    expected = depth.max()
    assert abs(expected - DEPTH) < 1e-3  # the deepest sample is the thumb's tip
    if not fill:  # no repair: the inside is decided by the generalized winding number
        monkeypatch.setattr(criteria.trimesh.repair, "fill_holes", lambda mesh, use_fan=False: False)
    contacts = np.array([[R, 0.0, H / 2], [-R / 2, R * 0.866, H / 2], [-R / 2, -R * 0.866, H / 2]])
    s = true_mesh_score(hand, _can(R, H, lid=False), T, Q_STRAIGHT, contacts)
    closed = true_mesh_score(hand, _can(R, H), T, Q_STRAIGHT, contacts)
    assert s.penetration_measured_on == ("repaired mesh" if fill else "winding number")
    polygon = R * (1 - np.cos(np.pi / 128))  # the 128-gon's wall is this much inside the circle, at most
    assert abs(s.penetration_m - expected) < polygon + 1e-6
    assert abs(s.penetration_m - closed.penetration_m) < 1e-9
    assert not s.success
    # the centre of mass of the winding-number solid (a 16³ grid) is within a grid cell of the true one
    assert abs(s.quality - closed.quality) < 0.02


def test_unmeasured_penetration_is_none_and_never_a_success(hand, monkeypatch):
    """No repair and no winding number (too large for it): not measured, so no success, though the contacts
    are on the mesh, force closed, and the hand is far away."""
    monkeypatch.setattr(criteria.trimesh.repair, "fill_holes", lambda mesh, use_fan=False: False)
    monkeypatch.setattr(criteria, "_WINDING_BUDGET", 0)
    R, H = 0.05, 0.2
    far = _pose(np.eye(3), [1.0, 1.0, 1.0])
    contacts = np.array([[R, 0.0, H / 2], [-R / 2, R * 0.866, H / 2], [-R / 2, -R * 0.866, H / 2]])
    s = true_mesh_score(hand, _can(R, H, lid=False), far, Q_STRAIGHT, contacts)
    measured = true_mesh_score(hand, _can(R, H), far, Q_STRAIGHT, contacts)
    assert measured.success and measured.penetration_m == 0.0
    assert s.penetration_m is None and s.penetration_measured_on is None and not s.success
