"""Shared fixtures: small, deterministic observations of built-in objects (made by the code, no data files),
and SDH grasps made by closing the fingers on a small box (no planner, no randomness)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graspmoduli.grasps import Grasp, l1_quality
from graspmoduli.hands.touch import SDHTouch
from graspmoduli.objects import make_object
from graspmoduli.sensing import observe


class AnalyticSphere:
    """f(x) = |x - c| - r in world units (negative inside), with the ImplicitSurface interface."""

    def __init__(self, center=(0.0, 0.0, 0.0), radius=0.05, frame=None):
        from graspmoduli.objects import ModelFrame

        self.c = torch.tensor(center, dtype=torch.float64)
        self.r = radius
        self.frame = frame or ModelFrame(center=tuple(center), scale=1.5 / (1.4 * radius))

    def value(self, x):
        return torch.linalg.norm(x - self.c, dim=-1) - self.r

    def gradient(self, x):
        d = x - self.c
        return d / torch.linalg.norm(d, dim=-1, keepdim=True)


@pytest.fixture(scope="session")
def sphere_obj():
    return make_object("sphere")


@pytest.fixture(scope="session")
def sphere_obs(sphere_obj):
    return observe(sphere_obj.mesh, n_visual=150, touches=5, seed=3)


@pytest.fixture(scope="session")
def box_obs():
    return observe(make_object("box").mesh, n_visual=150, touches=5, seed=4)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)

#: palm approaching the box's -y face along +y, opposition (thumb vs fingers) along world x, centred
PALM = np.array([[1.0, 0.0, 0.0, 0.0095], [0.0, 0.0, 1.0, -0.16], [0.0, -1.0, 0.0, 0.05], [0.0, 0.0, 0.0, 1.0]])
PRESHAPE = np.array([0.0, -0.5, 0.5, -0.5, 0.5, -0.5, 0.5])


@pytest.fixture(scope="session")
def small_box():
    return make_object("box", width=0.05, depth=0.05, height=0.10)


def _closed(box, fingers, q0):
    contacts, q = SDHTouch(fingers=fingers).close(box.mesh, PALM, q0)
    c = torch.tensor(np.array([x.point for x in contacts]))
    n = torch.tensor(np.array([x.normal for x in contacts]))
    Q = float(l1_quality(Grasp(c, n, torch.from_numpy(box.centroid))))
    return q, Q, contacts


@pytest.fixture(scope="session")
def three_finger_grasp(small_box):
    """``(T, q, Q, contacts)``: all three fingers closed until their pads meet the box (force closed)."""
    q, Q, contacts = _closed(small_box, ("F1", "F2", "F3"), PRESHAPE)
    return PALM, q, Q, contacts


@pytest.fixture(scope="session")
def one_side_grasp(small_box):
    """Two fingers on the +x face, the thumb opened wide (-1.2 rad) and never touching: Q = 0."""
    q0 = PRESHAPE.copy()
    q0[3:5] = [-1.2, 0.0]
    q, Q, contacts = _closed(small_box, ("F1", "F3"), q0)
    return PALM, q, Q, contacts
