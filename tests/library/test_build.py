"""The library build: serial and Ray give the same library, a killed build resumes, the coverage rule."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from graspmoduli.library import BuildSettings, GraspLibrary, LibraryError, build_library
from graspmoduli.library import build as build_mod
from tests.library.conftest import TINY


def _comparable(folder: Path) -> dict:
    meta = json.loads((folder / "library.json").read_text())
    for k in ("build_seconds_this_run", "runner"):
        meta.pop(k)
    meta["transfers"].pop("median_seconds")
    return meta


@pytest.mark.slow
def test_ray_build_equals_serial_build(serial_library, tmp_path):
    build_library("train", tmp_path, TINY, workers=2, progress=False)
    assert _comparable(tmp_path) == _comparable(serial_library)
    a, b = np.load(tmp_path / "prototypes.npz"), np.load(serial_library / "prototypes.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        assert np.array_equal(a[k], b[k]), k


def test_killed_build_resumes_without_redoing_finished_work(serial_library, tmp_path, monkeypatch):
    calls = {"transfer": 0}
    real = build_mod.transfer_pair

    def dies_after_two(*args):
        calls["transfer"] += 1
        if calls["transfer"] > 2:
            raise KeyboardInterrupt  # the build is killed mid-stage
        return real(*args)

    monkeypatch.setattr(build_mod, "transfer_pair", dies_after_two)
    with pytest.raises(KeyboardInterrupt):
        build_library("train", tmp_path, TINY, serial=True, progress=False)
    assert not (tmp_path / "library.json").exists()
    done = sorted(p.name for p in (tmp_path / "build" / "transfers").iterdir())
    assert len(done) == 2 and not any(n.endswith(".tmp") for n in done)
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "build").rglob("*.*")}

    counted = {"shapes": 0, "plans": 0, "transfers": 0}
    for name, key in (("sense_shape", "shapes"), ("plan_prototype", "plans"), ("transfer_pair", "transfers")):
        fn = getattr(build_mod, name) if name != "transfer_pair" else real

        def wrapped(*args, _fn=fn, _key=key):
            counted[_key] += 1
            return _fn(*args)

        monkeypatch.setattr(build_mod, name, wrapped)
    build_library("train", tmp_path, TINY, serial=True, progress=False)
    assert counted["shapes"] == 0 and counted["plans"] == 0
    assert counted["transfers"] == len(list((tmp_path / "build" / "transfers").iterdir())) - 2
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())  # finished results untouched
    assert _comparable(tmp_path) == _comparable(serial_library)


def test_resume_with_other_settings_is_refused(serial_library, tmp_path):
    import shutil

    shutil.copytree(serial_library, tmp_path / "lib")
    other = BuildSettings(**{**TINY.__dict__, "seed": 1})
    with pytest.raises(LibraryError, match="other settings"):
        build_library("train", tmp_path / "lib", other, serial=True, progress=False)


def test_a_build_begun_before_the_texel_choice_was_recorded_resumes_as_nearest(serial_library, tmp_path):
    """A build folder whose settings do not name carry_texels was begun with the nearest texels: it resumes with
    ``carry_texels="nearest"`` and is refused with the own texels."""
    import shutil

    shutil.copytree(serial_library, tmp_path / "lib")
    f = tmp_path / "lib" / "build" / "settings.json"
    rec = json.loads(f.read_text())
    rec["settings"].pop("carry_texels")
    f.write_text(json.dumps(rec))
    with pytest.raises(LibraryError, match="other settings"):
        build_library("train", tmp_path / "lib", TINY, serial=True, progress=False)
    lib = build_library("train", tmp_path / "lib", BuildSettings(**{**TINY.__dict__, "carry_texels": "nearest"}),
                        serial=True, progress=False)
    assert lib.meta["settings"]["carry_texels"] == "nearest"


def test_built_library_loads_and_ranks(serial_library):
    lib = GraspLibrary.load(serial_library)
    assert 1 <= len(lib) <= TINY.prototypes
    for p in lib.prototypes:
        assert len(p.grasps) >= 1 and all(g["physics"]["success"] for g in p.grasp_info)
    ranked = lib.rank(lib.prototypes[0].embedding)
    assert ranked[0][0] == 0 and ranked[0][1] == 0.0  # a prototype is nearest itself, at yaw 0
    for f in ("MODEL_CARD.md", "coverage.json", "coverage.png"):
        assert (serial_library / f).stat().st_size > 0
    assert "graspmoduli library build" in (serial_library / "MODEL_CARD.md").read_text()


def _cli_build_args(folder, settings) -> list[str]:
    return ["library", "build", "--set", "train", "--out", str(folder), "--serial", "--shapes", str(settings.shapes),
            "--candidates", str(settings.candidates), "--neighbours", str(settings.neighbours), "--grasps",
            str(settings.grasps), "--prototypes", str(settings.prototypes), "--chains", str(settings.chains),
            "--iters", str(settings.iters), "--refine", str(settings.refine)]


def test_cli_library_build_finishes_a_build_and_records_its_command(serial_library, tmp_path, capsys):
    """`graspmoduli library build` on a folder whose tasks are all done: only the selection runs, the same library
    is written, and the model card's rebuild command is the one run."""
    import shutil

    from graspmoduli.cli import main

    shutil.copytree(serial_library, tmp_path / "lib")
    (tmp_path / "lib" / "library.json").unlink()
    args = _cli_build_args(tmp_path / "lib", TINY)
    assert main(args) == 0
    assert "prototypes" in capsys.readouterr().out
    assert _comparable(tmp_path / "lib") | {"command": ""} == _comparable(serial_library) | {"command": ""}
    assert "graspmoduli library build --set train --out " in (tmp_path / "lib" / "MODEL_CARD.md").read_text()
    other = _cli_build_args(tmp_path / "lib", BuildSettings(**{**TINY.__dict__, "chains": 4}))
    assert main(other) == 2  # a build folder with other settings: one line, nothing lost
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other settings" in err[0]
    assert (tmp_path / "lib" / "library.json").exists()


