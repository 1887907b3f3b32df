import numpy as np
import pytest

from graspmoduli.objects import list_objects, make_object
from graspmoduli.pipeline import deform, reconstruct


@pytest.mark.parametrize("kernel", ["thin_plate", "matern32"])
def test_sphere_reconstruction_accuracy(kernel):
    obj = make_object("sphere", radius=0.04)
    rec = reconstruct(obj, kernel=kernel, touches=5, resolution=49, seed=0)
    # one view plus 5 touches: within a few millimetres of a 4 cm sphere (measured over seeds 0-2:
    # thin plate 1.6-3.7 mm, Matérn 3/2 with l = 1 3.7-6.6 mm; Matérn shrinks the unseen side)
    assert rec.metrics.chamfer < (0.005 if kernel == "thin_plate" else 0.008)
    assert rec.metrics.fscore[0.005] > 0.5
    assert rec.level_set.mesh.is_watertight
    vol = 4 / 3 * np.pi * 0.04**3
    assert rec.level_set.mesh.volume == pytest.approx(vol, rel=0.3 if kernel == "thin_plate" else 0.5)


@pytest.mark.slow
@pytest.mark.parametrize("kernel", ["thin_plate", "matern32"])
def test_more_touches_do_not_make_the_average_much_worse(kernel):
    cds = {0: [], 10: []}
    for name in list_objects():
        obj = make_object(name)
        for seed in (0, 1):
            for k in cds:
                cds[k].append(reconstruct(obj, kernel=kernel, touches=k, resolution=33, seed=seed).metrics.chamfer)
    mean0, mean10 = np.mean(cds[0]), np.mean(cds[10])
    assert mean10 <= 1.05 * mean0, (mean0, mean10)


def test_deform_endpoints_match_each_object():
    src, tgt = make_object("box"), make_object("spray_bottle")
    d = deform(src, tgt, ts=(0.0, 0.5, 1.0), kernels=("thin_plate",), resolution=33, touches=3)
    sets = d.level_sets["thin_plate"]
    assert len(sets) == 3
    # t = 0 is closer to the box than to the spray bottle and vice versa
    from graspmoduli.surfaces import chamfer_distance

    assert chamfer_distance(sets[0].mesh, src.mesh) < chamfer_distance(sets[0].mesh, tgt.mesh)
    assert chamfer_distance(sets[2].mesh, tgt.mesh) < chamfer_distance(sets[2].mesh, src.mesh)
    assert d.end_metrics["thin_plate"]["source"].chamfer < 0.02
