import numpy as np
import pytest

from graspmoduli.errors import InvalidArgumentError, UnknownObjectError
from graspmoduli.objects import default_params, list_objects, make_object, resolve_object

REQUIRED = {"box", "spray_bottle", "bottle", "cylinder", "sphere", "mug"}


def test_required_families_exist():
    assert REQUIRED <= set(list_objects())


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_builtin_is_closed_solid_on_the_table(name):
    obj = make_object(name)
    m = obj.mesh
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0
    assert m.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)  # stands on z = 0
    assert np.all(np.isfinite(m.vertices))
    assert 0.03 < obj.extent.max() < 0.3  # graspable sizes, metres


def test_box_volume_closed_form():
    obj = make_object("box", width=0.1, depth=0.04, height=0.2)
    assert obj.mesh.volume == pytest.approx(0.1 * 0.04 * 0.2, rel=1e-9)
    assert np.allclose(obj.extent, [0.1, 0.04, 0.2])


def test_sphere_volume_close_to_closed_form():
    r = 0.05
    assert make_object("sphere", radius=r).mesh.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.01)


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_family_varies_continuously(name):
    p = default_params(name)
    key = next(iter(p))
    a = make_object(name, **{key: p[key]})
    b = make_object(name, **{key: p[key] * 1.02})
    # a 2 % change of one size parameter moves the bounding box by a few percent at most
    assert np.abs(a.extent - b.extent).max() <= 0.05 * a.extent.max()


def test_mug_is_not_star_shaped():
    # a handle makes the mug genus 1: Euler characteristic V - E + F = 2 - 2g = 0
    assert make_object("mug").mesh.euler_number == 0
    assert make_object("spray_bottle").mesh.euler_number == 2


def test_unknown_object_lists_the_builtins():
    with pytest.raises(UnknownObjectError, match="spray_bottle"):
        make_object("teapot")
    with pytest.raises(UnknownObjectError):
        resolve_object("teapot")


@pytest.mark.parametrize(
    "name,params",
    [("box", {"width": -1}), ("box", {"width": float("nan")}), ("sphere", {"radius": 0}),
     ("bottle", {"neck_radius": 0.05}), ("mug", {"wall": 0.05}), ("box", {"colour": 1.0})],
)
def test_invalid_parameters_raise(name, params):
    with pytest.raises(InvalidArgumentError):
        make_object(name, **params)
