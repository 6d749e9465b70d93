"""What a plan produces for people: reports, renders, resectograms, and atomic output
folders.

Imports every layer up to :mod:`liverplan.planning`.
"""
