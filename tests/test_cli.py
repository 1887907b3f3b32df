import json
import subprocess
import sys

import pytest
import trimesh

from graspmoduli.cli import main


def _figure(path, min_side=300):
    """A written figure: a PNG image of at least ``min_side`` pixels a side that is not blank."""
    import matplotlib.image

    img = matplotlib.image.imread(path)
    assert min(img.shape[:2]) >= min_side and float(img[..., :3].std()) > 0.01, (path, img.shape)
    return img


def _run(args, capsys):
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_help_version_and_a_bad_argument_answer_without_importing_the_pipeline():
    code = ("import sys\nfrom graspmoduli.cli import main\n"
            "codes = [main(['--help']), main(['grasp', '--help']), main(['--version']), main(['grasp', '--seed', 'x'])]\n"
            "print(codes, [m for m in ('torch', 'graspmoduli.pipeline', 'mujoco') if m in sys.modules])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[0, 0, 0, 2] []"
    assert "--seed: invalid int value" in r.stderr


def test_objects_lists_the_builtins(capsys):
    code, out, _ = _run(["objects"], capsys)
    assert code == 0
    for name in ("box", "spray_bottle", "bottle", "cylinder", "sphere", "mug"):
        assert name in out
    code, out, _ = _run(["objects", "--json"], capsys)
    assert {d["name"] for d in json.loads(out)} >= {"box", "mug"}


def test_reconstruct_writes_metrics_mesh_and_figure(tmp_path, capsys):
    out = tmp_path / "rec"
    code, stdout, _ = _run(["reconstruct", "--object", "spray_bottle", "--kernel", "thin_plate", "--touches", "3",
                            "--resolution", "33", "--out", str(out)], capsys)
    assert code == 0 and "Chamfer" in stdout
    m = json.loads((out / "metrics.json").read_text())
    for key in ("chamfer", "fscore", "n_visual", "n_haptic", "kernel"):
        assert key in m
    assert m["n_haptic"] == 3 and m["kernel"] == "thin_plate" and 0 < m["chamfer"] < 0.05
    mesh = trimesh.load(out / "surface.ply")
    assert len(mesh.faces) > 100
    assert len(trimesh.load(out / "surface.glb", force="mesh").faces) == len(mesh.faces)
    _figure(out / "reconstruction.png")


def test_reconstruct_from_a_mesh_file(tmp_path, capsys):
    path = tmp_path / "thing.stl"
    trimesh.creation.capsule(height=100.0, radius=30.0).export(path)  # millimetres
    code, _, err = _run(["reconstruct", "--mesh", str(path), "--scale", "0.001", "--touches", "2",
                         "--resolution", "25", "--out", str(tmp_path / "o")], capsys)
    assert code == 0, err
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["object"] == "thing"


def test_deform_writes_each_t_and_the_figure(tmp_path, capsys):
    out = tmp_path / "d"
    code, _, _ = _run(["deform", "--source", "box", "--target", "spray_bottle", "--t", "0,0.5,1",
                       "--resolution", "25", "--touches", "2", "--out", str(out)], capsys)
    assert code == 0
    for k in ("matern32", "thin_plate"):
        for t in ("0.00", "0.50", "1.00"):
            assert (out / f"{k}_t{t}.ply").exists()
    m = json.loads((out / "metrics.json").read_text())
    assert m["t"] == [0.0, 0.5, 1.0] and set(m["levels"]) == {"matern32", "thin_plate"}
    _figure(out / "deformation.png")


def test_shape_models_on_the_command_line(tmp_path, capsys):
    from graspmoduli.cli import SHAPE_MODEL_CHOICES
    from graspmoduli.surfaces import SHAPE_MODELS

    assert SHAPE_MODEL_CHOICES == SHAPE_MODELS  # the parser's copy (it imports nothing heavy) is the package's list
    code, stdout, err = _run(["reconstruct", "--object", "bottle", "--shape-model", "cyl", "--resolution", "33",
                              "--out", str(tmp_path / "rec")], capsys)
    assert code == 0 and "(cylindrical): Chamfer" in stdout, err
    m = json.loads((tmp_path / "rec" / "metrics.json").read_text())
    assert m["shape_model"] == "cyl" and m["kernel"] is None and m["shape"]["orders"] == 4
    code, _, err = _run(["deform", "--source", "box", "--target", "bottle", "--shape-model", "gp", "sph", "rev",
                         "--kernel", "thin_plate", "--t", "0,1", "--resolution", "25", "--out", str(tmp_path / "d")],
                        capsys)
    assert code == 0, err
    m = json.loads((tmp_path / "d" / "metrics.json").read_text())
    assert m["kernels"] == ["thin_plate", "sph", "rev"] and m["shape_models"] == ["gp", "sph", "rev"]
    assert (tmp_path / "d" / "sph_t1.00.ply").exists()
    code, _, err = _run(["plan", "--object", "bottle", "--shape-model", "sph", "--verify-touches", "1",
                         "--out", str(tmp_path / "p")], capsys)
    assert code == 2 and err.count("\n") == 1 and "need the GP's posterior" in err
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize(
    "args,needle",
    [
        (["reconstruct", "--object", "teapot", "--out", "{tmp}/out"], "neither a built-in object"),
        (["reconstruct", "--mesh", "{tmp}/missing.obj", "--out", "{tmp}/out"], "not found"),
        (["reconstruct", "--mesh", "{tmp}/nan.obj", "--out", "{tmp}/out"], "NaN"),
        (["reconstruct", "--object", "box", "--touches", "-1", "--out", "{tmp}/out"], "touches"),
        (["deform", "--source", "box", "--target", "mug", "--t", "0,2", "--out", "{tmp}/out"], "[0, 1]"),
        (["deform", "--source", "box", "--target", "mug", "--t", "a,b", "--out", "{tmp}/out"], "comma-separated"),
        (["reconstruct", "--object", "box", "--mesh", "x", "--scale", "-2", "--out", "{tmp}/out"], "not allowed"),
        (["reconstruct", "--mesh", "x.obj", "--scale", "-2", "--out", "{tmp}/out"], "--scale: must be > 0"),
    ],
)
def test_bad_input_one_line_nonzero(tmp_path, capsys, args, needle):
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    try:
        code = main(args)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert len(err.splitlines()) == 1 and err.startswith("graspmoduli: error:")
    assert needle in err
    assert "Traceback" not in err


def test_console_script_entry_point(tmp_path):
    r = subprocess.run([sys.executable, "-m", "graspmoduli.cli", "reconstruct", "--object", "nope", "--out",
                        str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_hand_writes_figure_glb_and_tips(tmp_path, capsys):
    out = tmp_path / "h"
    code, stdout, _ = _run(["hand", "--hand", "sdh", "--q", "0,0,0,0,0,0,0", "--out", str(out)], capsys)
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert all(abs(t[2] - 0.246) < 1e-9 for t in m["fingertips_m"].values())
    assert m["n_texels"] == 486
    _figure(out / "hand.png")
    assert len(trimesh.load(out / "hand.glb").geometry) > 10


def test_reconstruct_with_sdh_touches(tmp_path, capsys):
    out = tmp_path / "r"
    code, _, err = _run(["reconstruct", "--object", "sphere", "--hand", "sdh", "--touches", "2", "--resolution", "25",
                         "--out", str(out)], capsys)
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["hand"] == "sdh" and m["n_haptic"] >= 2


@pytest.mark.parametrize("args,needle", [
    (["hand", "--q", "1,2", "--out", "{tmp}/out"], "7 values"),
    (["hand", "--hand", "allegro", "--out", "{tmp}/out"], "unknown hand"),
    (["hand", "--q", "0,3,0,0,0,0,0", "--out", "{tmp}/out"], "limits"),
])
def test_hand_bad_input(tmp_path, capsys, args, needle):
    code = main([a.replace("{tmp}", str(tmp_path)) for a in args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and needle in err


@pytest.fixture(scope="module")
def planned_sphere(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    code = main(["plan", "--object", "sphere", "--hand", "sdh", "--chains", "8", "--iters", "40", "--out", str(out)])
    return code, out


@pytest.mark.slow
def test_plan_writes_grasp_and_metrics(planned_sphere):
    code, out = planned_sphere
    m = json.loads((out / "metrics.json").read_text())
    assert code == (0 if m["success"] else 1)  # the exit status is the primary verdict's
    assert m["success_on"] == "physics on the true mesh" and m["success"] == m["physics"]["success"]
    g = json.loads((out / m["files"]["grasp"]).read_text())
    assert m["files"]["grasp"] == ("grasp.json" if m["success"] else "failed_grasp.json")
    assert g["hand"] == "sdh" and len(g["q"]) == 7 and len(g["T_world_palm"]) == 4
    assert len(g["contacts"]) == len(g["fingers"]) == (2 if g["grasp_type"] == "pinch" else 3)
    assert g["format_version"] == 1 and g["object"] == "sphere" and g["made_by"] == "plan"
    assert g["command"].startswith("graspmoduli plan --object sphere") and g["success"] == m["success"]
    for key in ("quality", "residual_m", "penetration_m", "success", "estimate", "true_mesh", "physics", "placement"):
        assert key in m
    est = m["estimate"]
    assert est["success"] and 0 < est["quality"] < 0.5 and est["quality"] == pytest.approx(g["quality"])
    assert est["residual_m"] < 0.002 and est["penetration_m"] < 0.002
    assert m["true_mesh"]["residual_m"] < 0.03  # a sphere is seen well: the contacts are near the real one too
    man = json.loads((out / "manifest.json").read_text())
    assert set(man["files"]) == {"grasp.glb", "metrics.json", m["files"]["grasp"]}
    assert len(trimesh.load(out / "grasp.glb").geometry) > 10  # the surface and the hand's parts


@pytest.mark.slow
def test_transfer_from_a_grasp_file(planned_sphere, tmp_path, capsys):
    _, plan_out = planned_sphere
    out = tmp_path / "t"
    grasp = json.loads((plan_out / "metrics.json").read_text())["files"]["grasp"]
    code = main(["transfer", "--source", "sphere", "--target", "cylinder", "--hand", "sdh", "--steps", "2",
                 "--grasp", str(plan_out / grasp), "--out", str(out)])
    m = json.loads((out / "metrics.json").read_text())
    assert code == (0 if m["success"] else 1)
    trace = json.loads((out / "trace.json").read_text())["steps"]
    assert [s["t"] for s in trace] == [0.0, 0.5, 1.0]
    for s in trace:
        for key in ("quality", "signed_quality", "max_contact_residual_m", "max_penetration_m", "q", "T_world_palm",
                    "time_s"):
            assert key in s
    assert set(m) >= {"final_quality", "success", "total_time_s", "true_mesh", "physics", "estimate"}
    assert m["track"] is True and m["iters"] == 20 and m["final_iters"] == 60  # the defaults, recorded
    assert m["warm_start"] is True
    assert m["estimate"]["success"] == (m["final_quality"] > 0 and m["final_residual_m"] < 0.002
                                        and m["final_penetration_m"] < 0.002)
    assert m["success"] == m["physics"]["success"] and (out / m["files"]["grasp"]).exists()
    _figure(out / "transfer.png")
    assert len(trimesh.load(out / "final.glb").geometry) > 10


def test_transfer_bad_grasp_files(tmp_path, capsys):
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"hand": "allegro", "q": [0] * 16, "palm_pose_9d": [0, 0, 0, 1, 0, 0, 0, 1, 0]}))
    nan = tmp_path / "nan.json"
    nan.write_text(json.dumps({"hand": "sdh", "q": [float("nan")] * 7, "palm_pose_9d": [0] * 9}).replace("NaN", "NaN"))
    for path, needle in ((other, "allegro"), (nan, "NaN"), (tmp_path / "missing.json", "cannot read")):
        code = main(["transfer", "--source", "box", "--target", "bottle", "--grasp", str(path), "--out",
                     str(tmp_path / "out")])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and needle in err[-1] and err[-1].startswith("graspmoduli: error:")


def test_transfer_rejects_bad_iteration_settings(tmp_path, capsys):
    for extra, needle in ((["--iters", "0"], "iters"), (["--final-iters", "-1"], "final-iters"),
                          (["--candidates", "0"], "candidates")):
        code = main(["transfer", "--source", "box", "--target", "bottle", *extra, "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and needle in err[-1] and err[-1].startswith("graspmoduli: error:")
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_transfer_rejects_a_source_grasp_without_force_closure(tmp_path, capsys):
    far = tmp_path / "far.json"  # the hand 1 m away: no contact, Q = 0
    far.write_text(json.dumps({"hand": "sdh", "q": [1.0, 0, 0, 0, 0, 0, 0],
                               "palm_pose_9d": [1.0, 1.0, 1.0, 1, 0, 0, 0, 1, 0]}))
    code = main(["transfer", "--source", "box", "--target", "bottle", "--grasp", str(far), "--steps", "1",
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "not force closed" in err[-1]


def _grasp_file(path, T, q, hand="sdh"):
    import numpy as np
    import torch

    from graspmoduli.hands.hand import matrix_to_palm_pose

    pose = matrix_to_palm_pose(torch.from_numpy(np.asarray(T))[None])[0]
    path.write_text(json.dumps({"hand": hand, "palm_pose_9d": pose.tolist(), "q": list(map(float, q))}))
    return path


@pytest.mark.slow
def test_validate_writes_metrics_frames_and_plot(small_box, three_finger_grasp, one_side_grasp, tmp_path, capsys):
    mesh = tmp_path / "small_box.stl"
    small_box.mesh.export(mesh)
    good = _grasp_file(tmp_path / "good.json", *three_finger_grasp[:2])
    out = tmp_path / "val"
    code, stdout, _ = _run(["validate", "--grasp", str(good), "--mesh", str(mesh), "--out", str(out)], capsys)
    assert code == 0 and "PASS" in stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["success"] and m["n_success"] == 1 and m["protocol"]["force_N"] == pytest.approx(0.981)
    assert [d["direction"] for d in m["directions"]] == ["+x", "-x", "+y", "-y", "+z", "-z"]
    assert all(d["passed"] for d in m["directions"]) and m["shake"]["passed"]
    _figure(out / "displacement.png")
    assert m["files"]["frames"] is None or (out / "frames.png").exists()
    # batch mode: two grasps, two processes, one result each in input order
    bad = _grasp_file(tmp_path / "bad.json", *one_side_grasp[:2])
    out2 = tmp_path / "val2"
    code, stdout, _ = _run(["validate", "--grasp", str(good), str(bad), "--mesh", str(mesh), "--no-shake",
                            "--out", str(out2)], capsys)
    assert code == 1  # one of the two fails: the verdict "every grasp passes" does not hold
    m2 = json.loads((out2 / "metrics.json").read_text())
    assert [g["success"] for g in m2["grasps"]] == [True, False] and m2["n_success"] == 1
    assert all(g["shake"] is None for g in m2["grasps"])


@pytest.mark.parametrize("case, needle", [
    ("missing_mesh", "not found"),
    ("other_hand", "for hand 'allegro'"),
    ("nan", "NaN"),
    ("unknown_object", "neither a built-in object"),
])
def test_validate_bad_input_one_line_nonzero(case, needle, three_finger_grasp, tmp_path, capsys):
    T, q = three_finger_grasp[:2]
    grasp = _grasp_file(tmp_path / "g.json", T, q, hand="allegro" if case == "other_hand" else "sdh")
    if case == "nan":
        rec = json.loads(grasp.read_text())
        rec["q"][2] = float("nan")
        grasp.write_text(json.dumps(rec))
    target = {"missing_mesh": ["--mesh", str(tmp_path / "nope.stl")],
              "unknown_object": ["--object", "teapot"]}.get(case, ["--object", "box"])
    code, out, err = _run(["validate", "--grasp", str(grasp), *target, "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.slow
def test_explore_writes_curves_metrics_and_plot(tmp_path, capsys):
    out = tmp_path / "ex"
    code, stdout, _ = _run(["explore", "--strategy", "random", "max_variance", "--objects", "heldout", "--touches", "2",
                            "--episodes", "2", "--out", str(out)], capsys)
    assert code == 0 and "max_variance" in stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["strategies"] == ["random", "max_variance"] and len(m["objects"]) == 2
    for name in ("random", "max_variance"):
        curves = m["chamfer_mm"][name]
        assert len(curves) == 2 and all(len(c) == 3 for c in curves)
        s = m["per_strategy"][name]
        assert len(s["mean_mm"]) == 3 and s["ci95_low_mm"][2] <= s["mean_mm"][2] <= s["ci95_high_mm"][2]
    # same objects and seeds: identical Chamfer before the first touch
    assert [c[0] for c in m["chamfer_mm"]["random"]] == [c[0] for c in m["chamfer_mm"]["max_variance"]]
    _figure(out / "exploration.png")


def test_explore_on_mesh_files(tmp_path, capsys):
    mesh = tmp_path / "cyl.stl"
    trimesh.creation.cylinder(radius=0.03, height=0.1).apply_translation([0, 0, 0.05]).export(mesh)
    code, stdout, _ = _run(["explore", "--strategy", "max_variance", "--objects", str(mesh), "--touches", "1",
                            "--episodes", "1", "--out", str(tmp_path / "o")], capsys)
    assert code == 0 and "cyl" in json.loads((tmp_path / "o" / "metrics.json").read_text())["objects"]


@pytest.mark.parametrize("args, needle", [
    (["--strategy", "greedy"], "strategy must be"),
    (["--strategy", "nope.zip"], "not found"),
    (["--objects", "missing.stl"], "not found"),
    (["--objects", "nosuchset"], "no shipped object set"),
    (["--episodes", "0"], "must be >= 1"),
])
def test_explore_bad_input_one_line_nonzero(args, needle, tmp_path, capsys):
    code, _, err = _run(["explore", *args, "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err


def test_explore_object_set_naming_a_missing_mesh(tmp_path, capsys):
    bad = tmp_path / "set.toml"
    bad.write_text('[[objects]]\nmesh = "gone.stl"\n')
    code, _, err = _run(["explore", "--objects", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "not found" in err
    empty = tmp_path / "empty.toml"
    empty.write_text('name = "empty"\n')
    code, _, err = _run(["explore", "--objects", str(empty), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "lists no" in err


def test_reconstruct_with_max_variance_touches(tmp_path, capsys):
    out = tmp_path / "rec"
    code, _, _ = _run(["reconstruct", "--object", "box", "--strategy", "max_variance", "--touches", "3",
                       "--resolution", "33", "--out", str(out)], capsys)
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["strategy"] == "max_variance" and m["n_haptic"] == 3 and 0 < m["chamfer"] < 0.05
    code, _, err = _run(["reconstruct", "--object", "box", "--strategy", "best", "--out", str(out)], capsys)
    assert code == 2 and "strategy must be" in err
