"""Errors shared by the parts' command-line code."""


class UsageError(ValueError):
    """A command-line value that cannot be used (bad option, unreadable effects file)."""
