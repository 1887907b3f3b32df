"""Shared fixtures: small, deterministic observations of built-in objects (made by the code, no data files)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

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
