import pytest
import trimesh

from graspmoduli.objects import ObjectModel, make_object
from graspmoduli.planning.jobs import GraspabilityWarning, check_graspable


def test_graspability_warning_for_objects_in_wrong_units():
    big = trimesh.creation.box(extents=(70.0, 50.0, 160.0))  # a box in millimetres read as metres
    with pytest.warns(GraspabilityWarning, match="units"):
        check_graspable(ObjectModel("mm_box", big))
    check_graspable(make_object("box"))  # a built-in object is in range: no warning