def test_bad_settings_are_refused(tmp_path):
    with pytest.raises(LibraryError.__mro__[1], match="candidates"):
        build_library("train", tmp_path, BuildSettings(shapes=2, candidates=3), serial=True)
    with pytest.raises(LibraryError.__mro__[1], match="positive integer"):
        build_library("train", tmp_path, BuildSettings(shapes=0), serial=True)
    with pytest.raises(LibraryError.__mro__[1], match="carry_texels must be one of own, nearest"):
        build_library("train", tmp_path, BuildSettings(carry_texels="closest"), serial=True)


# ------------------------------------------------------------------------------------------ the coverage rule
def _pair(est, phys):
    return {"estimate_success": est, "physics_success": phys}


def test_coverage_takes_the_first_prototype_force_closed_on_the_estimate():
    # shapes 0..3; candidates 0 and 1 (their own shapes are covered); shape 2 is nearest 0, then 1
    order = np.array([[0, 1], [1, 0], [0, 1], [1, 0]])
    pairs = {(0, 2): _pair(False, False), (1, 2): _pair(True, True),  # 0 fails on the estimate: 1 is chosen
             (1, 3): _pair(True, False), (0, 3): _pair(True, True)}  # 1 is chosen and does not hold
    cov = build_mod._covered(pairs, order, [0, 1], [0, 1, 2, 3], "physics_success", 2, {0, 1})
    assert cov.tolist() == [True, True, True, False]
    one = build_mod._covered(pairs, order, [0, 1], [0, 1, 2, 3], "physics_success", 1, {0, 1})
    assert one.tolist() == [True, True, False, False]
    est = build_mod._covered(pairs, order, [0, 1], [0, 1, 2, 3], "estimate_success", 2, {0, 1})
    assert est.tolist() == [True, True, True, True]
    missing = build_mod._covered({}, order, [0], [2], "physics_success", 2, set())  # never carried: a failure
    assert missing.tolist() == [False]


def test_greedy_curve_starts_with_the_best_single_prototype():
    order = np.array([[0, 1, 2]] * 5)
    pairs = {(p, s): _pair(True, p == 2 or s == 4) for p in range(3) for s in range(5)}
    c = build_mod.coverage_curve(pairs, order, order, [0, 1, 2], list(range(5)), 1, {2}, random_draws=4)
    assert c["greedy_order"][0] == 2 and c["greedy"][0] == 1.0
    assert len(c["random"]) == len(c["bounding_box"]) == len(c["k"]) == 3
