"""A patient case: its structures (:class:`~liverplan.cases.case.Case`), file formats,
folder layouts and manifests, and synthetic phantoms with exact ground truth.

Imports :mod:`liverplan.kernels` only.
"""
