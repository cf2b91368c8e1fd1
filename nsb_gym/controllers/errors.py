"""Exceptions raised by the NSB core.

Every error is a :class:`ValueError` subclass, so ``except ValueError`` keeps working, and every
message names the offending argument and says what was expected.
"""

from __future__ import annotations

__all__ = ["NSBError", "InvalidGain", "TaskDefinitionError", "InvalidInput"]


class NSBError(ValueError):
    """Base class of every error raised by :mod:`nsb_gym.controllers`."""


class InvalidGain(NSBError):
    """A task gain is not a positive scalar or a positive-definite (m, m) matrix."""


class TaskDefinitionError(NSBError):
    """A task was constructed with inconsistent parameters (e.g. a negative safe distance)."""


class InvalidInput(NSBError):
    """An input array (positions, velocities, desired values) has the wrong shape or is not finite."""
