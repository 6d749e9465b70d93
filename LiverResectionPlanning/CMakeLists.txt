#-----------------------------------------------------------------------------
set(MODULE_NAME LiverResectionPlanning)

#-----------------------------------------------------------------------------
# Slicer ships only what is listed here: every .py under this folder must appear
# (Testing/core/test_packaging.py checks it).
set(MODULE_PYTHON_SCRIPTS
  ${MODULE_NAME}.py
  ${MODULE_NAME}Lib/__init__.py
  ${MODULE_NAME}Lib/adapters.py
  ${MODULE_NAME}Lib/display.py
  ${MODULE_NAME}Lib/inputs.py
  ${MODULE_NAME}Lib/observers.py
  ${MODULE_NAME}Lib/panel.py
  ${MODULE_NAME}Lib/preview.py
  ${MODULE_NAME}Lib/resection_table.py
  ${MODULE_NAME}Lib/resectogram_view.py
  ${MODULE_NAME}Lib/roles.py
  ${MODULE_NAME}Lib/sampledata.py
  ${MODULE_NAME}Lib/scene.py
  liverplan/__init__.py
  liverplan/cases/__init__.py
  liverplan/cases/case.py
  liverplan/cases/casefiles.py
  liverplan/cases/io.py
  liverplan/cases/layouts.py
  liverplan/cases/names.py
  liverplan/cases/phantom.py
  liverplan/cli.py
  liverplan/cohort/__init__.py
  liverplan/cohort/batch.py
  liverplan/cohort/stattests.py
  liverplan/cohort/study.py
  liverplan/commands.py
  liverplan/errors.py
  liverplan/kernels/__init__.py
  liverplan/kernels/barrier.py
  liverplan/kernels/bspline.py
  liverplan/kernels/distance.py
  liverplan/kernels/distance_grid.py
  liverplan/kernels/efa.py
  liverplan/kernels/geometry.py
  liverplan/kernels/grids.py
  liverplan/kernels/gridmesh.py
  liverplan/kernels/folds.py
  liverplan/kernels/sides.py
  liverplan/kernels/validation.py
  liverplan/outputs/__init__.py
  liverplan/outputs/folders.py
  liverplan/outputs/opengl.py
  liverplan/outputs/render.py
  liverplan/outputs/report.py
  liverplan/outputs/report_geometry.py
  liverplan/outputs/report_tables.py
  liverplan/outputs/resectogram.py
  liverplan/outputs/resectogram_drawing.py
  liverplan/planning/__init__.py
  liverplan/planning/pipeline.py
  liverplan/planning/plan.py
  liverplan/planning/planfile.py
  liverplan/planning/planner.py
  liverplan/planning/planreader.py
  liverplan/planning/proposal.py
  liverplan/planning/resections.py
  liverplan/planning/segments.py
  liverplan/stages/__init__.py
  liverplan/stages/contour.py
  liverplan/stages/extension.py
  liverplan/stages/filling.py
  liverplan/stages/labelmaps.py
  liverplan/stages/margins.py
  liverplan/stages/multivolumetry.py
  liverplan/stages/preview.py
  liverplan/stages/sphere_search.py
  liverplan/stages/surface.py
  liverplan/stages/volumetry.py
  )

set(MODULE_PYTHON_RESOURCES
  Resources/Icons/${MODULE_NAME}.png
  Resources/UI/${MODULE_NAME}.ui
  )

#-----------------------------------------------------------------------------
slicerMacroBuildScriptedModule(
  NAME ${MODULE_NAME}
  SCRIPTS ${MODULE_PYTHON_SCRIPTS}
  RESOURCES ${MODULE_PYTHON_RESOURCES}
  WITH_GENERIC_TESTS
  )

#-----------------------------------------------------------------------------
if(BUILD_TESTING)
  # The self-test (LiverResectionPlanningTest in the module file) is registered as a ctest
  # by Testing/Python/CMakeLists.txt; it is also available at runtime (Reload and Test).
  add_subdirectory(${PROJECT_SOURCE_DIR}/Testing ${CMAKE_CURRENT_BINARY_DIR}/Testing)
endif()
