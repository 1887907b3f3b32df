"""The verify touches' line in a result's summary: "confirmed" only where a touch agreed with the prediction."""

from graspmoduli.pipeline.results import _verify_line, quality_text


def _round(errors, quality_after, side=0):
    return {"error_mm": errors, "quality_after": quality_after, "side_closings": side}


def _record(rounds, agreed, budget=3):
    return {"touches": len(rounds), "budget": budget, "agreed": agreed, "fingers": ["F1", "F2", "F3"],
            "tolerance_mm": 2.0, "rounds": rounds}


def test_no_verify_touches_give_no_line():
    assert _verify_line(None) == ""


def test_an_agreeing_touch_confirms_the_grasp():
    line = _verify_line(_record([_round([9.0, None, 3.0], 0.05, side=4), _round([1.0, 0.5, 1.9], None)], True))
    assert "confirmed by touch 2 of 3" in line and "4 closings beside it" in line and "within 2 mm" in line
    assert "not confirmed" not in line


def test_touches_that_disagree_never_read_as_confirmed():
    line = _verify_line(_record([_round([9.0, None, 3.0], 0.05, side=4)] * 3, False))
    assert line.strip().startswith("checked by 3 touches on the object, and 12 closings beside it")
    assert "carried onto what they felt; not confirmed by touch" in line
    assert "F1 9.0 mm, F2 no pad contact, F3 3.0 mm" in line
    assert "verified" not in line and "confirmed by touch 3" not in line


def test_a_last_touch_that_felt_nothing_says_so():
    line = _verify_line(_record([_round([None, None, None], None)], False, budget=1))
    assert "checked by 1 touch on the object," in line and "felt nothing to update the estimate with" in line


def test_a_tiny_positive_quality_is_not_printed_as_zero():
    assert quality_text(0.0) == "0.000" and quality_text(0.0123) == "0.012" and quality_text(5e-4) == "0.001"
    assert quality_text(3.17e-5) == "3.2e-05" and float(quality_text(3.17e-5)) > 0


def test_the_summary_prints_a_tiny_positive_quality(monkeypatch):
    from graspmoduli.pipeline.results import GraspVerdicts

    fields = {f: None for f in GraspVerdicts.__dataclass_fields__}
    fields.update(estimate_success=True, quality=3.17e-5, residual_m=1e-4, penetration_m=0.0)
    v = GraspVerdicts(**fields)
    assert "Q 3.2e-05" in v.lines("bottle:") and "Q 0.000" not in v.lines("bottle:")
