"""Errors that reach the user of the ``neupro-gym`` command.

>>> error = UserError("unknown task(s) sorting")
>>> str(error)
'unknown task(s) sorting'
"""

from __future__ import annotations


class UserError(Exception):
    """A mistake in what the user handed us; printed as ``neupro-gym: error: ...``, exit 2."""
