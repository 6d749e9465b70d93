#-----------------------------------------------------------------------------
set(MODULE_NAME LiverResectionPlanning)

#-----------------------------------------------------------------------------
# Slicer ships only what is listed here: every .py under this folder must appear
# (Testing/core/test_packaging.py checks it).
set(MODULE_PYTHON_SCRIPTS
  ${MODULE_NAME}.py
  ${MODULE_NAME}Lib/__init__.py
  ${MODULE_NAME}Lib/adapters.py
  liverplan/__init__.py
  liverplan/bspline.py
  liverplan/case.py
  liverplan/contour.py
  liverplan/efa.py
  liverplan/errors.py
  liverplan/filling.py
  liverplan/geometry.py
  liverplan/io.py
  liverplan/phantom.py
  liverplan/render.py
  liverplan/report.py
  liverplan/segments.py
  liverplan/stattests.py
  liverplan/study.py
  liverplan/surface.py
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
  # Register the unittest subclass in the main script as a ctest.
  # Note that the test will also be available at runtime.
  slicer_add_python_unittest(SCRIPT ${MODULE_NAME}.py)
endif()
