"""The shape embedding: closed-form volumes, exact yaw alignment, the fast distance against a naive one."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from graspmoduli.library.embedding import CELLS, SIDE, YAWS, alignment, distances, embed, yaw_matrix


class Box:
    """Analytic box (negative inside) at ``center`` (its floor on z = 0), turned by ``yaw`` about the vertical."""

    def __init__(self, size, center=(0.0, 0.0), yaw=0.0):
        self.h = torch.tensor(size, dtype=torch.float64) / 2
        self.c = torch.tensor([center[0], center[1], size[2] / 2], dtype=torch.float64)
        self.R = torch.as_tensor(yaw_matrix(yaw))

    def value(self, x):
        local = (x - self.c) @ self.R  # R^T (x - c)
        return ((local.abs() - self.h).max(dim=-1).values)


def _observed(surface, n=400, seed=0):
    """Points on the box's faces (what a sensor would give), world frame."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3))
    k = rng.integers(0, 3, n)
    p[np.arange(n), k] = np.sign(p[np.arange(n), k])
    local = p * surface.h.numpy()
    return local @ surface.R.numpy().T + surface.c.numpy()


def test_volume_of_a_box_is_its_cells():
    b = Box((0.06, 0.045, 0.12))
    e = embed(b, _observed(b), 0.0, yaws=1)
    cell = SIDE / CELLS
    # cell centres inside the box: whole cells per axis, within one cell of the true size
    assert abs(e.volume_cm3 - 0.06 * 0.045 * 0.12 * 1e6) < 0.5 * 0.06 * 0.045 * 0.12 * 1e6 * cell / 0.045 * 3
    assert e.extent[2] == pytest.approx(0.12, abs=cell)
    assert sorted(e.extent[:2], reverse=True) == list(e.extent[:2])
    assert e.extent[0] == pytest.approx(0.06, abs=cell) and e.extent[1] == pytest.approx(0.045, abs=cell)


def test_quarter_turn_is_matched_exactly_at_its_yaw_row():
    a = Box((0.08, 0.04, 0.10))
    b = Box((0.08, 0.04, 0.10), yaw=math.pi / 2)
    ea, eb = embed(a, _observed(a), 0.0), embed(b, _observed(b), 0.0)
    D, J = distances([eb], [ea])
    # the grid is symmetric under quarter turns: the prototype turned by 90 degrees is the query, cell for cell
    assert J[0, 0] % (YAWS // 2) == YAWS // 4
    assert D[0, 0] == pytest.approx(0.0, abs=1e-9)
    D0, _ = distances([eb], [ea])
    assert D0[0, 0] <= distances([ea], [ea])[0][0, 0] + 1e-9


def test_distance_grows_with_the_shape_difference():
    base = Box((0.06, 0.05, 0.12))
    e0 = embed(base, _observed(base), 0.0)
    near, far = Box((0.075, 0.05, 0.12)), Box((0.10, 0.08, 0.20))
    D, _ = distances([embed(near, _observed(near), 0.0, yaws=1), embed(far, _observed(far), 0.0, yaws=1)], [e0])
    assert 0 < D[0, 0] < D[1, 0]


def test_fast_distance_equals_naive_xor_count():
    shapes = [Box((0.05 + 0.01 * i, 0.04, 0.1 + 0.02 * i), center=(0.01 * i, 0.0), yaw=0.3 * i) for i in range(3)]
    embs = [embed(s, _observed(s, seed=i), 0.0) for i, s in enumerate(shapes)]
    D, J = distances(embs, embs)
    cell = (SIDE / CELLS * 100) ** 3
    for q in range(3):
        for p in range(3):
            naive = [np.count_nonzero(embs[q].occupancy(0) ^ embs[p].occupancy(j)) * cell for j in range(YAWS)]
            assert D[q, p] == pytest.approx(min(naive))
            assert naive[J[q, p]] == pytest.approx(min(naive))


def test_alignment_carries_the_prototype_onto_the_query():
    a = Box((0.08, 0.04, 0.10), center=(0.02, -0.01))
    b = Box((0.08, 0.04, 0.10), center=(-0.03, 0.02), yaw=math.pi / 2)
    ea, eb = embed(a, _observed(a), 0.0), embed(b, _observed(b), 0.0)
    _, J = distances([eb], [ea])
    T = alignment(ea, eb, int(J[0, 0]))
    corners = np.array([[sx * 0.04, sy * 0.02, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, 0.1)])
    moved = (corners + [0.02, -0.01, 0.0]) @ T[:3, :3].T + T[:3, 3]
    with torch.no_grad():  # every corner of a lands on the surface of b
        assert np.abs(b.value(torch.as_tensor(moved)).numpy()).max() < SIDE / CELLS
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and T[2, 3] == pytest.approx(0.0)
