"""Bad input is one ``graspmoduli: error:`` line and exit status 2, never a traceback — property-based over
the argument parser and the grasp-file loader."""

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from graspmoduli.cli import EXIT_BAD_INPUT, main
from graspmoduli.errors import GraspModuliError
from graspmoduli.hands import HandGrasp

#: (command prefix, option, kind): every numeric option of every command, and what it accepts
NUMERIC = [
    (["reconstruct", "--object", "box"], "--touches", "nonneg_int"),
    (["reconstruct", "--object", "box"], "--n-visual", "pos_int"),
    (["reconstruct", "--object", "box"], "--resolution", "int_ge8"),
    (["reconstruct", "--object", "box"], "--seed", "int"),
    (["reconstruct", "--mesh", "x.obj"], "--scale", "pos_float"),
    (["plan", "--object", "box"], "--chains", "pos_int"),
    (["plan", "--object", "box"], "--iters", "nonneg_int"),
    (["transfer", "--source", "box", "--target", "bottle"], "--steps", "pos_int"),
    (["transfer", "--source", "box", "--target", "bottle"], "--iters", "pos_int"),
    (["transfer", "--source", "box", "--target", "bottle"], "--final-iters", "pos_int"),
    (["transfer", "--source", "box", "--target", "bottle"], "--candidates", "pos_int"),
    (["deform", "--source", "box", "--target", "bottle"], "--n-visual", "pos_int"),
    (["validate", "--object", "box", "--grasp", "g.json"], "--mass", "pos_float"),
    (["validate", "--object", "box", "--grasp", "g.json"], "--friction", "pos_float"),
    (["validate", "--object", "box", "--grasp", "g.json"], "--torsional-friction", "nonneg_float"),
    (["validate", "--object", "box", "--grasp", "g.json"], "--squeeze", "nonneg_float"),
    (["validate", "--object", "box", "--grasp", "g.json"], "--jobs", "pos_int"),
    (["explore"], "--touches", "nonneg_int"),
    (["explore"], "--episodes", "pos_int"),
    (["explore"], "--n-directions", "pos_int"),
    (["grasp", "--object", "box"], "--tries", "pos_int"),
    (["grasp", "--object", "box"], "--touches", "nonneg_int"),
    (["library", "build", "--set", "library"], "--shapes", "pos_int"),
    (["library", "build", "--set", "library"], "--candidates", "pos_int"),
    (["library", "build", "--set", "library"], "--workers", "pos_int"),
    (["library", "build", "--set", "library"], "--seed", "nonneg_int"),
    (["plan", "--object", "box"], "--verify-touches", "nonneg_int"),
    (["plan", "--object", "box"], "--spread-weight", "nonneg_float"),
    (["plan", "--object", "box"], "--kappa", "nonneg_float"),
    (["plan", "--object", "box"], "--risk-samples", "nonneg_int"),
    (["transfer", "--source", "box", "--target", "bottle"], "--verify-touches", "nonneg_int"),
    (["transfer", "--source", "box", "--target", "bottle"], "--spread-weight", "nonneg_float"),
    (["transfer", "--source", "box", "--target", "bottle"], "--kappa", "nonneg_float"),
    (["transfer", "--source", "box", "--target", "bottle"], "--risk-samples", "nonneg_int"),
    (["grasp", "--object", "box"], "--verify-touches", "nonneg_int"),
    (["grasp", "--object", "box"], "--spread-weight", "nonneg_float"),
    (["grasp", "--object", "box"], "--kappa", "nonneg_float"),
    (["grasp", "--object", "box"], "--risk-samples", "nonneg_int"),
    (["plan", "--object", "box"], "--side-closings", "int_0_4"),
    (["transfer", "--source", "box", "--target", "bottle"], "--side-closings", "int_0_4"),
    (["grasp", "--object", "box"], "--side-closings", "int_0_4"),
]

_garbage = st.sampled_from(["", "nan", "inf", "-inf", "NaN", "1e400", "abc", "1,2", "0x10", "--", " ", "∞", "1.5.2"])
_text = st.text(alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12)


