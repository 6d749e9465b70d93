"""Plans: the resection plan and its pipeline, several resections, automatic proposals,
plan files, and anatomical (segment-based) plans.

Imports the kernels, cases and stages layers.
"""
