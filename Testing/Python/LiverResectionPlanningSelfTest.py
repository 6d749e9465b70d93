"""ctest entry of the module's self-test inside Slicer (see CMakeLists.txt beside this file).

slicer.testing.runUnitTest imports this file and runs the unittest cases it holds: the
module's LiverResectionPlanningTest (phantom plan, volumes, margins, a control-net edit).
"""

from LiverResectionPlanning import LiverResectionPlanningTest

__all__ = ["LiverResectionPlanningTest"]
