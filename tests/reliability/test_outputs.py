"""Outputs that cannot be mixed up: a run replaces its folder whole, or leaves it as it was."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from graspmoduli.cli import main
from graspmoduli.errors import InvalidArgumentError
from graspmoduli.pipeline.outputs import MANIFEST, check_out, run_folder


def _write(out, **files):
    with run_folder(out, kind="test", seeds={"seed": 3}) as tmp:
        for name, text in files.items():
            (tmp / name).write_text(text)


def test_a_run_replaces_an_earlier_run_whole(tmp_path):
    out = tmp_path / "out"
    _write(out, **{"trace.json": "{}", "transfer.png": "png", "final.glb": "glb", "metrics.json": '{"a": 1}'})
    _write(out, **{"grasp.json": "{}", "metrics.json": '{"b": 2}'})
    assert sorted(p.name for p in out.iterdir()) == ["grasp.json", MANIFEST, "metrics.json"]
    assert json.loads((out / "metrics.json").read_text()) == {"b": 2}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no partial or old folders left


def test_the_manifest_lists_hashes_command_versions_and_seeds(tmp_path):
    out = tmp_path / "out"
    _write(out, **{"metrics.json": "{}", "grasp.json": '{"q": []}'})
    man = json.loads((out / MANIFEST).read_text())
    assert man["format"] == "graspmoduli.run" and man["seeds"] == {"seed": 3} and man["result"] == "test"
    assert set(man["files"]) == {"metrics.json", "grasp.json"}
    for name, rec in man["files"].items():
        assert rec["sha256"] == hashlib.sha256((out / name).read_bytes()).hexdigest()
    assert {"graspmoduli", "python"} <= set(man["versions"]) and man["command"]


def test_a_failed_write_leaves_the_earlier_run_as_it_was(tmp_path):
    out = tmp_path / "out"
    _write(out, **{"metrics.json": '{"success": true, "object": "box"}', "grasp.json": "old"})
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    for exc in (RuntimeError("disk full"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with run_folder(out, kind="test") as tmp:
                (tmp / "grasp.json").write_text("new")  # half the new run is written ...
                raise exc  # ... when the write fails or the user presses Ctrl-C
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_ctrl_c_during_the_write_phase_keeps_the_old_run(tmp_path):
    """A real SIGINT while the files are being written: no new grasp.json beside the old metrics.json."""
    out = tmp_path / "out"
    _write(out, **{"metrics.json": '{"success": true, "object": "box"}', "grasp.json": "old"})
    # the child handles Ctrl-C as Python does by default whatever disposition it inherits from the test runner
    code = textwrap.dedent(f"""
        import signal
        signal.signal(signal.SIGINT, signal.default_int_handler)
        import time
        from pathlib import Path
        from graspmoduli.pipeline.outputs import run_folder
        with run_folder({str(out)!r}, kind="test") as tmp:
            (tmp / "grasp.json").write_text("new")
            Path({str(tmp_path / 'ready')!r}).write_text("")
            time.sleep(120)
            (tmp / "metrics.json").write_text("new")
    """)
    with open(tmp_path / "stderr.txt", "w") as err:
        p = subprocess.Popen([sys.executable, "-c", code], stderr=err)
        for _ in range(1200):
            if (tmp_path / "ready").exists():
                break
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        p.wait(timeout=60)  # well before the 120 s sleep ends: the signal, not the end of the sleep, stopped it
    assert p.returncode != 0
    assert (out / "grasp.json").read_text() == "old" and "box" in (out / "metrics.json").read_text()
    assert not [q for q in tmp_path.iterdir() if q.name.startswith(".")]
    assert "KeyboardInterrupt" in (tmp_path / "stderr.txt").read_text()


def test_a_folder_with_other_files_is_refused_and_loses_nothing(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    with pytest.raises(InvalidArgumentError, match="did not write"):
        check_out(out)
    with pytest.raises(InvalidArgumentError):
        _write(out, **{"metrics.json": "{}"})
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    # an earlier run with a file added by hand: refused too
    run = tmp_path / "run"
    _write(run, **{"metrics.json": "{}"})
    (run / "my_plot.png").write_text("x")
    with pytest.raises(InvalidArgumentError, match="my_plot.png"):
        _write(run, **{"metrics.json": "{}"})
    assert (run / "my_plot.png").exists()


def test_the_cli_refuses_a_foreign_folder_before_the_work(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("...")
    code = main(["reconstruct", "--object", "box", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "did not write" in err[0]
    assert [p.name for p in out.iterdir()] == ["thesis.tex"]


@pytest.mark.parametrize("where", ["file_parent", "file"])
def test_an_unwritable_out_is_one_line(tmp_path, capsys, where):
    (tmp_path / "f").write_text("")
    out = tmp_path / "f" / "out" if where == "file_parent" else tmp_path / "f"
    code = main(["hand", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("graspmoduli: error:")


def test_a_run_folder_keeps_the_usual_permissions(tmp_path):
    out = tmp_path / "out"
    _write(out, **{"metrics.json": "{}"})
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask
