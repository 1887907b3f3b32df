import numpy as np
import pytest

from graspmoduli.exploration import ObjectSetError, load_object_set


def test_shipped_sets_load_and_sample_deterministically():
    train, held = load_object_set("train"), load_object_set("heldout")
    assert train.name == "train" and held.name == "heldout"
    assert len(train.specs) == 5 and len(held.specs) == 4
    a = train.sample(np.random.default_rng(5))
    b = train.sample(np.random.default_rng(5))
    assert a.name == b.name and np.array_equal(a.mesh.vertices, b.mesh.vertices) and a.params == b.params


def test_sampled_objects_stand_on_the_table_near_the_origin():
    s = load_object_set("train")
    rng = np.random.default_rng(0)
    names = set()
    for _ in range(30):
        o = s.sample(rng)
        names.add(o.name)
        assert abs(o.mesh.bounds[0, 2]) < 1e-9  # standing on z = 0
        c = o.mesh.bounds.mean(axis=0)
        assert np.hypot(c[0], c[1]) <= s.offset + 1e-9
        assert o.mesh.is_watertight
    assert names == {"box", "cylinder", "bottle", "sphere", "hex_prism"}


def test_heldout_never_overlaps_training():
    train, held = load_object_set("train"), load_object_set("heldout")
    t = {s.label: s for s in train.specs}
    for h in held.specs:
        if h.label not in t:
            continue
        # a family in both sets: some size range must be disjoint from training's
        tr = t[h.label].params
        assert any(k in tr and (hi < tr[k][0] or lo > tr[k][1]) for k, (lo, hi) in h.params.items()), h.label


@pytest.mark.parametrize("text, needle", [
    ('[[objects]]\nmesh = "nope.stl"\n', "not found"),
    ('name = "x"\n', "lists no"),
    ('[[objects]]\nfamily = "teapot"\n', "unknown family"),
    ('[[objects]]\nfamily = "box"\nparams = { colour = 1 }\n', "no parameter"),
    ('[[objects]]\nfamily = "box"\nparams = { width = [0.09, 0.05] }\n', "lo <= hi"),
    ('[[objects]]\nfamily = "box"\nmesh = "a.stl"\n', "exactly one"),
    ("[[objects]\n", "cannot read"),
])
def test_bad_object_sets(tmp_path, text, needle):
    p = tmp_path / "set.toml"
    p.write_text(text)
    with pytest.raises(ObjectSetError, match=needle):
        load_object_set(p)


def test_missing_set():
    with pytest.raises(ObjectSetError, match="no shipped object set"):
        load_object_set("validation")
    with pytest.raises(ObjectSetError, match="not found"):
        load_object_set("/nonexistent/set.toml")
