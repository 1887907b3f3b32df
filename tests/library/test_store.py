"""The library on disk: round trip, and clear errors for another format, an empty or a broken library."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from graspmoduli.library import FORMAT_VERSION, GraspLibrary, LibraryError
from graspmoduli.library.store import transform_grasps, transform_observation


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_round_trip_keeps_every_prototype(serial_library, tmp_path):
    lib = GraspLibrary.load(serial_library)
    lib.save(tmp_path)
    again = GraspLibrary.load(tmp_path)
    assert [p.name for p in again.prototypes] == [p.name for p in lib.prototypes]
    for a, b in zip(lib.prototypes, again.prototypes):
        assert np.array_equal(a.embedding.bits, b.embedding.bits)
        assert np.allclose(a.grasps.T_world_palm.numpy(), b.grasps.T_world_palm.numpy())
        assert np.allclose(a.observation.visual.numpy(), b.observation.visual.numpy())
        assert a.grasp_info == b.grasp_info


def test_other_format_version_is_refused(serial_library, tmp_path):
    lib = _copy(serial_library, tmp_path / "lib")
    meta = json.loads((lib / "library.json").read_text())
    meta["format_version"] = FORMAT_VERSION + 1
    (lib / "library.json").write_text(json.dumps(meta))
    with pytest.raises(LibraryError, match=f"format version {FORMAT_VERSION + 1}"):
        GraspLibrary.load(lib)


def test_empty_library_is_refused(serial_library, tmp_path):
    lib = _copy(serial_library, tmp_path / "lib")
    meta = json.loads((lib / "library.json").read_text())
    meta["prototypes"] = []
    (lib / "library.json").write_text(json.dumps(meta))
    with pytest.raises(LibraryError, match="no prototypes"):
        GraspLibrary.load(lib)
    with pytest.raises(LibraryError, match="no prototypes"):
        GraspLibrary([], {})


@pytest.mark.parametrize("damage", ["no_json", "bad_json", "no_arrays", "bad_grid"])
def test_broken_library_is_one_clear_error(serial_library, tmp_path, damage):
    lib = _copy(serial_library, tmp_path / "lib")
    if damage == "no_json":
        (lib / "library.json").unlink()
    elif damage == "bad_json":
        (lib / "library.json").write_text("{not json")
    elif damage == "no_arrays":
        (lib / "prototypes.npz").unlink()
    else:
        meta = json.loads((lib / "library.json").read_text())
        meta["embedding"]["cells"] = 32
        (lib / "library.json").write_text(json.dumps(meta))
    with pytest.raises(LibraryError):
        GraspLibrary.load(lib)


def test_shipped_library_loads():
    lib = GraspLibrary.load()
    assert len(lib) >= 1 and lib.n_grasps >= len(lib)
    assert lib.meta["format_version"] == FORMAT_VERSION
    assert "coverage" in lib.meta and lib.meta["n_shapes"] >= 200


def test_rigid_moves_of_observation_and_grasps_agree(serial_library):
    from graspmoduli.library.embedding import yaw_matrix

    p = GraspLibrary.load(serial_library).prototypes[0]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = yaw_matrix(0.7), [0.01, -0.02, 0.0]
    obs, g = transform_observation(p.observation, T), transform_grasps(p.grasps, T)
    assert np.allclose(obs.visual.numpy(), p.observation.visual.numpy() @ T[:3, :3].T + T[:3, 3])
    assert np.allclose(g.T_world_palm[0].numpy(), T @ p.grasps.T_world_palm[0].numpy())
    assert np.allclose(g.contacts.numpy(), p.grasps.contacts.numpy() @ T[:3, :3].T + T[:3, 3])
    assert np.allclose(g.q.numpy(), p.grasps.q.numpy())