def _invalid(kind: str):
    """Values the option must refuse."""
    not_number = _garbage | _text.filter(lambda s: not _parses(s))
    fraction = st.floats(allow_nan=False, allow_infinity=False).filter(lambda f: f != int(f)).map(repr)
    if kind == "int_0_4":
        return not_number | st.integers(max_value=-1).map(str) | st.integers(min_value=5).map(str) | fraction
    if kind == "int":
        return not_number | st.floats(allow_nan=False, allow_infinity=False).filter(lambda f: f != int(f)).map(repr)
    if kind.endswith("int"):
        lo = {"pos_int": 1, "nonneg_int": 0, "int_ge8": 8}[kind]
        return (not_number | st.integers(max_value=lo - 1).map(str)
                | st.floats(allow_nan=False, allow_infinity=False).filter(lambda f: f != int(f)).map(repr))
    strict = kind == "pos_float"
    return not_number | st.floats(max_value=0.0 if strict else -1e-12, allow_nan=False, allow_infinity=False).map(
        lambda f: repr(-abs(f)) if f == 0.0 and not strict else repr(f))


def _parses(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("graspmoduli: error:"), err
    return err[0]


@pytest.mark.parametrize("prefix, option, kind", NUMERIC, ids=[f"{p[0]}{o}" for p, o, _ in NUMERIC])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_every_numeric_option_refuses_bad_values_in_one_line(prefix, option, kind, data, tmp_path, capsys):
    value = data.draw(_invalid(kind), label="value")
    code = main([*prefix, f"{option}={value}", "--out", str(tmp_path / "out")])
    assert code == EXIT_BAD_INPUT
    assert option in _one_error_line(capsys)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv, needle", [
    (["plan", "--object", "box", "--chains", "0"], "--chains"),
    (["explore", "--n-directions", "0"], "--n-directions"),
    (["plan", "--object", "teapot"], "neither a built-in"),
    (["plan", "--mesh", "missing.obj"], "not found"),
    (["transfer", "--source", "box", "--target", "box", "--method", "newton"], "--method"),
    (["plan", "--object", "box", "--pose", "upside-down"], "--pose"),
])
def test_the_reported_cases_are_one_line(argv, needle, tmp_path, capsys):
    assert main([*argv, "--out", str(tmp_path / "out")]) == EXIT_BAD_INPUT
    assert needle in _one_error_line(capsys)


_json = st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | _text,
                     lambda c: st.lists(c, max_size=4) | st.dictionaries(_text, c, max_size=4), max_leaves=12)
_KEYS = ["hand", "q", "T_world_palm", "contacts", "normals", "quality", "actuated_joints", "format_version",
         "palm_pose_9d"]


@settings(max_examples=200, deadline=None)
@given(rec=_json | st.dictionaries(st.sampled_from(_KEYS), _json, max_size=6)
       | st.fixed_dictionaries({"hand": st.just("sdh"), "q": _json, "T_world_palm": _json}))
def test_the_grasp_loader_accepts_or_refuses_with_its_own_error(rec):
    try:
        HandGrasp.from_json(rec)
    except GraspModuliError as exc:
        assert str(exc) and "\n" not in str(exc).strip()


@pytest.mark.parametrize("content", ["[1, 2, 3]", '{"hand": "sdh", "q": ["a", "b"]}', "not json", "",
                                     '{"hand": "sdh", "q": [0, 0, 0, 0, 0, 0, 0], "T_world_palm": "eye"}',
                                     '{"hand": 7}', json.dumps({"hand": "sdh", "q": [3.0] * 7,
                                                                "T_world_palm": [[1, 0, 0, 0], [0, 1, 0, 0],
                                                                                 [0, 0, 1, 0.2], [0, 0, 0, 1]]})])
def test_malformed_grasp_files_are_one_line(content, tmp_path, capsys):
    g = tmp_path / "g.json"
    g.write_text(content)
    for argv in (["validate", "--grasp", str(g), "--object", "box"],
                 ["transfer", "--source", "box", "--target", "bottle", "--grasp", str(g)]):
        assert main([*argv, "--out", str(tmp_path / "out")]) == EXIT_BAD_INPUT
        _one_error_line(capsys)
