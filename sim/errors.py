"""The one error type of the simulation package."""

from __future__ import annotations

__all__ = ["SimError"]


class SimError(ValueError):
    """A run that cannot be done as asked; the message is one line saying what, where and why."""
