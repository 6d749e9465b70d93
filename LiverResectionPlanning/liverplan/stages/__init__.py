"""The stages of METHOD.md, each a function of its inputs: resection contour, extension
skirt, contour filling, surface fitting, volumetry, safety margins, the drag preview and the
sphere search of automatic proposals.

Imports :mod:`liverplan.kernels` and :mod:`liverplan.cases`; never a plan.
"""
