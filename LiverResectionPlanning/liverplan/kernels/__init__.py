"""Geometry kernels: meshes and frames, mesh checks, distances, B-splines, elliptic Fourier
analysis, grid generation, surface barriers on voxel grids.

Imports only :mod:`liverplan.errors`; knows nothing of patients or plans.
"""
