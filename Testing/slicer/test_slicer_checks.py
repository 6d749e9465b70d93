"""A case built from scene nodes goes through the checks of cases read from files
(:func:`liverplan.cases.case.checked_case`): repairs are warnings shown with the plan's
warnings, inputs that cannot be planned are refused with a message.

Oracles: the same checks run on the LPS case directly, the orientation of the repaired
tumour (its enclosed volume is positive again), and the refusal messages.
"""

from __future__ import annotations

import numpy as np
import pytest

from liverplan import InputError, phantom
from liverplan.cases.case import checked_case
from liverplan.kernels.geometry import enclosed_volume_mm3, points_of, polydata_from_arrays, triangles_of

from .conftest import slicer_or_skip

slicer = slicer_or_skip()
pytestmark = pytest.mark.slicer

from LiverResectionPlanningLib import inputs as input_nodes  # noqa: E402  (needs slicer)
from LiverResectionPlanningLib.panel import plan_summary  # noqa: E402
from LiverResectionPlanningLib.scene import ResectionPlanningSceneLogic  # noqa: E402

OPTIONS = {"mesh_resolution": (40, 40), "grid": (20, 20)}


def _partly_flipped(mesh, fraction: float = 0.3):
    """The mesh with a random ``fraction`` of its triangles facing inward."""
    triangles = triangles_of(mesh).copy()
    chosen = np.random.default_rng(17).random(len(triangles)) < fraction
    triangles[chosen] = triangles[chosen][:, [0, 2, 1]]
    return polydata_from_arrays(points_of(mesh), triangles)


@pytest.fixture(scope="module")
def ball():
    return phantom.ellipsoid_case(
        (50.0, 45.0, 40.0), (((22.0, 0.0, 0.0), 7.0),), resolution=64, vessels=False, spacing_mm=2.0
    )


def test_an_inward_tumour_from_the_scene_is_repaired_and_the_warning_shown(scene, ball):
    inward = _partly_flipped(ball.tumours[0])
    logic = ResectionPlanningSceneLogic(scene)
    liver = input_nodes._new_model(scene, "Liver", ball.liver, (0.8, 0.5, 0.4), opacity=0.3)
    tumour = input_nodes._new_model(scene, "Tumour", inward, (0.9, 0.9, 0.2))
    case = logic.case_from_nodes(liver, [tumour])
    assert enclosed_volume_mm3(case.tumours[0]) == pytest.approx(enclosed_volume_mm3(ball.tumours[0]), rel=1e-9)
    # The same warning as the case checked directly (the file path of the command line).
    direct = checked_case(type(ball)(name="Liver", liver=ball.liver, tumours=[inward], vessels={}))
    assert list(direct.warnings) and list(case.warnings) == list(direct.warnings)
    assert "faced inward" in case.warnings[0]
    line = logic.place_reference_points(case)
    nodes = logic.create_plan({"liver": liver, "tumours": [tumour]}, reference_line=line, **OPTIONS)
    summary = plan_summary(logic, nodes.plan_node)
    assert summary["status"].startswith("Evaluated.")
    assert case.warnings[0] in summary["status"]
    assert case.warnings[0] in logic.warnings_of(nodes)


def test_a_tumour_outside_the_liver_is_refused(scene, ball):
    logic = ResectionPlanningSceneLogic(scene)
    liver = input_nodes._new_model(scene, "Liver", ball.liver, (0.8, 0.5, 0.4), opacity=0.3)
    far = phantom.sphere_mesh((200.0, 0.0, 0.0), 6.0, resolution=24)
    tumour = input_nodes._new_model(scene, "Tumour", far, (0.9, 0.9, 0.2))
    with pytest.raises(InputError, match="tumour 1 lies entirely outside the liver"):
        logic.case_from_nodes(liver, [tumour])
