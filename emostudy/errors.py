"""The errors that mean "your input is wrong".

Every part's input errors derive from :class:`InputError` (a malformed protocol, CSV,
manifest, recording, blendshape file, design, or a command-line value). The CLI prints
them as one line and exits with status 2; anything else is a bug and keeps its traceback.
"""

__all__ = ["InputError", "UsageError"]


class InputError(ValueError):
    """Input that cannot be used; the message names the file, row and field."""


class UsageError(InputError):
    """A command-line value that cannot be used (bad option, unreadable effects file)."""
