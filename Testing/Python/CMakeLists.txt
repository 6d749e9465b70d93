# The module's self-test, run inside Slicer: LiverResectionPlanningSelfTest.py imports the
# ScriptedLoadableModuleTest subclass from the built module, found through
# --additional-module-paths.
slicer_add_python_unittest(
  SCRIPT ${MODULE_NAME}SelfTest.py
  SLICER_ARGS --additional-module-paths ${CMAKE_BINARY_DIR}/${Slicer_QTSCRIPTEDMODULES_LIB_DIR}
  )
