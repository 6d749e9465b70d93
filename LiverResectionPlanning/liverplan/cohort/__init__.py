"""Cohorts: batch planning of many cases and the statistics comparing plans.

Imports every layer up to :mod:`liverplan.outputs`.
"""
