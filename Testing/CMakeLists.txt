# Tests run by ctest in a Slicer extension build. The pytest suites beside this file
# (core/, slicer/) run with the project's own Python environment (make test), not here.
add_subdirectory(Python)
