"""The exception family of liverplan.

Every error a user can cause is a :class:`LiverPlanError` whose message says what is
wrong and what to change. Two families matter to callers (the command line maps them to
exit codes): :class:`InputError` for unusable inputs and :class:`InvalidPlanError` for a
plan whose result would be wrong (a leak, a cut through a tumour).
"""

from __future__ import annotations

__all__ = [
    "LiverPlanError",
    "InputError",
    "InvalidPlanError",
    "ResectionLeakError",
    "TumourCutError",
]


class LiverPlanError(Exception):
    """Base class of every error raised by liverplan."""


class InputError(LiverPlanError, ValueError):
    """An input (file, array, parameter) cannot be used as given."""


class InvalidPlanError(LiverPlanError):
    """The plan was computed but its result would be wrong; no number is returned."""


class ResectionLeakError(InvalidPlanError):
    """The region growth passed the resection surface: it does not separate the liver."""


class TumourCutError(InvalidPlanError):
    """The resection surface passes through a tumour."""
