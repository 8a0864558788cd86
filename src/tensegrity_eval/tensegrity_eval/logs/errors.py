"""The logs' error: a trial log that cannot be written or read.
"""
from __future__ import annotations


class LogError(RuntimeError):
    """A trial log that cannot be written or read."""
