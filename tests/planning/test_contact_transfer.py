import math

import numpy as np
import pytest
import torch

from graspmoduli.errors import EmptyLevelSetError, InvalidArgumentError
from graspmoduli.grasps import Grasp, l1_quality
from graspmoduli.objects import ModelFrame
from graspmoduli.planning import transfer_contacts
from graspmoduli.surfaces import EllipsoidSurface, ShapePath, SphereSurface

FRAME = ModelFrame(center=(0.0, 0.0, 0.0), scale=1.5 / 0.09)
OCTA = torch.tensor([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=torch.float64)


@pytest.fixture(scope="module")
def path():
    return ShapePath(SphereSurface(radius=0.05, frame=FRAME), EllipsoidSurface(axes=(0.05, 0.05, 0.08), frame=FRAME))


def test_symmetric_grasp_follows_the_analytic_trend(path):
    g = Grasp(0.05 * OCTA, OCTA, torch.zeros(3, dtype=torch.float64))
    trace = transfer_contacts(path, g, ts=np.linspace(0, 1, 6), ascent_iters=0)
    for st in trace:
        z_t = 1.0 / ((1 - st.t) / 0.05 + st.t / 0.08)  # where γ(t) = 0 on the z axis, in closed form
        ref = torch.cat([0.05 * OCTA[:4], torch.tensor([[0, 0, z_t], [0, 0, -z_t]], dtype=torch.float64)])
        assert torch.allclose(st.grasp.contacts, ref, atol=1e-9)
        assert torch.allclose(st.grasp.normals, OCTA, atol=1e-9)
        # the same contacts in closed form, with the transfer's torque radius (the blended shape's
        # farthest point is off the axes, so ρ has no closed form)
        analytic = Grasp(ref, OCTA, torch.zeros(3, dtype=torch.float64), torque_radius=st.grasp.torque_radius)
        assert st.quality == pytest.approx(float(l1_quality(analytic)), abs=1e-9)
        assert float(st.grasp.center_of_mass.abs().max()) < 1e-9  # by symmetry
        assert st.quality > 0 and st.residual < 1e-9
    qs = [st.quality for st in trace]
    assert all(b < a for a, b in zip(qs, qs[1:]))  # elongating the object lowers the scale-invariant Q


def test_ascent_improves_and_keeps_contacts_on_the_surface(path):
    ang = (0.0, 1.8, 3.6)
    n = torch.tensor([[math.cos(a), math.sin(a), 0.1] for a in ang], dtype=torch.float64)
    n = n / n.norm(dim=1, keepdim=True)
    g = Grasp(0.05 * n, n, torch.zeros(3, dtype=torch.float64))
    plain = transfer_contacts(path, g, ts=(0.0, 0.5, 1.0), ascent_iters=0)
    climbed = transfer_contacts(path, g, ts=(0.0, 0.5, 1.0), ascent_iters=10)
    for a, b in zip(plain, climbed):
        assert b.signed_quality >= a.signed_quality - 1e-12
        assert b.residual < 1e-8
    assert climbed[0].quality > plain[0].quality + 0.01
    again = transfer_contacts(path, g, ts=(0.0, 0.5, 1.0), ascent_iters=10)
    assert all(torch.equal(x.grasp.contacts, y.grasp.contacts) for x, y in zip(climbed, again))  # deterministic


def test_bad_input(path):
    g = Grasp(0.05 * OCTA, OCTA, torch.zeros(3, dtype=torch.float64))
    with pytest.raises(InvalidArgumentError):
        transfer_contacts(path, g, ts=(0.5, 0.2))
    with pytest.raises(InvalidArgumentError):
        transfer_contacts(path, Grasp(g.contacts[None], g.normals[None], g.center_of_mass[None]))
    tiny = EllipsoidSurface(axes=(0.05, 0.05, 0.08), frame=FRAME)
    tiny.value = lambda x: torch.linalg.norm(x, dim=-1) + 1.0  # encloses nothing
    tiny.value_and_gradient = lambda x: (tiny.value(x), x / torch.linalg.norm(x, dim=-1, keepdim=True))
    torn = ShapePath(SphereSurface(radius=0.05, frame=FRAME), tiny)
    with pytest.raises(EmptyLevelSetError, match="tears"):
        transfer_contacts(torn, g, ts=(0.0, 1.0))
